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

__all__ = ["IKError", "IKResult", "solve_ik", "pose_matrix", "rpy_matrix", "ACCEPT_M", "ACCEPT_RAD"]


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


#: A pose reached this closely counts as reached: far below what the arm resolves (a resolver count is 1.5 mrad,
#: 1-2 mm at the plate). The iteration's own tolerances are tighter; at a joint limit it may creep towards them
#: for ever, with a residual this small.
ACCEPT_M = 1e-5
ACCEPT_RAD = 1e-5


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
    """Joint angles that put ``frame`` at the 4x4 ``target`` pose (base frame), starting from ``q_seed_rad``.

    Iterates until the residual is within ``tol_m`` / ``tol_rad``; after
    ``max_iter`` iterations the best iterate is still the answer if it is
    within :data:`ACCEPT_M` / :data:`ACCEPT_RAD`. Otherwise :class:`IKError`
    says which joints the best solution within the limits holds at a limit,
    and how far that solution is from the pose.
    """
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
    best: tuple[float, float, np.ndarray] | None = None  # (position, rotation residual, q) of the best iterate
    for it in range(1, max_iter + 1):
        # one kinematic pass gives the frame placement and the joint Jacobians
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, fid)
        delta = data.oMf[fid].actInv(goal)
        err = pin.log6(delta).vector  # error in the frame's local axes
        ep, er = err[:3], err[3:]
        ep2, er2 = float(ep @ ep), float(er @ er)
        if ep2 < tol_m2 and er2 < tol_rad2:
            return IKResult(q, math.sqrt(ep2), math.sqrt(er2), it)
        if best is None or ep2 / ACCEPT_M**2 + er2 / ACCEPT_RAD**2 < best[0] ** 2 / ACCEPT_M**2 + best[1] ** 2 / ACCEPT_RAD**2:
            best = (math.sqrt(ep2), math.sqrt(er2), q)
        J = pin.Jlog6(delta) @ pin.getFrameJacobian(model, data, fid, local)
        dq = J.T @ np.linalg.solve(J @ J.T + damp, err)
        step = math.sqrt(float(dq @ dq))
        if step > 0.3:
            dq *= 0.3 / step
        q = np.minimum(np.maximum(q + dq, lo), hi)
    assert best is not None
    pos, rot, q_best = best
    if pos <= ACCEPT_M and rot <= ACCEPT_RAD:
        return IKResult(q_best, pos, rot, max_iter)
    raise IKError(f"no joint solution within the limits reaches the pose: {_limited(kin, q_best, lo, hi)}; "
                  f"the best within the limits is {pos * 1e3:.1f} mm and {math.degrees(rot):.2f} deg from it "
                  f"(after {max_iter} iterations)")


def _limited(kin: Kinematics, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
    """Which joints ``q`` holds at a limit, in words."""
    at = []
    for i, (v, a, b) in enumerate(zip(q.tolist(), lo.tolist(), hi.tolist())):
        if v <= a + 1e-9 or v >= b - 1e-9:
            which, lim = ("lower", a) if v <= a + 1e-9 else ("upper", b)
            at.append(f"joint {i + 1} ({kin.model.joints[i].name}) at its {which} limit {math.degrees(lim):g} deg")
    return ", ".join(at) if at else "no joint is at a limit (the pose is outside the arm's reach)"


def check_reachable(kin: Kinematics, q_rad: np.ndarray) -> None:
    """Raise :class:`JointLimitError` when ``q_rad`` is outside the joint limits."""
    from .kinematics import check_joint_vector

    check_joint_vector(kin.model, q_rad)


__all__ += ["check_reachable", "JointLimitError"]
