"""Inverse kinematics of the tool frame by damped least squares on pinocchio's Jacobian.

The Titan II's six joints give a unique solution near a seed; the solver is
the standard closed-loop IK (``log6`` of the pose error, Levenberg-Marquardt
damping) clamped to the joint limits, and it reports failure instead of
returning an approximate answer silently.
"""

from __future__ import annotations

import math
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


def _limits(kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
    """The joint limits as arrays (cached on the kinematics: the model is frozen)."""
    cached = kin.__dict__.get("_ik_limits")
    if cached is None:
        cached = (np.array(kin.model.lower_rad, dtype=float), np.array(kin.model.upper_rad, dtype=float))
        kin.__dict__["_ik_limits"] = cached
    return cached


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
    lo, hi = _limits(kin)
    q = np.minimum(np.maximum(np.asarray(q_seed_rad, dtype=float), lo), hi)
    fid = kin.frame_id(frame)
    model, data = kin.pin_model, kin.data
    damp = damping * np.eye(6)
    local = pin.ReferenceFrame.LOCAL
    tol_m2, tol_rad2 = tol_m * tol_m, tol_rad * tol_rad
    err = np.zeros(6)
    for it in range(1, max_iter + 1):
        # one kinematic pass gives the frame placement and the joint Jacobians
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        delta = data.oMf[fid].actInv(goal)
        err = pin.log6(delta).vector  # error in the frame's local axes
        ep, er = err[:3], err[3:]
        if float(ep @ ep) < tol_m2 and float(er @ er) < tol_rad2:
            return IKResult(q, math.sqrt(float(ep @ ep)), math.sqrt(float(er @ er)), it)
        J = pin.Jlog6(delta) @ pin.getFrameJacobian(model, data, fid, local)
        dq = J.T @ np.linalg.solve(J @ J.T + damp, err)
        step = math.sqrt(float(dq @ dq))
        if step > 0.3:
            dq *= 0.3 / step
        q = np.minimum(np.maximum(q + dq, lo), hi)
    raise IKError(
        f"no joint solution within the limits reaches the pose (residual {np.linalg.norm(err[:3]) * 1e3:.1f} mm, "
        f"{np.degrees(np.linalg.norm(err[3:])):.2f} deg after {max_iter} iterations)"
    )


def check_reachable(kin: Kinematics, q_rad: np.ndarray) -> None:
    """Raise :class:`JointLimitError` when ``q_rad`` is outside the joint limits."""
    from .kinematics import check_joint_vector

    check_joint_vector(kin.model, q_rad)


__all__ += ["check_reachable", "JointLimitError"]
