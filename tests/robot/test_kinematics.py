"""Forward kinematics, Jacobians and gravity torques against the spec's test vectors."""

import json
from pathlib import Path

import numpy as np
import pytest

from autoinsert.robot import JointLimitError, Kinematics, check_joint_vector, default_model

VECTORS = json.loads((Path(__file__).parents[1] / "data" / "titan2_fk_vectors.json").read_text())
CASES = VECTORS["cases"]


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics()


@pytest.fixture(scope="module")
def kin_plate() -> Kinematics:
    return Kinematics(payload="plate")


def test_vectors_file_has_cases():
    assert len(CASES) >= 20


@pytest.mark.parametrize("case", CASES, ids=[str(i) for i in range(len(CASES))])
def test_fk_vectors(case, kin, kin_plate):
    q = np.array(case["q_rad"])
    tool = kin.frame_pose(q, "tool")
    np.testing.assert_allclose(tool.position_m, case["tool_position_m"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tool.rotation, case["tool_rotation"], rtol=0, atol=1e-9)
    wrist = kin.frame_pose(q, "wrist_sensor")
    np.testing.assert_allclose(wrist.position_m, case["wrist_sensor_position_m"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(kin.gravity_torque(q), case["gravity_torque_no_payload_nm"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(kin_plate.gravity_torque(q), case["gravity_torque_plate_nm"], rtol=0, atol=1e-6)


def test_payload_does_not_move_the_tool(kin, kin_plate):
    q = np.array(CASES[3]["q_rad"])
    np.testing.assert_allclose(kin.frame_pose(q).position_m, kin_plate.frame_pose(q).position_m, atol=1e-12)


def test_jacobian_matches_finite_differences(kin):
    q = np.array(CASES[1]["q_rad"])
    J = kin.jacobian(q, "tool")
    h = 1e-7
    p0 = kin.frame_pose(q).position_m
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        dp = (kin.frame_pose(q + dq).position_m - p0) / h
        np.testing.assert_allclose(J[:3, i], dp, atol=1e-5)


def test_rotation_is_orthonormal_everywhere(kin):
    rng = np.random.default_rng(3)
    m = default_model()
    for _ in range(20):
        q = rng.uniform(m.lower_rad, m.upper_rad)
        R = kin.frame_pose(q).rotation
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_max_reach_is_the_published_1_94_m(kin):
    p = kin.frame_pose(np.zeros(6)).position_m
    shoulder = np.array([0.2, 0.0, 0.25])
    assert np.linalg.norm(p - shoulder) + 0.2 == pytest.approx(1.94, abs=1e-9)


def test_joint_vector_errors_name_the_joint():
    m = default_model()
    with pytest.raises(JointLimitError, match="j2_shoulder_pitch: 60.000 deg is outside its limits"):
        check_joint_vector(m, np.radians([0, 60, 0, 0, 0, 0]))
    with pytest.raises(JointLimitError, match="j3_elbow_pitch: angle is not a finite number"):
        check_joint_vector(m, [0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(JointLimitError, match="expected 6 joint angles, got 5"):
        check_joint_vector(m, [0, 0, 0, 0, 0])
