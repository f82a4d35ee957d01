"""GEC: identification on logs whose errors are known, compensation, calibration files, bad input."""

import json

import numpy as np
import pinocchio as pin
import pytest

from autoinsert.cli import main
from autoinsert.measurement_logs import PoseLog, write_pose_log
from autoinsert.robot import Kinematics, default_model
from autoinsert.robot.gec import GECError, GECModel, fit_gec
from autoinsert.robot.ik import rpy_matrix
from sims.theodolite import sample_configurations, theodolite_log


def _perturbed_log(n: int, seed: int) -> PoseLog:
    """Tool positions of a pinocchio model whose joint placements are displaced by known small errors.

    Built independently of the GEC regressor: the perturbation is applied to the model itself.
    """
    rng = np.random.default_rng(seed)
    kin = Kinematics()
    m = kin.pin_model.copy()
    for j in range(1, 7):
        m.jointPlacements[j] = m.jointPlacements[j] * pin.exp6(pin.Motion(rng.normal(0, [3e-3] * 3 + [5e-3] * 3)))
    d = m.createData()
    fid = m.getFrameId("tool", pin.FrameType.BODY)
    q = sample_configurations(n, rng)
    xyz = []
    for qi in q:
        pin.framesForwardKinematics(m, d, qi)
        xyz.append(d.oMf[fid].translation.copy())
    return PoseLog(q, ("empty",) * n, np.array(xyz))


def test_constant_errors_are_identified_exactly():
    log = _perturbed_log(120, 1)
    gec = fit_gec(log.subset(np.arange(100)), 0, holdout=log.subset(np.arange(100, 120)))
    r = gec.report
    assert r.rms_holdout_before_m > 0.01
    # eq. 3-11 is first order: errors of a few mrad leave (5e-3)^2 * 1.5 m, tens of micrometres
    assert r.rms_holdout_after_m < 1e-4
    assert r.rank == 25 and r.n_parameters == 42


@pytest.fixture(scope="module")
def testbed_log() -> PoseLog:
    rng = np.random.default_rng(5)
    q = sample_configurations(400, rng)
    payloads = [("empty", "plate", "heavy")[i % 3] for i in rng.permutation(400)]
    return theodolite_log(q, payloads, seed=5)


def test_gec_on_the_simulated_theodolite(testbed_log):
    fit, hold = testbed_log.subset(np.arange(350)), testbed_log.subset(np.arange(350, 400))
    g0 = fit_gec(fit, 0, holdout=hold).report
    g2 = fit_gec(fit, 2, holdout=hold).report
    assert 25e-3 < g0.rms_holdout_before_m < 50e-3  # the testbed arm is about as bad as the thesis' (34 mm)
    assert g0.rms_holdout_after_m < 6e-3
    assert g2.rms_holdout_after_m < g0.rms_holdout_after_m
    assert g2.rms_holdout_after_m < 2.5e-3  # resolver quantization and theodolite noise remain
    assert g2.condition_number < 1e6


def test_compensation_puts_the_predicted_real_tool_on_target(testbed_log):
    gec = fit_gec(testbed_log, 2)
    kin = Kinematics(payload="plate")
    target = np.eye(4)
    target[:3, :3] = rpy_matrix(0, 0, 0.1)
    target[:3, 3] = [1.3, 0.1, 0.05]
    q = gec.corrected_joints(kin, target, np.array([0.0, -0.6, 2.0, -1.35, 0, 0]), "plate", iterations=6)
    np.testing.assert_allclose(gec.predict_position(q, "plate"), target[:3, 3], atol=1e-6)
    assert np.linalg.norm(kin.frame_pose(q).position_m - target[:3, 3]) > 5e-3  # it did correct something


def test_calibration_file_round_trip(tmp_path, testbed_log):
    gec = fit_gec(testbed_log, 1)
    path = tmp_path / "gec.json"
    gec.save(path)
    raw = json.loads(path.read_text())
    assert raw["format"] == "autoinsert-gec" and raw["version"] == 1 and raw["order"] == 1
    assert raw["fit"]["rank"] == gec.report.rank
    back = GECModel.load(path)
    q = testbed_log.q_rad[7]
    np.testing.assert_allclose(back.predict_error(q, "heavy"), gec.predict_error(q, "heavy"), atol=1e-15)
    raw["version"] = 99
    path.write_text(json.dumps(raw))
    with pytest.raises(GECError, match="calibration version 99"):
        GECModel.load(path)


def test_too_few_and_degenerate_poses_are_refused():
    log = _perturbed_log(40, 2)
    with pytest.raises(GECError, match="40 poses are too few for an order-2 model"):
        fit_gec(log, 2)
    only_j1 = PoseLog(np.tile(log.q_rad[0], (40, 1)), log.payloads, log.xyz_m)
    only_j1.q_rad[:, 0] = np.linspace(-1, 1, 40)
    with pytest.raises(GECError, match="rank-deficient fit"):
        fit_gec(only_j1, 0)


def _cli(argv, capsys):
    code = main(argv)
    return code, capsys.readouterr()


def test_cli_calibrate_writes_a_file(tmp_path, capsys, testbed_log):
    log = tmp_path / "poses.csv"
    write_pose_log(log, testbed_log)
    out = tmp_path / "gec.json"
    code, cap = _cli(["calibrate", "gec", str(log), "--order", "2", "-o", str(out), "--json"], capsys)
    assert code == 0
    stats = json.loads(cap.out)
    assert stats["n_fit"] == 350 and stats["n_holdout"] == 50
    assert stats["rms_holdout_after_m"] < 2.5e-3 and out.exists()


def _nan_in_x(text: str) -> str:
    lines = text.splitlines()
    fields = lines[3].split(",")
    fields[7] = "nan"
    lines[3] = ",".join(fields)
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("payload,", "load,", 1), "missing column payload"),
        (lambda t: t.replace(",plate,", ",anvil,", 1), "unknown payload 'anvil'"),
        (_nan_in_x, "line 4: column x is nan"),
    ],
    ids=["missing-column", "unknown-payload", "nan"],
)
def test_cli_bad_logs_exit_2_and_write_nothing(tmp_path, capsys, testbed_log, edit, message):
    log = tmp_path / "poses.csv"
    write_pose_log(log, testbed_log)
    log.write_text(edit(log.read_text()))
    out = tmp_path / "gec.json"
    code, cap = _cli(["calibrate", "gec", str(log), "-o", str(out)], capsys)
    assert code == 2 and message in cap.err and not out.exists()


def test_cli_too_few_poses_and_wrench_log(tmp_path, capsys, testbed_log):
    log = tmp_path / "few.csv"
    write_pose_log(log, testbed_log.subset(np.arange(30)))
    out = tmp_path / "gec.json"
    code, cap = _cli(["calibrate", "gec", str(log), "--order", "2", "-o", str(out)], capsys)
    assert code == 2 and "too few for an order-2 model" in cap.err and not out.exists()
    wrench = tmp_path / "wrench.csv"
    wrench.write_text("q1,q2,q3,q4,q5,q6,payload,fx,fy,fz,tx,ty,tz\n0,0,0,0,0,0,plate,0,0,-176,0,1,0\n")
    code, cap = _cli(["calibrate", "gec", str(wrench), "-o", str(out)], capsys)
    assert code == 2 and "this is a wrench log" in cap.err


def test_model_mismatch_is_refused(tmp_path, testbed_log):
    gec = fit_gec(testbed_log, 0)
    path = tmp_path / "gec.json"
    gec.save(path)
    from dataclasses import replace

    m = default_model()
    other = replace(m, joints=(replace(m.joints[0], origin_xyz_m=(0.01, 0.0, 0.0)),) + m.joints[1:])
    with pytest.raises(GECError, match="different nominal model"):
        GECModel.load(path, other)
