"""The trial contract and the campaign description: misalignment specs, distributions, sweeps, validation."""

import math
import pickle

import numpy as np
import pytest

from autoinsert.trials.spec import (
    Misalignment,
    TrialResult,
    TrialSpec,
    parse_clearances,
    parse_misalign,
    parse_sweep,
)

DEG = math.pi / 180


def test_the_issue_example_parses_to_si_units():
    got = parse_misalign("x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg")
    np.testing.assert_allclose(got, (0.010, 0.010, 0.005, 1 * DEG, 1 * DEG, 2 * DEG), rtol=1e-12)


def test_units_spaces_case_and_missing_axes():
    got = parse_misalign(" X = 0.5 cm , yaw=3mrad,z=1e-3m, pitch=0.01rad ")
    np.testing.assert_allclose(got, (0.005, 0.0, 0.001, 0.0, 0.01, 0.003), rtol=1e-12)
    assert parse_misalign("y=250um") == pytest.approx((0, 250e-6, 0, 0, 0, 0))


@pytest.mark.parametrize(
    "text, words",
    [
        ("x=10", ["'x=10' has no unit", "length"]),
        ("x=10deg", ["unit 'deg'", "'x=10deg'", "not a length unit"]),
        ("yaw=2mm", ["unit 'mm'", "not a angle unit"]),
        ("w=1mm", ["unknown axis 'w'", "'w=1mm'"]),
        ("x=1mm,x=2mm", ["axis 'x' given twice"]),
        ("x=-1mm", ["'x=-1mm' must be a non-negative bound"]),
        ("x=abcmm", ["cannot read 'x=abcmm'"]),
        ("x=1mm,,y=2mm", ["empty entry"]),
        ("x=1mm,", ["empty entry"]),
        ("", ["empty spec"]),
        ("x:1mm", ["cannot read 'x:1mm'"]),
    ],
)
def test_bad_misalign_names_the_wrong_token(text, words):
    with pytest.raises(ValueError) as exc:
        parse_misalign(text)
    for w in words:
        assert w in str(exc.value)
    assert str(exc.value).startswith("--misalign: ")


def test_uniform_draws_stay_within_the_bounds_and_fill_them():
    m = Misalignment(parse_misalign("x=10mm,y=2mm,yaw=2deg"))
    rng = np.random.default_rng(1)
    draws = np.array([m.draw(rng) for _ in range(4000)])
    bounds = np.array(m.bounds)
    assert np.all(np.abs(draws) <= bounds + 1e-15)
    np.testing.assert_allclose(np.abs(draws).max(axis=0), bounds, rtol=0.01)
    assert np.all(draws[:, [3, 4]] == 0.0)


def test_normal_uses_the_bound_as_one_standard_deviation():
    m = Misalignment(parse_misalign("x=10mm,roll=1deg"), "normal")
    rng = np.random.default_rng(2)
    draws = np.array([m.draw(rng) for _ in range(20000)])
    assert draws[:, 0].std() == pytest.approx(0.010, rel=0.03)
    assert draws[:, 3].std() == pytest.approx(DEG, rel=0.03)
    assert np.abs(draws[:, 0]).max() > 0.025  # not truncated at the bound


def test_misalignment_validation_names_field_and_value():
    with pytest.raises(ValueError, match=r"Misalignment.distribution: expected one of uniform, normal, got 'cauchy'"):
        Misalignment((0.0,) * 6, "cauchy")
    with pytest.raises(ValueError, match=r"Misalignment.bounds\[y\]: expected a non-negative bound, got -1"):
        Misalignment((0.0, -1.0, 0.0, 0.0, 0.0, 0.0))


def test_clearance_and_sweep_lists():
    assert parse_clearances("0.5, 1,2") == (0.0005, 0.001, 0.002)
    with pytest.raises(ValueError, match="--clearance-mm must be between 0 and 50 mm, got 80"):
        parse_clearances("1,80")
    with pytest.raises(ValueError, match="'one' is not a number"):
        parse_clearances("one")
    with pytest.raises(ValueError, match="given twice"):
        parse_clearances("1,1.0")
    assert parse_sweep("force_tol_n=5,10.5,true,slow") == ("force_tol_n", (5, 10.5, True, "slow"))
    with pytest.raises(ValueError, match="expected KEY=V1,V2"):
        parse_sweep("force_tol_n")
    with pytest.raises(ValueError, match="a value repeats"):
        parse_sweep("k=1,1")


def _spec(**kw):
    base = dict(tree="exploratory", sim="kinematic", clearance_m=0.001, misalign=(0.0,) * 6, seed=3)
    base.update(kw)
    return TrialSpec(**base)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"sim": "mujoco"}, "TrialSpec.sim: expected one of kinematic, pybullet, pybullet16, pybullet_compliant, pybullet16_compliant, emulator, got 'mujoco'"),
        ({"tree": ""}, "TrialSpec.tree"),
        ({"clearance_m": 0.2}, "TrialSpec.clearance_m: expected 0 to 0.05 m, got 0.2"),
        ({"misalign": (0.0,) * 5}, "TrialSpec.misalign: expected a tuple of 6 numbers"),
        ({"misalign": (0.0, 0.0, float("nan"), 0.0, 0.0, 0.0)}, r"TrialSpec.misalign\[z\]: expected a finite number"),
        ({"seed": -1}, r"TrialSpec.seed: expected an integer in \[0, 2\*\*63\), got -1"),
        ({"config_json": '{"b": 1, "a": 2}'}, "canonical JSON object"),
        ({"config_json": "[1]"}, "canonical JSON object"),
    ],
)
def test_trial_spec_validation(kw, message):
    with pytest.raises(ValueError, match=message):
        _spec(**kw)


def _result(**kw):
    base = dict(success=False, failure_mode="jammed", sim_time_s=1.0, wall_time_s=0.1, peak_force_n=10.0,
                force_limit_n=500.0, ticks=100, path_length_m=0.2)
    base.update(kw)
    return TrialResult(**base)


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"success": True}, "a successful trial has no failure mode, got 'jammed'"),
        ({"failure_mode": None}, "a failed trial names one of jammed, wedged"),
        ({"failure_mode": "exploded"}, "got 'exploded'"),
        ({"peak_force_n": -1.0}, "TrialResult.peak_force_n: expected a non-negative number, got -1.0"),
        ({"ticks": 1.5}, "TrialResult.ticks: expected a non-negative integer, got 1.5"),
        ({"sim_time_s": float("inf")}, "TrialResult.sim_time_s: expected a finite number"),
    ],
)
def test_trial_result_validation(kw, message):
    with pytest.raises(ValueError, match=message):
        _result(**kw)


def test_both_pickle_and_are_frozen():
    s, r = _spec(config_json='{"a":1}'), _result()
    assert pickle.loads(pickle.dumps(s)) == s and pickle.loads(pickle.dumps(r)) == r
    with pytest.raises(AttributeError):
        s.seed = 4  # type: ignore[misc]
    assert s.config == {"a": 1}
