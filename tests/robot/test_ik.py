"""Inverse kinematics: solutions within the limits, and refusals that say what limited them."""

import math

import numpy as np
import pytest

from autoinsert.robot.ik import ACCEPT_M, ACCEPT_RAD, IKError, solve_ik
from autoinsert.robot.kinematics import Kinematics

SEED = np.array([0.0, -0.6, 2.0, -1.35, 0.0, 0.0])


@pytest.fixture(scope="module")
def kin():
    return Kinematics(None, "plate")


def test_a_reachable_pose_is_solved_to_the_iteration_tolerance(kin):
    q = np.array([0.1, -0.5, 1.9, -1.3, 0.2, 0.1])
    res = solve_ik(kin, _T(kin, q), SEED)
    assert res.position_error_m < 1e-7 and res.rotation_error_rad < 1e-7
    np.testing.assert_allclose(_T(kin, res.q_rad), _T(kin, q), atol=1e-6)


def test_a_pose_beyond_the_reach_names_no_joint_and_gives_the_best_residual(kin):
    T = _T(kin, SEED)
    T[:3, 3] = [3.0, 0.0, 0.5]  # the arm reaches 1.94 m
    with pytest.raises(IKError) as info:
        solve_ik(kin, T, SEED)
    msg = str(info.value)
    assert "no joint solution within the limits reaches the pose" in msg
    best_mm = float(msg.split("the best within the limits is ")[1].split(" mm")[0])
    assert 900.0 < best_mm < 1300.0  # about 3.0 - 1.94 m short: the residual of the best solution, not 0.0


def test_a_pose_needing_the_wrist_past_its_limit_names_that_joint(kin):
    q = SEED.copy()
    q[3] = math.radians(-90.0)
    T = _T(kin, q)
    # pitch the tool a further 5 degrees the way joint 4 would have to go past -90 deg
    c, s = math.cos(math.radians(5)), math.sin(math.radians(5))
    T[:3, :3] = T[:3, :3] @ np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
    with pytest.raises(IKError, match=r"joint 4 \(j4_wrist_pitch\) at its lower limit -90 deg"):
        solve_ik(kin, T, SEED)


def test_a_pose_a_hair_past_a_joint_limit_counts_as_reached_within_the_acceptance(kin):
    q = SEED.copy()
    q[3] = math.radians(-90.0) - 3e-6  # 3 urad past the limit: the best within it is microns away
    res = solve_ik(kin, _T(kin, q), np.array([0.03, -0.58, 2.05, -1.5, -0.04, 0.05]))
    assert res.position_error_m <= ACCEPT_M and res.rotation_error_rad <= ACCEPT_RAD
    assert res.q_rad[3] >= math.radians(-90.0) - 1e-12


def _T(kin, q):
    p = kin.frame_pose(q)
    T = np.eye(4)
    T[:3, :3] = p.rotation
    T[:3, 3] = p.position_m
    return T
