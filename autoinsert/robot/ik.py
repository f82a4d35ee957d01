"""Inverse kinematics of the tool frame by damped least squares on pinocchio's Jacobian.

The Titan II's six joints give a unique solution near a seed; the solver is
the standard closed-loop IK (``log6`` of the pose error, Levenberg-Marquardt
damping) clamped to the joint limits, and it reports failure instead of
returning an approximate answer silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .kinematics import JointLimitError, Kinematics

__all__ = ["IKError", "IKResult", "solve_ik", "pose_matrix", "rpy_matrix"]


class IKError(ValueError):
    """No joint solution reaches the requested pose within the joint limits."""


@dataclass(frozen=True)
class IKResult:
    q_rad: np.ndarray
    position_error_m: float
    rotation_error_rad: float
    iterations: int


def rpy_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rz(yaw) Ry(pitch) Rx(roll), the URDF convention."""
    return pin.rpy.rpyToMatrix(roll_rad, pitch_rad, yaw_rad)


def pose_matrix(position_m: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = position_m
    return T


def solve_ik(
    kin: Kinematics,
    target: np.ndarray,
    q_seed_rad: np.ndarray,
    *,
    frame: str = "tool",
    tol_m: float = 1e-7,
    tol_rad: float = 1e-7,
    max_iter: int = 200,
    damping: float = 1e-6,
) -> IKResult:
    """Joint angles that put ``frame`` at the 4x4 ``target`` pose (base frame), starting from ``q_seed_rad``."""
    target = np.asarray(target, dtype=float)
    if target.shape != (4, 4) or not np.all(np.isfinite(target)):
        raise IKError("target pose must be a finite 4x4 matrix")
    goal = pin.SE3(target[:3, :3], target[:3, 3])
    lo = np.array(kin.model.lower_rad)
    hi = np.array(kin.model.upper_rad)
    q = np.clip(np.asarray(q_seed_rad, dtype=float), lo, hi)
    fid = kin.frame_id(frame)
    err = np.zeros(6)
    for it in range(1, max_iter + 1):
        kin.update(q)
        current = kin.data.oMf[fid]
        err = pin.log6(current.actInv(goal)).vector  # error in the frame's local axes
        if np.linalg.norm(err[:3]) < tol_m and np.linalg.norm(err[3:]) < tol_rad:
            return IKResult(q, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])), it)
        J = pin.computeFrameJacobian(kin.pin_model, kin.data, q, fid, pin.ReferenceFrame.LOCAL)
        J = pin.Jlog6(current.actInv(goal)) @ J
        dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
        step = np.linalg.norm(dq)
        if step > 0.3:
            dq *= 0.3 / step
        q = np.clip(q + dq, lo, hi)
    raise IKError(
        f"no joint solution within the limits reaches the pose (residual {np.linalg.norm(err[:3]) * 1e3:.1f} mm, "
        f"{np.degrees(np.linalg.norm(err[3:])):.2f} deg after {max_iter} iterations)"
    )


def check_reachable(kin: Kinematics, q_rad: np.ndarray) -> None:
    """Raise :class:`JointLimitError` when ``q_rad`` is outside the joint limits."""
    from .kinematics import check_joint_vector

    check_joint_vector(kin.model, q_rad)


__all__ += ["check_reachable", "JointLimitError"]
