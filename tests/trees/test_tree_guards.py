"""Guards are tree structure: the force limit, sensor sanity and timeouts on the robot's clock trip the tree."""

import time

import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from tree_doubles import StaticArm, not_seated

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.runner import run_insertion
from autoinsert.skills import InsertionParams
from autoinsert.skills.base import ArmSkill
from autoinsert.skills.context import KEYS, NAMESPACE
from autoinsert.trees.guards import SimTimeout
from autoinsert.trees.registry import build_tree
from sims.kinematic import hover_pose


@pytest.mark.parametrize("tree", ["exploratory", "direct"])
def test_force_above_the_limit_backs_off_and_fails_force_limit(tree):
    rec = ReceptacleGeometry()
    start = hover_pose(rec.nominal())
    arm = StaticArm(start, lambda k: np.array([0.0, 0.0, 900.0 if k >= 30 else 0.0, 0, 0, 0]))
    out = run_insertion(tree, arm, rec, not_seated, InsertionParams(force_limit_n=400.0))
    assert not out.success and out.failure_mode == "force_limit"
    assert out.peak_force_n > 400.0
    # the tree ended by lifting the plate 20 mm straight up from where the force tripped the guard
    tripped = arm.history[-2]
    lift = arm.pose[:3, 3] - tripped[:3, 3]
    np.testing.assert_allclose(lift, rec.pose_in_base()[:3, :3] @ [0.0, 0.0, 0.02], atol=1e-9)
    assert out.ticks < 200  # it stopped at once, not after a timeout


def test_defect_backoff_lift_cancelled_by_the_reset_of_the_failed_skill():
    """A skill that fails by itself (the direct tree's plate hung on a rail) used to hold the arm again when the
    tree's selector reset it on the next tick, cancelling the back-off's lift and leaving the plate pushing where
    it failed: the lift now runs to its end, 20 mm straight up."""
    from autoinsert import backends

    rec = ReceptacleGeometry(misalign=(0.004, -0.003, 0.002, 0.005, -0.0035, 0.014))
    phases: list[tuple[str | None, np.ndarray]] = []
    with backends.open_world("kinematic", rec, seed=1) as world:
        def watch(root, sensing, tick):
            phase = py_trees.blackboard.Blackboard.storage.get(f"{NAMESPACE}/{KEYS.PHASE}")
            phases.append((phase, world.arm.tool_pose()))
        out = run_insertion("direct", world.arm, rec, world.judge, backends.tree_params("kinematic"),
                            observers=(watch,))
        end = world.arm.tool_pose()
    assert out.failure_mode == "hung" and out.backed_off
    started = next(pose for phase, pose in phases if phase == "BackOff: backing off")
    np.testing.assert_allclose(end[:3, 3] - started[:3, 3], rec.nominal().pose_in_base()[:3, :3] @ [0, 0, 0.02],
                               atol=2e-4)


def test_frozen_wrist_readings_fail_the_tree_as_a_fault():
    rec = ReceptacleGeometry()
    arm = StaticArm(hover_pose(rec.nominal()), lambda k: np.array([1.0, 2.0, 3.0, 0.1, 0.1, 0.1]))  # never changes
    out = run_insertion("exploratory", arm, rec, not_seated, InsertionParams())
    assert not out.success and out.failure_mode == "fault"
    assert out.ticks < 200


def test_sim_timeout_runs_on_the_blackboard_clock_not_the_wall_clock():
    py_trees.blackboard.Blackboard.clear()
    clock = py_trees.blackboard.Client(name="clock", namespace=NAMESPACE)
    clock.register_key(key=KEYS.T_S, access=py_trees.common.Access.WRITE)
    clock.register_key(key=KEYS.FAILURE, access=py_trees.common.Access.WRITE)
    clock.set(KEYS.T_S, 10.0)
    clock.set(KEYS.FAILURE, None)
    t = SimTimeout("t", py_trees.behaviours.Running("r"), duration=0.01)
    t.tick_once()
    assert t.status is Status.RUNNING
    time.sleep(0.05)  # five times the duration passes on the wall clock...
    t.tick_once()
    assert t.status is Status.RUNNING  # ...but not on the robot's
    clock.set(KEYS.T_S, 10.02)
    t.tick_once()
    assert t.status is Status.FAILURE
    assert clock.get(KEYS.FAILURE) == "timeout"


@pytest.mark.parametrize("tree", ["exploratory", "direct", "compliant"])
@pytest.mark.parametrize("sensing", ["force", "motion+force"])
def test_every_skill_runs_under_the_guards_and_a_timeout(tree, sensing):
    root = build_tree(tree, InsertionParams(contact_sensing=sensing))
    skills = [n for n in root.iterate() if isinstance(n, ArmSkill) and n.name != "BackOff"]
    assert skills
    for s in skills:
        chain, n = [], s.parent
        while n is not None:
            chain.append(n)
            n = n.parent
        names = [c.name for c in chain]
        # the phase's own timeout: named after the skill, or after the phase (a sequence of steps) it is part of
        owners = {f"{o} timeout" for o in [s.name] + [c.name for c in chain if isinstance(c, py_trees.composites.Sequence)]}
        assert any(isinstance(c, SimTimeout) and c.name in owners for c in chain), names
        assert "Total time" in names and "Sensors sane" in names and "Within workspace and joint limits" in names
        assert any(nm.startswith("Force < ") for nm in names)


class _RefusingArm(StaticArm):
    """Goes where it is told until tick ``at``, then reports that its set-point stopped short (a joint limit)."""

    def __init__(self, start, at):
        super().__init__(start, lambda k: np.array([1.0 + 0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0]))
        self.at = at

    def _sample(self):
        s = super()._sample()
        if self.ticks < self.at:
            return s
        from dataclasses import replace
        return replace(s, refused="target pose is out of reach: joint 4 (j4_wrist_pitch) at its lower limit -90 deg")


def test_a_pose_the_arm_stops_short_of_mid_run_fails_the_tree_as_unreachable():
    rec = ReceptacleGeometry()
    arm = _RefusingArm(hover_pose(rec.nominal()), at=40)
    out = run_insertion("exploratory", arm, rec, not_seated, InsertionParams())
    assert not out.success and out.failure_mode == "unreachable"
    assert out.as_json()["failure_mode"] == "unreachable"
    assert 40 <= out.ticks < 300  # it stopped there (and backed off), not at a timeout


class _LimitedArm(StaticArm):
    """Refuses (TargetError) every goal more than ``depth_m`` below where it started."""

    def __init__(self, start, depth_m):
        super().__init__(start, lambda k: np.array([1.0 + 0.01 * k, 0.0, 0.0, 0.0, 0.0, 0.0]))
        self.floor_z = start[2, 3] - depth_m
        self.refusals = 0

    def command(self, target):
        from autoinsert.robot.arm import TargetError
        if target[2, 3] < self.floor_z:
            self.refusals += 1
            raise TargetError("target pose is out of reach: joint 4 (j4_wrist_pitch) at its lower limit -90 deg")
        super().command(target)


def test_a_refused_step_is_tried_half_as_long_once_then_the_tree_fails_unreachable():
    rec = ReceptacleGeometry()
    start = hover_pose(rec.nominal())
    arm = _LimitedArm(start, depth_m=0.02)
    out = run_insertion("exploratory", arm, rec, not_seated, InsertionParams())
    assert not out.success and out.failure_mode == "unreachable"
    assert arm.refusals >= 2  # the full step, then (at the next refusal) no second halving
    assert arm.pose[2, 3] >= arm.floor_z  # it never went where it was refused
