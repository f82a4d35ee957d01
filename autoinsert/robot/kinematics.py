"""Kinematics and statics of the Titan II through pinocchio.

A thin class over a pinocchio model built from the generated URDF: forward
kinematics of named frames, frame Jacobians and gravity holding torques
(``computeGeneralizedGravity``). Nothing is re-derived by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .model import ModelError, NominalModel, default_model
from .urdf import PayloadBody, payload_body, urdf_from_model

__all__ = ["Pose", "Kinematics", "check_joint_vector", "JointLimitError"]


class JointLimitError(ValueError):
    """A joint vector is malformed, not finite, or outside the joint limits."""


@dataclass(frozen=True)
class Pose:
    """A frame's pose in the base frame: position [m] and rotation matrix."""

    position_m: np.ndarray
    rotation: np.ndarray

    def as_dict(self) -> dict[str, list]:
        return {"position_m": self.position_m.tolist(), "rotation": self.rotation.tolist()}


def check_joint_vector(model: NominalModel, q_rad: np.ndarray | list[float], *, limits: bool = True) -> np.ndarray:
    """Return ``q_rad`` as a float array after checking shape, finiteness and limits.

    The error names the joint and the bad value, in degrees as the spec gives limits.
    """
    q = np.asarray(q_rad, dtype=float)
    if q.shape != (6,):
        raise JointLimitError(f"expected 6 joint angles, got {q.size}")
    for j, v in zip(model.joints, q):
        if not np.isfinite(v):
            raise JointLimitError(f"joint {j.name}: angle is not a finite number ({v!r})")
        if limits and not (j.lower_rad - 1e-12 <= v <= j.upper_rad + 1e-12):
            deg = float(v) * (180.0 / np.pi)  # a float product: a huge angle is inf here, without a numpy warning
            shown = f"{deg:.3f} deg" if np.isfinite(deg) else f"{float(v):g} rad"
            raise JointLimitError(
                f"joint {j.name}: {shown} is outside its limits "
                f"[{np.degrees(j.lower_rad):g}, {np.degrees(j.upper_rad):g}] deg"
            )
    return q


class Kinematics:
    """Pinocchio kinematics of ``model`` carrying ``payload`` (a name, a body or none)."""

    def __init__(self, model: NominalModel | None = None, payload: str | PayloadBody | None = None) -> None:
        self.model = model or default_model()
        if isinstance(payload, str):
            payload = payload_body(self.model.payload(payload))
        self.payload = payload
        self.urdf = urdf_from_model(self.model, payload)
        self.pin_model: pin.Model = pin.buildModelFromXML(self.urdf)
        self.pin_model.gravity.linear = np.asarray(self.model.gravity_m_s2)
        self.data: pin.Data = self.pin_model.createData()
        self._frame_ids = {f.name: i for i, f in enumerate(self.pin_model.frames)}

    def frame_id(self, name: str) -> int:
        try:
            return self._frame_ids[name]
        except KeyError:
            raise ModelError(f"unknown frame {name!r}") from None

    def joint_placement(self, q_rad: np.ndarray, joint_index: int) -> pin.SE3:
        """Placement of joint ``joint_index`` (1..6) after :meth:`update`."""
        return self.data.oMi[joint_index]

    def update(self, q_rad: np.ndarray) -> None:
        """Run forward kinematics and frame placements for ``q_rad``."""
        pin.forwardKinematics(self.pin_model, self.data, np.asarray(q_rad, dtype=float))
        pin.updateFramePlacements(self.pin_model, self.data)

    def frame_pose(self, q_rad: np.ndarray, frame: str = "tool") -> Pose:
        """Pose of ``frame`` in the base frame at ``q_rad``."""
        self.update(q_rad)
        m = self.data.oMf[self.frame_id(frame)]
        return Pose(position_m=m.translation.copy(), rotation=m.rotation.copy())

    def jacobian(self, q_rad: np.ndarray, frame: str = "tool", world_aligned: bool = True) -> np.ndarray:
        """6x6 frame Jacobian [v; w]; ``world_aligned`` expresses it in base axes at the frame origin."""
        ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED if world_aligned else pin.ReferenceFrame.LOCAL
        return pin.computeFrameJacobian(self.pin_model, self.data, np.asarray(q_rad, dtype=float), self.frame_id(frame), ref)

    def gravity_torque(self, q_rad: np.ndarray) -> np.ndarray:
        """Joint torques [Nm] that hold the arm (and payload) still at ``q_rad``."""
        return pin.computeGeneralizedGravity(self.pin_model, self.data, np.asarray(q_rad, dtype=float)).copy()
