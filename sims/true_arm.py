"""The testbed's "true" arm: the nominal model plus hidden geometric and elastic errors.

The controller never sees these: it gets the nominal model and whatever it
identifies from measurements. Errors use the effect vocabulary of
``docs/measurement_logs.md`` (joint_offset, link_length, joint_compliance,
base_tilt, tool_offset), so a log made here can be explained by the
discrepancy workflow in the same terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from autoinsert.robot.model import FrameSpec, ModelError, NominalModel

__all__ = ["ArmErrors", "true_model", "resolver_reading"]


def _six(name: str, v: tuple[float, ...]) -> None:
    if len(v) != 6 or not all(math.isfinite(x) for x in v):
        raise ModelError(f"ArmErrors.{name}: expected 6 finite values, got {v!r}")


@dataclass(frozen=True)
class ArmErrors:
    """Hidden errors of the true arm (SI units, vocabulary of the measurement-log spec).

    - ``joint_offset_rad``: true angle = reading + offset.
    - ``link_length_m``: the x component of each joint's origin is longer by this.
    - ``joint_compliance_rad_per_nm``: true angle = reading - c * tau (tau the joint's load torque).
    - ``base_tilt_rad``: (about x, about y) rotation of the whole arm.
    - ``tool_offset_m``: the tool point sits this much further along the tool axes.
    - ``cyclic_error_rad``: resolver/coupling eccentricity, reading = ... + A sin(q_true)
      (outside the measurement-log vocabulary: what a polynomial model only approximates).
    """

    joint_offset_rad: tuple[float, ...] = (0.0,) * 6
    link_length_m: tuple[float, ...] = (0.0,) * 6
    joint_compliance_rad_per_nm: tuple[float, ...] = (0.0,) * 6
    base_tilt_rad: tuple[float, float] = (0.0, 0.0)
    tool_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cyclic_error_rad: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        _six("joint_offset_rad", self.joint_offset_rad)
        _six("link_length_m", self.link_length_m)
        _six("joint_compliance_rad_per_nm", self.joint_compliance_rad_per_nm)
        _six("cyclic_error_rad", self.cyclic_error_rad)
        if any(c < 0 for c in self.joint_compliance_rad_per_nm):
            raise ModelError(f"ArmErrors.joint_compliance_rad_per_nm: must be >= 0, got {self.joint_compliance_rad_per_nm!r}")

    @classmethod
    def none(cls) -> "ArmErrors":
        """A perfect arm: the nominal model is the truth."""
        return cls()

    @classmethod
    def testbed_default(cls) -> "ArmErrors":
        """The testbed's hidden errors: plausible machining, assembly and elastic errors.

        Sized so that the uncorrected absolute accuracy over the workspace is of
        the thesis' order (about 35 mm RMS; benchmarks/accuracy.py measures it):
        joint zero offsets of about a degree, link-length errors under a
        centimetre, a 2-3 mrad base tilt, a few millimetres of tool offset, joint compliance
        of a few mrad under the arm's own gravity load, and sub-mrad cyclic
        errors on the shoulder and elbow.
        """
        return cls(
            joint_offset_rad=tuple(math.radians(d) for d in (1.20, -1.75, 1.50, -1.90, 1.25, 0.75)),
            link_length_m=(0.0, 0.008, -0.006, 0.009, -0.004, 0.003),
            joint_compliance_rad_per_nm=(0.0, 5e-6, 8e-6, 1.2e-5, 0.0, 0.0),
            base_tilt_rad=(0.0020, -0.0030),
            tool_offset_m=(0.006, -0.004, 0.003),
            cyclic_error_rad=(0.0, 0.0004, 0.0004, 0.0, 0.0, 0.0),
        )


def true_model(nominal: NominalModel, errors: ArmErrors) -> NominalModel:
    """The nominal model with the geometric errors built into its joint origins and tool frame."""
    joints = []
    for i, j in enumerate(nominal.joints):
        xyz = (j.origin_xyz_m[0] + errors.link_length_m[i], j.origin_xyz_m[1], j.origin_xyz_m[2])
        rpy = j.origin_rpy_rad
        if i == 0:
            rpy = (rpy[0] + errors.base_tilt_rad[0], rpy[1] + errors.base_tilt_rad[1], rpy[2])
        joints.append(replace(j, origin_xyz_m=xyz, origin_rpy_rad=rpy))
    frames = []
    for f in nominal.frames:
        if f.name == "tool":
            f = FrameSpec(f.name, f.parent, tuple(a + b for a, b in zip(f.xyz_m, errors.tool_offset_m)), f.rpy_rad)  # type: ignore[arg-type]
        frames.append(f)
    return replace(nominal, joints=tuple(joints), frames=tuple(frames))


def resolver_reading(q_true_rad: np.ndarray, joint_torque_nm: np.ndarray, errors: ArmErrors) -> np.ndarray:
    """The (unquantized) angle each resolver sees: true - offset + compliance * load torque + cyclic error."""
    q = np.asarray(q_true_rad)
    return (
        q
        - np.asarray(errors.joint_offset_rad)
        + np.asarray(errors.joint_compliance_rad_per_nm) * np.asarray(joint_torque_nm)
        + np.asarray(errors.cyclic_error_rad) * np.sin(q)
    )
