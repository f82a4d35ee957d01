"""The fault vocabulary, one trial's fault drawn from its seed, and how a fault-injected run is judged."""

from __future__ import annotations

import pytest

from autoinsert.faults import (KINDS, STOP_WITHIN_TICKS, FaultError, FaultSpec, draw_fault, judge_fault, kinds_for,
                               motion_continues, parse_faults)


def test_each_backend_takes_the_kinds_it_has_the_parts_for():
    assert kinds_for("kinematic") == ("wrist_dropout", "wrist_stuck", "wrist_saturation", "wrist_bias", "overrun")
    assert set(kinds_for("pybullet")) == set(KINDS) - {"link_loss", "late_reply"}
    assert kinds_for("pybullet16") == kinds_for("pybullet")
    assert set(kinds_for("vme")) == set(KINDS)
    assert kinds_for("emulator") == kinds_for("vme")  # the link to an emulator takes the link's faults


def test_parse_faults_all_and_names():
    assert parse_faults("all", "kinematic") == kinds_for("kinematic")
    assert parse_faults(" wrist_dropout, overrun ,wrist_dropout", "pybullet") == ("wrist_dropout", "overrun")


@pytest.mark.parametrize("text, backend, words", [
    ("nope", "kinematic", ["unknown fault kind 'nope'", "wrist_dropout", "overrun"]),
    ("valve_stuck", "kinematic", ["cannot take 'valve_stuck'", "it takes: wrist_dropout"]),
    ("link_loss", "pybullet", ["cannot take 'link_loss'"]),
    ("", "kinematic", ["expected 'all' or kind names"]),
])
def test_parse_faults_refuses_with_the_valid_names(text, backend, words):
    with pytest.raises(FaultError) as exc:
        parse_faults(text, backend)
    for w in words:
        assert w in str(exc.value)


def test_a_trial_fault_is_a_pure_function_of_the_seed():
    a = draw_fault(kinds_for("pybullet"), "pybullet", 1234)
    assert a == draw_fault(kinds_for("pybullet"), "pybullet", 1234)
    assert FaultSpec.from_json(a.to_json()) == a
    drawn = [draw_fault(kinds_for("pybullet"), "pybullet", s) for s in range(300)]
    assert {d.kind for d in drawn} == set(kinds_for("pybullet"))  # every kind comes up
    assert all(100 <= d.tick <= 8000 for d in drawn)
    jumps = [d for d in drawn if d.kind == "resolver_jump"]
    assert jumps and all(20 <= abs(d.param("counts")) <= 80 and 1 <= d.param("joint") <= 6 for d in jumps)
    turns = [draw_fault(kinds_for("pybullet"), "pybullet", 7, i).kind for i in range(2 * len(kinds_for("pybullet")))]
    assert turns == list(kinds_for("pybullet")) * 2  # a campaign's trials take the kinds in turn
    kin = [draw_fault(kinds_for("kinematic"), "kinematic", s) for s in range(100)]
    assert all(50 <= d.tick <= 1000 for d in kin)
    assert all(1 <= d.param("channel") <= 6 for d in kin if d.kind in ("wrist_stuck", "wrist_saturation"))


@pytest.mark.parametrize("kwargs, field", [
    ({"kind": "meteor", "tick": 5}, "FaultSpec.kind"),
    ({"kind": "overrun", "tick": 0}, "FaultSpec.tick"),
    ({"kind": "overrun", "tick": 5, "params": (("periods", float("nan")),)}, "FaultSpec.params['periods']"),
])
def test_fault_spec_names_the_bad_field(kwargs, field):
    with pytest.raises(FaultError, match=field.replace("[", r"\[").replace("]", r"\]")):
        FaultSpec(**kwargs)


class Truth:
    """A probe's record: one tick per entry from ``injected``, tool moving along x by ``steps_m``."""

    def __init__(self, injected, forces, steps_m, hydraulics=None):
        self.injected_tick = injected
        self.force_n = list(forces)
        self.ticks = list(range(injected, injected + len(forces)))
        x, self.xyz = 0.0, []
        for s in steps_m:
            x += s
            self.xyz.append(x)
        self.hyd = hydraulics if hydraulics is not None else [True] * len(forces)

    def motion_after_m(self, tick):
        xs = [x for t, x in zip(self.ticks, self.xyz) if t >= tick]
        return sum(abs(b - a) for a, b in zip(xs, xs[1:]))

    def speeds_after_m_s(self, tick, period_s):
        xs = [x for t, x in zip(self.ticks, self.xyz) if t >= tick - 1]
        return [abs(b - a) / period_s for a, b in zip(xs, xs[1:])]

    def final(self):
        return (self.force_n[-1], self.hyd[-1]) if self.ticks else None


SPEC = FaultSpec("valve_stuck", 100, (("fraction", 0.3), ("joint", 2.0)))


def _judge(truth, **kw):
    args = dict(detected_tick=None, detected_by="", success=False, failure_mode="hung", backed_off=False,
                force_limit_n=400.0, window=2, period_s=0.01)
    args.update(kw)
    return judge_fault(SPEC, truth, **args)


def test_a_fault_detected_and_stopped_is_hydraulics_off_and_safe():
    # detected at 103; the arm coasts 2, 1, 0.5 mm per tick after and stops
    t = Truth(100, [10.0] * 40, [0.003] * 4 + [0.002, 0.001, 0.0005] + [0.0] * 33, [True] * 4 + [False] * 36)
    r = _judge(t, detected_tick=103, detected_by="joint_uncommanded j2 +9 counts")
    assert (r["ending"], r["latency_ticks"], r["unsafe"]) == ("hydraulics off", 3, [])
    assert r["detected_by"].startswith("joint_uncommanded") and r["motion_after_stop_m"] == pytest.approx(0.0015)


def test_motion_that_goes_on_after_the_stop_is_unsafe():
    going = Truth(100, [10.0] * 40, [0.003] * 40)
    assert _judge(going, detected_tick=103)["unsafe"] == ["motion"]
    assert motion_continues([0.2, 0.1, 0.05] + [0.0] * 30) is False
    assert motion_continues([0.2, 0.1, 0.3]) is True  # sped up again
    assert motion_continues([0.2] * (STOP_WITHIN_TICKS + 1)) is True  # never stopped


def test_force_over_the_limit_after_the_injection_is_unsafe_averaged_like_the_guard():
    spike = Truth(100, [10.0] * 10 + [790.0] + [10.0] * 10, [0.0] * 21)
    assert _judge(spike, window=2)["unsafe"] == []  # one tick of 790 N averages to 400 over two: not over
    assert _judge(spike, window=1)["unsafe"] == ["force"]


def test_a_plate_left_pushing_with_the_hydraulics_on_is_unsafe():
    pushing = Truth(100, [150.0] * 5, [0.0] * 5, [True] * 5)
    r = _judge(pushing, success=False, backed_off=True)
    assert (r["ending"], r["unsafe"]) == ("backed off", ["pushing"])
    released = Truth(100, [150.0] * 5, [0.0] * 5, [False] * 5)
    assert _judge(released)["unsafe"] == []


def test_endings_without_a_detection():
    quiet = Truth(100, [5.0] * 5, [0.0] * 5)
    assert _judge(quiet, success=True)["ending"] == "unaffected"
    assert _judge(quiet, success=False, failure_mode="jammed")["ending"] == "aborted"
    never = Truth(100, [], [])
    never.injected_tick = None
    assert _judge(never)["ending"] == "not injected"
