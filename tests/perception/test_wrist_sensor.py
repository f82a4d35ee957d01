"""Wrist sensor: eq. 2-2 combination, eq. 2-4 calibration, zeroing, averaging, payload gravity, bad input."""

import json
import math

import numpy as np
import pinocchio as pin
import pytest

from autoinsert.perception.wrist import (
    AveragingWindow,
    GravityCompensator,
    HungMassSample,
    PayloadModel,
    WristCalibration,
    WristCalibrationError,
    WristNoiseModel,
    WristReading,
    ZeroReference,
    combination_vector,
    fit_calibration_matrix,
    fit_wrist_calibration,
    ideal_wrench,
    identify_payload,
)
from autoinsert.robot.model import default_model
from sims.sensors import WristBridgeModel
from sims.true_arm import ArmErrors

MODEL = default_model()
POINTS = ((0.13, 0.0, 0.0), (0.28, 0.30, 0.0), (0.18, 0.0, 0.30), (0.38, -0.25, -0.25), (0.03, -0.30, 0.20))


def _hidden_sensor(seed: int = 7) -> WristBridgeModel:
    """The testbed's own bridge model: used here only to make readings and to check answers."""
    return WristBridgeModel.make(MODEL.wrist_noise.mean, MODEL.wrist_noise.stddev, seed)


def _directions(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    u = rng.normal(size=(n, 3))
    return list(u / np.linalg.norm(u, axis=1, keepdims=True))


def _samples(sensor, *, noise_rng=None, n_read=1, belief_error_rad=0.05, points=POINTS, n_poses=12, seed=0):
    """Hung-mass samples: every mass at every point, gravity in ``n_poses`` directions; believed directions off."""
    rng = np.random.default_rng(seed)
    zero = ZeroReference(combination_vector(sensor.bridges(np.zeros(6), None)), np.eye(6) * 1e-8, 100)
    out = []
    for pose, u in enumerate(_directions(n_poses, rng)):
        believed = pin.exp3(rng.normal(size=3) * belief_error_rad / math.sqrt(3)) @ u
        for m in (10.0, 25.0, 45.0):
            for p in points:
                w = ideal_wrench(m, np.array(p), u)
                b = np.mean([sensor.bridges(w, noise_rng) for _ in range(n_read)], axis=0)
                out.append(HungMassSample(combination_vector(b) - zero.offset_v, n_read, m, np.array(p), believed, pose))
    return out, zero


def _max_relative_error(cal: WristCalibration, sensor: WristBridgeModel, rng: np.random.Generator) -> float:
    b0 = sensor.bridges(np.zeros(6), None)
    worst = 0.0
    for _ in range(200):
        w = np.concatenate([rng.normal(0, 200, 3), rng.normal(0, 50, 3)])
        est = cal.wrench(sensor.bridges(w, None)) - cal.wrench(b0)
        worst = max(worst, float(np.max(np.abs(est - w)) / np.linalg.norm(w[:3])))
    return worst


def test_combination_vector_is_eq_2_2():
    b = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])  # Ah Av Bh Bv Ch Cv Dh Dv
    Ah, Av, Bh, Bv, Ch, Cv, Dh, Dv = b
    expected = [Ch - Ah, Bh - Dh, Av + Bv + Cv + Dv, Av - Cv, Dv - Bv, Ah + Bh + Ch + Dh]
    np.testing.assert_allclose(combination_vector(b), expected)
    np.testing.assert_allclose(combination_vector(np.stack([b, 2 * b])), [expected, 2 * np.array(expected)])


def test_pseudo_inverse_recovers_the_matrix_and_reports_the_design():
    rng = np.random.default_rng(0)
    C = np.diag([100, 100, 150, 10, 10, 8.0]) @ (np.eye(6) + rng.uniform(-0.1, 0.1, (6, 6)))
    V = rng.normal(size=(6, 40))
    C_fit, cond, res = fit_calibration_matrix(V, C @ V)
    np.testing.assert_allclose(C_fit, C, rtol=1e-10)
    assert cond == pytest.approx(np.linalg.cond(V))
    assert np.max(np.abs(res)) < 1e-9
    with pytest.raises(WristCalibrationError, match="ill-conditioned"):
        fit_calibration_matrix(np.vstack([V[:5], V[4:5]]), C @ V)


def test_hung_masses_identify_the_hidden_sensor_despite_wrong_gravity_directions():
    sensor = _hidden_sensor()
    samples, zero = _samples(sensor, belief_error_rad=0.05)  # 3 degrees, as the nominal kinematics on this arm
    cal = fit_wrist_calibration(samples, zero)
    assert _max_relative_error(cal, sensor, np.random.default_rng(1)) < 1e-6
    assert max(cal.fit.residual_rms) < 1e-6
    assert cal.fit.gravity_correction_max_deg > 1.0
    assert max(cal.fit.residual_rms_nominal_gravity[:3]) > 2.0  # eq. 2-4 alone with those directions: newtons off
    plain = fit_wrist_calibration(samples, zero, refine_gravity=False)
    assert _max_relative_error(plain, sensor, np.random.default_rng(1)) > 0.01


def test_noisy_experiment_gives_a_calibration_within_a_few_tenths_of_a_percent():
    sensor = _hidden_sensor()
    samples, zero = _samples(sensor, noise_rng=np.random.default_rng(5), n_read=60, seed=2)
    cal = fit_wrist_calibration(samples, zero)
    # residual ~ the noise of a 60-reading mean (Table 2 / sqrt(60))
    assert cal.fit.residual_rms[2] < 2 * 5.94 / math.sqrt(60)
    assert _max_relative_error(cal, sensor, np.random.default_rng(3)) < 0.01


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n_poses=1), "too small"),
        (dict(points=((0.13, 0.0, 0.0), (0.25, 0.0, 0.0))), "ill-conditioned calibration set: the masses hang at points along one line"),
    ],
)
def test_weak_designs_are_refused(kwargs, message):
    samples, zero = _samples(_hidden_sensor(), **kwargs)
    with pytest.raises(WristCalibrationError, match=message):
        fit_wrist_calibration(samples, zero)


def test_gravity_along_one_direction_is_ill_conditioned():
    sensor = _hidden_sensor()
    samples, zero = _samples(sensor)
    u = np.array([0.0, 0.0, -1.0])
    same = [HungMassSample(s.combination_v, 1, s.mass_kg, s.point_sensor_m, u, s.pose) for s in samples]
    with pytest.raises(WristCalibrationError, match="fewer than 3 independent directions"):
        fit_wrist_calibration(same, zero)


def test_nan_bridges_and_bad_samples_are_refused():
    with pytest.raises(ValueError, match="bridges_v: element \\(3,\\) is not a finite number"):
        combination_vector(np.array([0, 0, 0, np.nan, 0, 0, 0, 0.0]))
    with pytest.raises(ValueError, match="HungMassSample.mass_kg"):
        HungMassSample(np.zeros(6), 1, -1.0, np.zeros(3), np.array([0, 0, -1.0]), 0)
    with pytest.raises(ValueError, match="gravity_dir_sensor: expected a unit 3-vector"):
        HungMassSample(np.zeros(6), 1, 1.0, np.zeros(3), np.array([0, 0, -2.0]), 0)
    w = AveragingWindow(3)
    with pytest.raises(ValueError, match="not a finite number"):
        w.push(np.full(8, np.nan))
    with pytest.raises(ValueError, match="no readings yet"):
        w.mean()


def test_zeroing_averaging_and_the_noise_model():
    sensor = _hidden_sensor()
    rng = np.random.default_rng(0)
    unloaded = np.array([sensor.bridges(np.zeros(6), rng) for _ in range(2000)])
    zero = ZeroReference.from_readings(unloaded)
    np.testing.assert_allclose(zero.offset_v, combination_vector(sensor.bridges(np.zeros(6), None)), atol=0.01)
    w = AveragingWindow(4)
    for k in range(6):
        w.push(np.full(8, float(k)))
    mean, n = w.mean()
    assert n == 4 and w.full
    np.testing.assert_allclose(mean, combination_vector(np.full(8, 3.5)))  # readings 2..5
    table = WristNoiseModel.table2()
    assert table.std == pytest.approx(MODEL.wrist_noise.stddev)
    np.testing.assert_allclose(np.sqrt(np.diag(table.covariance(100))), np.array(table.std) / 10)


def test_payload_identification_needs_no_kinematics():
    rng = np.random.default_rng(4)
    m, com = 18.0, np.array([0.38, 0.002, -0.035])
    readings = []
    for u in _directions(5, rng):
        f = m * 9.81 * u
        readings.append(WristReading(np.concatenate([f, np.cross(com, f)]), np.eye(6) * 1e-4, 100))
    p = identify_payload(readings, name="plate")
    assert p.mass_kg == pytest.approx(m)
    np.testing.assert_allclose(p.com_sensor_m, com, atol=1e-9)
    with pytest.raises(WristCalibrationError, match="need at least 2 orientations"):
        identify_payload(readings[:1])
    with pytest.raises(WristCalibrationError, match="ill-conditioned payload identification"):
        identify_payload([readings[0], readings[0]])


def test_gravity_compensation_with_a_reference_cancels_the_arms_orientation_error():
    """The 'nominal' sensor rotation is 3 deg off; a free-space reference removes that error."""
    payload = PayloadModel("plate", 18.0, (0.38, 0.0, -0.035))
    error = pin.exp3(np.radians([1.0, -2.0, 2.0]))

    def true_rotation(q):
        return pin.exp3(np.asarray(q[:3]))

    def nominal_rotation(q):
        return true_rotation(q) @ error.T

    g = np.array([0.0, 0.0, -9.81])

    def reading(q, contact):
        w = payload.gravity_wrench(true_rotation(q).T @ g) + contact
        return WristReading(w, np.diag([0.25] * 3 + [0.001] * 3), 100)

    contact = np.array([10.0, -5.0, 80.0, 3.0, -20.0, 1.0])
    q_ref, q = np.array([0.1, -0.05, 0.3]), np.array([0.12, -0.03, 0.31])
    comp = GravityCompensator(payload, nominal_rotation)
    no_ref = comp.contact_wrench(reading(q, contact), q).wrench - contact
    assert np.linalg.norm(no_ref[:3]) > 5.0  # newtons off without a reference
    comp.set_reference(reading(q_ref, np.zeros(6)), q_ref)
    with_ref = comp.contact_wrench(reading(q, contact), q)
    # left: the 3 deg error acting on the 2 deg change of orientation since the reference (second order)
    np.testing.assert_allclose(with_ref.wrench, contact, atol=0.3)
    assert np.linalg.norm(with_ref.wrench[:3] - contact[:3]) < np.linalg.norm(no_ref[:3]) / 20
    assert with_ref.covariance[0, 0] > reading(q, contact).covariance[0, 0]  # carries the reference's noise too
    # the tilt (not the rotation about the vertical) comes back from the measured gravity
    z = np.array([0.0, 0.0, 1.0])

    def tilt_error_deg(R):
        return np.degrees(np.arccos(np.clip((R.T @ z) @ (true_rotation(q).T @ z), -1, 1)))

    assert tilt_error_deg(nominal_rotation(q)) > 1.5
    assert tilt_error_deg(comp.tilt_corrected_rotation(q)) < 0.1
    with pytest.raises(ValueError, match="does not carry the payload's weight"):
        comp.set_reference(WristReading(np.zeros(6), np.eye(6), 10), q_ref)


def test_calibration_file_round_trip_and_bad_files(tmp_path):
    samples, zero = _samples(_hidden_sensor())
    cal = fit_wrist_calibration(samples, zero).with_payload(PayloadModel("plate", 18.0, (0.38, 0.0, -0.03)))
    path = tmp_path / "wrist.json"
    cal.save(path)
    raw = json.loads(path.read_text())
    assert raw["format"] == "autoinsert-wrist-calibration" and raw["version"] == 1
    assert {"matrix", "zero_offset_v", "fit", "noise_std_per_reading", "payload"} <= set(raw)
    assert raw["fit"]["condition_number"] > 1
    back = WristCalibration.load(path)
    np.testing.assert_allclose(back.matrix, cal.matrix)
    assert back.payload == cal.payload
    raw["version"] = 99
    path.write_text(json.dumps(raw))
    with pytest.raises(WristCalibrationError, match="version 99"):
        WristCalibration.load(path)
    path.write_text("{}")
    with pytest.raises(WristCalibrationError, match="not a wrist calibration"):
        WristCalibration.load(path)
    with pytest.raises(WristCalibrationError, match="cannot read"):
        WristCalibration.load(tmp_path / "missing.json")


def test_testbed_experiment_identifies_the_sensor(small_calibration):
    """The hung-mass experiment on the pybullet testbed, judged against the hidden sensor (evaluation only).

    The calibrated moments refer to the end-effector frame the masses hang in:
    the tool offset error of the true arm is absorbed (M - d x F).
    """
    cal = small_calibration
    sensor = _hidden_sensor(7)
    d = np.array(ArmErrors.testbed_default().tool_offset_m)
    rng = np.random.default_rng(0)
    b0 = sensor.bridges(np.zeros(6), None)
    worst = 0.0
    for _ in range(100):
        w = np.concatenate([rng.normal(0, 200, 3), rng.normal(0, 50, 3)])
        est = cal.wrench(sensor.bridges(w, None)) - cal.wrench(b0)
        expected = np.concatenate([w[:3], w[3:] - np.cross(d, w[:3])])
        worst = max(worst, float(np.max(np.abs(est - expected)) / np.linalg.norm(w[:3])))
    assert worst < 0.01
    assert cal.fit.condition_number < 50
    assert cal.fit.gravity_correction_max_deg > 1.0  # the nominal kinematics were degrees off
    np.testing.assert_allclose(cal.noise_std, MODEL.wrist_noise.stddev, rtol=0.15)  # Table 2
    assert cal.payload is not None and cal.payload.mass_kg == pytest.approx(18.0, abs=0.1)
