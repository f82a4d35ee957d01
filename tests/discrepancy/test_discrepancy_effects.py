"""The workflow names effects hidden in testbed logs (it is never told which), and only those that earn it.

Logs come from ``hidden.py``: the simulated theodolite on the testbed's true
arm for pose logs, the testbed's true wrist wrench with perturbed payload
bodies / sensor for wrench logs. Sizes are a few times the noise floor.
"""

import numpy as np
import pytest

from autoinsert.discrepancy import analyze

from .hidden import arm, pose_log, wrench_log

POSE_CASES = (
    [("joint_offset", j, 0.002, dict(joint_offset={j: 0.002})) for j in (1, 2, 3, 4, 5)]
    + [("link_length", j, 0.003, dict(link_length={j: 0.003})) for j in (2, 3, 4, 5)]
    + [("joint_compliance", j, c, dict(joint_compliance={j: c})) for j, c in ((2, 3e-6), (3, 6e-6), (4, 2e-5))]
    + [("base_tilt", "x", 0.002, dict(base_tilt=(0.002, 0.0))), ("base_tilt", "y", -0.002, dict(base_tilt=(0.0, -0.002)))]
    + [("tool_offset", a, 0.003, dict(tool_offset=tuple(0.003 * (i == k) for i in range(3)))) for k, a in enumerate("xyz")]
)

WRENCH_CASES = (
    [("sensor_bias", ch, v, dict(bias=tuple(v * (i == k) for i in range(6))))
     for k, (ch, v) in enumerate((("fx", 1.0), ("fy", -1.0), ("fz", 1.0), ("tx", 0.04), ("ty", -0.08), ("tz", 0.08)))]
    + [("payload_mass", "–", 0.3, dict(mass_delta=0.3))]
    + [("payload_com", a, 0.002, dict(com_delta=tuple(0.002 * (i == k) for i in range(3)))) for k, a in enumerate("xyz")]
    + [("sensor_rotation", a, 0.002, dict(rotation=tuple(0.002 * (i == k) for i in range(3)))) for k, a in enumerate("xyz")]
)


def _check_single(report, eid, where, value):
    assert report["verdict"] == "explained", report["where"]
    named = [(e["id"], e["where"]) for e in report["effects"]]
    assert named == [(eid, where)], named
    e = report["effects"][0]
    assert e["value"] == pytest.approx(value, rel=0.2)
    assert e["stderr"] > 0 and abs(e["value"] - value) < 6 * e["stderr"] + 0.05 * abs(value)
    assert e["bootstrap_inclusion"] >= 0.8
    assert report["whitened_rms_after"] < report["whitened_rms_before"]
    assert report["whitened_rms_after"] <= report["agreement_limit_whitened"]  # the verdict's own test
    assert report["rms_after"] < 1.3 * report["noise_floor_rms"]


@pytest.mark.parametrize("eid, where, value, errors", POSE_CASES, ids=[f"{c[0]}-{c[1]}" for c in POSE_CASES])
def test_pose_effect_is_named_with_its_joint_and_value(eid, where, value, errors):
    log = pose_log(300, errors=arm(**errors), seed=100 + [c[:2] for c in POSE_CASES].index((eid, where)))
    _check_single(analyze(log).report, eid, where, value)


@pytest.mark.parametrize("eid, where, value, kw", WRENCH_CASES, ids=[f"{c[0]}-{c[1]}" for c in WRENCH_CASES])
def test_wrench_effect_is_named_with_its_axis_and_value(eid, where, value, kw):
    log = wrench_log(300, seed=200 + [c[:2] for c in WRENCH_CASES].index((eid, where)), **kw)
    report = analyze(log).report
    _check_single(report, eid, where, value)
    if eid.startswith("payload"):
        assert report["effects"][0]["payload"] == "heavy"


def test_last_link_length_is_reported_as_the_tool_offset_it_cannot_be_told_from():
    report = analyze(pose_log(400, errors=arm(link_length={6: 0.003}), seed=61)).report
    assert report["verdict"] == "explained"
    (e,) = report["effects"]
    assert (e["id"], e["where"]) == ("tool_offset", "x") and e["value"] == pytest.approx(0.003, rel=0.2)
    assert e["aliased_with"][0]["id"] == "link_length" and e["aliased_with"][0]["where"] == 6
    assert any("link_length 6" in a["effects"] for a in report["aliased"])


def test_joint_6_offset_is_not_observable_in_a_pose_log():
    report = analyze(pose_log(200, seed=3)).report
    assert {"id": "joint_offset", "where": 6} == {k: report["not_observable"][0][k] for k in ("id", "where")}


def test_two_pose_effects_at_once():
    log = pose_log(400, errors=arm(joint_offset={2: 0.002}, joint_compliance={3: 8e-6}), seed=21)
    r = analyze(log).report
    assert r["verdict"] == "explained"
    got = {(e["id"], e["where"]): e["value"] for e in r["effects"]}
    assert set(got) == {("joint_offset", 2), ("joint_compliance", 3)}
    assert got[("joint_offset", 2)] == pytest.approx(0.002, rel=0.2)
    assert got[("joint_compliance", 3)] == pytest.approx(8e-6, rel=0.2)


def test_two_wrench_effects_at_once_with_several_payloads():
    log = wrench_log(400, payloads=("plate", "heavy"), mass_delta=0.4, bias=(0, 0, 1.0, 0, 0, 0), seed=22)
    r = analyze(log).report
    assert r["verdict"] == "explained"
    got = {(e["id"], e["where"], e.get("payload")): e["value"] for e in r["effects"]}
    assert set(got) == {("payload_mass", "–", "plate"), ("payload_mass", "–", "heavy"), ("sensor_bias", "fz", None)}
    assert got[("payload_mass", "–", "plate")] == pytest.approx(0.4, rel=0.2)
    assert got[("payload_mass", "–", "heavy")] == pytest.approx(0.4, rel=0.2)
    assert got[("sensor_bias", "fz", None)] == pytest.approx(1.0, rel=0.2)


def test_large_effects_are_refined_on_the_exact_model():
    r = analyze(pose_log(400, errors=arm(joint_offset={3: 0.05}), seed=23)).report
    assert [(e["id"], e["where"]) for e in r["effects"]] == [("joint_offset", 3)]
    assert r["effects"][0]["value"] == pytest.approx(0.05, rel=0.01)
    assert r["rms_after"] < 1.1 * r["noise_floor_rms"]


@pytest.mark.parametrize("make", [lambda s: pose_log(400, seed=s), lambda s: wrench_log(400, seed=s),
                                  lambda s: wrench_log(300, payloads=("empty", "plate", "heavy"), seed=s)],
                         ids=["pose", "wrench-heavy", "wrench-three-payloads"])
def test_clean_logs_give_none(make):
    for seed in (31, 32):
        r = analyze(make(seed)).report
        assert r["verdict"] == "none", r["where"]
        assert r["effects"] == [] and r["rms_after"] == r["rms_before"]
        assert 0.8 < r["rms_before"] / r["noise_floor_rms"] < 1.2


def test_a_cyclic_joint_error_is_unexplained_and_nothing_is_named():
    r = analyze(pose_log(400, errors=arm(cyclic_error={2: 0.004}), seed=41)).report
    assert r["verdict"] == "unexplained"
    assert r["effects"] == []
    assert r["rms_after"] > r["noise_floor_rms"] or r["lack_of_fit_after"]["p_value"] < 1e-3
    after = [w for w in r["where"] if w["stage"] == "after"]
    assert any(w["feature"] == "q2" for w in after), after  # it says where the rest lives


def test_a_small_cyclic_error_is_caught_by_its_structure_even_near_the_floor():
    r = analyze(pose_log(400, errors=arm(cyclic_error={3: 0.004}), seed=42)).report
    assert r["verdict"] == "unexplained" and r["effects"] == []
    assert r["lack_of_fit_after"]["p_value"] < 1e-3


def test_a_wrist_sensor_gain_error_is_unexplained_and_nothing_is_named():
    r = analyze(wrench_log(400, gain=(1, 1, 1.05, 1, 1, 1), seed=43)).report
    assert r["verdict"] == "unexplained" and r["effects"] == []
    after = [w for w in r["where"] if w["stage"] == "after"]
    assert any("fz" in w["feature"] or "fz" in w["detail"] for w in after), after
    assert r["partial_effects"]  # what helped most is listed, not named


def test_report_has_the_spec_fields_and_is_json():
    import json

    r = analyze(pose_log(200, errors=arm(tool_offset=(0, 0, 0.004)), seed=44)).report
    for key in ("kind", "n_samples", "noise_floor_rms", "rms_before", "rms_after", "verdict", "effects", "where"):
        assert key in r
    assert r["kind"] == "pose" and r["n_samples"] == 200
    for e in r["effects"]:
        assert {"id", "where", "value", "stderr"} <= set(e)
    for w in r["where"]:
        assert {"feature", "statistic", "detail"} <= set(w)
    json.loads(json.dumps(r, allow_nan=False))
    assert np.isfinite(r["noise_floor_rms"]) and r["noise_floor_rms"] == pytest.approx(1.0e-3, rel=0.15)
