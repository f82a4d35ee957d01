"""autoinsert.runner: run_insertion with scripted trees, arms and judges; the failure word; simulate; run_trial."""

import math
import sys
from pathlib import Path

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status

sys.path.insert(0, str(Path(__file__).parent / "trees"))
from tree_doubles import StaticArm  # noqa: E402

from autoinsert.fixture import ReceptacleGeometry, SeatCheck  # noqa: E402
from autoinsert.runner import run_insertion, run_trial, simulate  # noqa: E402
from autoinsert.skills import InsertionParams  # noqa: E402
from autoinsert.skills.context import KEYS, NAMESPACE  # noqa: E402
from autoinsert.trees import registry  # noqa: E402
from autoinsert.trials.spec import TrialSpec  # noqa: E402
from sims.kinematic import hover_pose  # noqa: E402

DEG = math.pi / 180
REC = ReceptacleGeometry()
START = hover_pose(REC.nominal())


class Scripted(py_trees.behaviour.Behaviour):
    """A one-node tree: RUNNING for ``running`` ticks, then ``end`` (None: running for ever).

    On its first tick it commands the tool ``move_m`` (base axes) from where it is; when it ends in FAILURE it
    leaves ``word`` on the blackboard, as a failing skill or guard does.
    """

    def __init__(self, running=4, end=Status.SUCCESS, word=None, move_m=(0.0, 0.0, 0.0)):
        super().__init__("Scripted")
        self.running, self.end, self.word, self.move_m = running, end, word, np.asarray(move_m, float)
        self.count = 0
        self.arm = None
        self.bb = self.attach_blackboard_client(name="scripted", namespace=NAMESPACE)
        self.bb.register_key(key=KEYS.FAILURE, access=Access.WRITE)

    def setup(self, **kwargs):
        self.arm = kwargs["arm"]

    def update(self):
        self.count += 1
        if self.count == 1 and self.move_m.any():
            target = self.arm.tool_pose() if hasattr(self.arm, "tool_pose") else self.arm.pose.copy()
            target[:3, 3] += self.move_m
            self.arm.command(target)
        if self.end is None or self.count <= self.running:
            return Status.RUNNING
        if self.end is Status.FAILURE and self.word is not None:
            self.bb.set(KEYS.FAILURE, self.word)
        return self.end


@pytest.fixture
def scripted(monkeypatch):
    """Register a scripted tree under the name "scripted" for one test; returns a setter of its behaviour."""
    made = {}

    def use(**kw):
        def factory(params):
            made["root"] = Scripted(**kw)
            return made["root"]

        monkeypatch.setitem(registry.TREES, "scripted", factory)
        return made

    return use


def seated():
    return SeatCheck(True, 0.0002, 0.0, 0.0, "seated")


def judged(height_m, outside_m):
    return lambda: SeatCheck(False, height_m, outside_m, 0.0, f"{height_m * 1e3:.2f} mm up, {outside_m * 1e3:.2f} mm out")


def quiet_arm(fz=0.0):
    """A StaticArm whose wrist reads a steady ``fz`` newtons along tool z, with a little changing noise."""
    return StaticArm(START, lambda k: np.array([0.01 * (k % 7), 0.0, fz, 0.0, 0.0, 0.0]))


def test_a_tree_that_succeeds_on_a_seated_plate_is_a_success(scripted):
    made = scripted(running=4, end=Status.SUCCESS)
    arm = quiet_arm()
    out = run_insertion("scripted", arm, REC, seated, InsertionParams())
    assert out.success is True and out.failure_mode is None
    assert out.tree_status == "SUCCESS" and out.detail == "seated"
    assert made["root"].count == 5  # four RUNNING ticks, then SUCCESS
    assert out.ticks == 4 and arm.ticks == 4  # the arm ticks between tree ticks, not after the last one
    assert out.sim_time_s == pytest.approx(0.04)
    assert out.force_limit_n == 400.0 and out.path_length_m == 0.0


@pytest.mark.parametrize("height_m, outside_m, word", [
    (0.060, 0.0, "wedged"),  # high but inside the rails (a tilted plate): wedged
    (0.003, 0.001, "hung"),  # more than 2 mm up and outside the rails: on a rail
    (0.002, 0.001, "wedged"),  # exactly 2 mm is not "more than 2 mm": wedged
    (0.001, 0.0, "wedged"),  # above the 0.5 mm seat tolerance
    (0.0005, 0.0, "jammed"),  # at the seat tolerance: down, but not seated (e.g. outside, or turned)
    (0.0002, 0.0005, "jammed"),
])
def test_a_tree_that_succeeds_on_an_unseated_plate_gets_the_judges_word(scripted, height_m, outside_m, word):
    scripted(running=2, end=Status.SUCCESS)
    out = run_insertion("scripted", quiet_arm(), REC, judged(height_m, outside_m), InsertionParams())
    assert out.success is False and out.tree_status == "SUCCESS"
    assert out.failure_mode == word
    assert out.detail == judged(height_m, outside_m)().detail


@pytest.mark.parametrize("word", ["force_limit", "lost_contact", "hung", "unreachable", "fault"])
def test_a_failing_tree_reports_the_word_it_left(scripted, word):
    scripted(running=3, end=Status.FAILURE, word=word)
    out = run_insertion("scripted", quiet_arm(), REC, judged(0.060, 0.0), InsertionParams())
    assert out.success is False and out.tree_status == "FAILURE"
    assert out.failure_mode == word  # the tree's word, not the judge's ("wedged" here)
    assert out.detail == f"tree failed ({word}); truth: 60.00 mm up, 0.00 mm out"
    assert out.ticks == 3


def test_a_failing_tree_without_a_known_word_gets_the_judges_word(scripted):
    scripted(running=1, end=Status.FAILURE, word="exploded")  # not one of FAILURE_MODES
    out = run_insertion("scripted", quiet_arm(), REC, judged(0.004, 0.002), InsertionParams())
    assert out.failure_mode == "hung"
    assert out.detail == "tree failed (exploded); truth: 4.00 mm up, 2.00 mm out"


def test_a_word_left_by_an_earlier_insertion_does_not_leak_into_the_next(scripted):
    scripted(running=1, end=Status.FAILURE, word="force_limit")
    first = run_insertion("scripted", quiet_arm(), REC, judged(0.060, 0.0), InsertionParams())
    assert first.failure_mode == "force_limit"
    scripted(running=1, end=Status.FAILURE, word=None)
    second = run_insertion("scripted", quiet_arm(), REC, judged(0.060, 0.0), InsertionParams())
    assert second.failure_mode == "wedged"  # the blackboard was cleared: only the judge speaks
    assert second.detail == "tree failed (FAILURE); truth: 60.00 mm up, 0.00 mm out"


def test_a_run_past_max_time_is_a_timeout_whatever_the_judge_says(scripted):
    made = scripted(end=None)  # never ends
    arm = quiet_arm()
    out = run_insertion("scripted", arm, REC, seated, InsertionParams(), max_time_s=0.5)
    assert out.success is False and out.failure_mode == "timeout"
    assert out.tree_status == "INVALID"  # stopped by the runner
    assert made["root"].status is Status.INVALID
    assert out.ticks == 51 and out.sim_time_s == pytest.approx(0.51)  # the first sample past 0.5 s ends it
    assert out.detail == "tree failed (INVALID); truth: seated"


def test_without_max_time_the_limit_is_the_trees_total_timeout_plus_30_s(scripted):
    scripted(end=None)
    out = run_insertion("scripted", quiet_arm(), REC, seated, InsertionParams(total_timeout_s=1.0))
    assert out.failure_mode == "timeout"
    assert out.sim_time_s == pytest.approx(31.01) and out.ticks == 3101


def test_the_outcome_carries_the_peak_averaged_force_and_the_path(scripted):
    scripted(running=30, end=Status.SUCCESS, move_m=(0.0, 0.03, -0.04))
    arm = quiet_arm(fz=120.0)
    out = run_insertion("scripted", arm, REC, seated, InsertionParams(force_limit_n=450.0))
    assert out.success
    assert out.force_limit_n == 450.0
    assert out.peak_force_n == pytest.approx(120.0, abs=0.1)  # the averaged wrench: the noise is 0.06 N at most
    assert out.path_length_m == pytest.approx(0.05)  # the StaticArm jumps there on the next tick: 30-40-50 mm
    np.testing.assert_allclose(arm.pose[:3, 3] - START[:3, 3], [0.0, 0.03, -0.04], atol=1e-12)
    assert np.allclose(arm.goal, arm.pose)  # held where it ended
    js = out.as_json()
    assert js["failure_mode"] is None and js["ticks"] == 30 and js["peak_force_n"] == out.peak_force_n


def test_observers_see_every_tree_tick_in_order(scripted):
    scripted(running=6, end=Status.FAILURE, word="lost_contact")
    seen = []
    out = run_insertion("scripted", quiet_arm(), REC, seated, InsertionParams(),
                        observers=(lambda root, sensing, k: seen.append((k, root.status)),))
    assert [k for k, _ in seen] == list(range(7))
    assert [s for _, s in seen] == [Status.RUNNING] * 6 + [Status.FAILURE]
    assert out.failure_mode == "lost_contact" and out.ticks == 6


def test_simulate_refuses_an_unknown_simulator_and_lists_the_known_ones():
    with pytest.raises(ValueError) as err:
        simulate("exploratory", "nope", REC)
    assert str(err.value) == "unknown simulator 'nope'; known: kinematic, pybullet, pybullet16, pybullet_compliant, pybullet16_compliant, emulator"
    with pytest.raises(ValueError, match="unknown simulator 'vme'; known: kinematic, pybullet, pybullet16, pybullet_compliant, pybullet16_compliant, emulator"):
        simulate("exploratory", "vme", REC)  # the hardware link is a backend, not a simulator


def test_run_trial_on_the_kinematic_backend_hangs_the_direct_tree_on_a_rail():
    """The direct baseline at 1 mm clearance with a 4 mm x error: it lands on a rail and gives up (seeded)."""
    spec = TrialSpec("direct", "kinematic", 0.001, (0.004, -0.003, 0.002, 0.3 * DEG, -0.2 * DEG, 0.8 * DEG), 1)
    r = run_trial(spec)
    assert r.success is False and r.failure_mode == "hung"
    assert 40.0 < r.peak_force_n < r.force_limit_n == 400.0  # it touched (50 N contacts), never near the limit
    assert 900 <= r.ticks <= 1200  # measured 1029: the corrections ran out, long before any timeout
    assert r.sim_time_s == pytest.approx(r.ticks * 0.01)


def test_run_trial_on_the_kinematic_backend_seats_the_direct_tree_without_misalignment():
    r = run_trial(TrialSpec("direct", "kinematic", 0.001, (0.0,) * 6, 1))
    assert r.success is True and r.failure_mode is None
    assert 40.0 < r.peak_force_n < 400.0
    assert 150 <= r.ticks <= 350  # measured 234: straight down 60 mm at the approach speed, then verified
