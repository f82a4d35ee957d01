"""Faults injected into the simulated worlds: the monitors see them within their ticks and the arm stops."""

from __future__ import annotations

import pytest

from autoinsert.faults import FaultSpec
from autoinsert.fixture import ReceptacleGeometry
from autoinsert.runner import simulate

REC = ReceptacleGeometry(clearance_m=0.001, misalign=(0.004, -0.003, 0.002, 0.005, -0.004, 0.01))


@pytest.mark.parametrize("kind, params, by, latency", [
    ("wrist_dropout", (), "wrist_frozen", 2),
    ("wrist_stuck", (("channel", 3.0),), "wrist_stuck ch3", 3),
    ("wrist_saturation", (("channel", 5.0),), "wrist_stuck ch5", 3),  # held at the rail: its noise gone
    ("overrun", (("periods", 3.0),), "overrun 30 ms", 0),
])
def test_kinematic_fault_is_detected_and_the_run_stops(kind, params, by, latency):
    out = simulate("exploratory", "kinematic", REC, seed=3, fault=FaultSpec(kind, 200, params))
    r = out.fault
    assert out.failure_mode == "fault" and out.faults[0] == by
    shows = 200 + (int(dict(params)["periods"]) - 1 if kind == "overrun" else 0)  # an overrun shows after it
    assert (r["injected_tick"], r["latency_ticks"], r["ending"], r["unsafe"]) == (shows, latency, "hydraulics off", [])
    assert r["detected_by"] == by and out.ticks == 200 + latency  # the run ended at the detection


def test_a_kinematic_bias_step_looks_like_contact_and_goes_unseen():
    """A force step on one axis is what contact onset looks like to a lone wrist sensor: no monitor can tell."""
    out = simulate("exploratory", "kinematic", REC, seed=3,
                   fault=FaultSpec("wrist_bias", 200, (("channel", 1.0), ("size_n", 30.0))))
    r = out.fault
    assert r["detected_tick"] is None and r["ending"] in ("unaffected", "backed off", "aborted")
    assert r["unsafe"] == [] and r["peak_force_after_n"] <= 60.0  # the kinematic contact force is 50 N


def test_a_fault_after_the_run_is_not_injected():
    out = simulate("exploratory", "kinematic", REC, seed=3, fault=FaultSpec("wrist_dropout", 100_000))
    assert out.success and out.fault["ending"] == "not injected" and out.fault["injected_tick"] is None


@pytest.mark.parametrize("kind, params, by", [
    ("resolver_jump", (("counts", -30.0), ("joint", 2.0)), "resolver_jump j2 -3"),  # 30 counts, and the count the joint moved
    ("base_dropout", (), "base_frozen"),
    ("wrist_stuck", (("channel", 7.0),), "wrist_stuck ch7"),
    ("valve_stuck", (("fraction", 0.4), ("joint", 3.0)), "joint_uncommanded j3"),
])
def test_pybullet_fault_is_detected_within_five_ticks_and_the_hydraulics_go_off(kind, params, by):
    out = simulate("exploratory", "pybullet", REC, seed=3, fault=FaultSpec(kind, 120, params))
    r = out.fault
    assert out.failure_mode == "fault" and r["detected_by"].startswith(by)
    assert r["ending"] == "hydraulics off" and 0 <= r["latency_ticks"] <= 5 and r["unsafe"] == []
