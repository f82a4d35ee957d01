"""The arm's structural compliance, lumped at the grip, as pure numpy functions.

The real Titan II's links and joints bend under load: the elastic errors the
GEC's elastic term models (thesis 3.3, Meggiolaro) are that deflection under
the gravity load. The structure sits on the link side of the joints' seal
friction, so it yields to a contact even while every joint is stuck. A testbed
of rigid links does not: its contact stiffness is that of pybullet's solver,
kilonewtons per millimetre.

The testbed's hidden errors give the joints' compliance ``C``
(``ArmErrors.joint_compliance_rad_per_nm``: the parallel pitch joints 2-4; the
others carry no gravity torque and no calibration sees theirs). Their
deflection moves the tool in the plane of those joints: along the tool's x and
z and about its y when the wrist's yaw and roll are near zero, as over the
receptacle. There the testbed lumps it at the tool frame: three passive joints
between the tool and the payload (:data:`autoinsert.robot.urdf.DEFLECTION_JOINTS`)
carry the stiffness ``inv(S)``, ``S`` the (x, z, ry) block of the Cartesian
compliance ``J C J^T`` (``J`` the tool-frame Jacobian at the arm's pose), and a
modal damping (the same ratio in every mode of the payload on that spring).
The static payload load is fed to those joints, so the plate hangs exactly
where the rigid testbed holds it (the gravity deflection stays in the resolver
readings, where the calibrations see it) and only contact and inertial loads
deflect it. Small deflections: the joint coordinates are those components of
the payload's tool-frame twist.

Why only that plane and not the wrist joints too: their compliance is not
known, and lumping a stiff spring beyond the light wrist links makes modes
(the roll link's 0.02 kg m2 on a spring) that pybullet's 1 ms step cannot
integrate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autoinsert.robot.model import ModelError
from autoinsert.robot.urdf import DEFLECTION_AXES

__all__ = ["StructureParams", "TWIST_AXES", "lumped_stiffness", "modal_damping", "payload_load", "deflection_torques"]

#: the twist components ``[v; w]`` the deflection joints move, in their order
TWIST_AXES = tuple(index for _, _, index in DEFLECTION_AXES)


@dataclass(frozen=True)
class StructureParams:
    """The lumped structure's damping: ``damping_ratio`` of every mode (*chosen*: 5 %, within the 2-5 % of
    bolted steel and aluminium structures). Its stiffness comes from the arm's joint compliance."""

    damping_ratio: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.damping_ratio) and 0 <= self.damping_ratio <= 1):
            raise ModelError(f"StructureParams.damping_ratio: expected [0, 1], got {self.damping_ratio!r}")


def _block(matrix: np.ndarray) -> np.ndarray:
    return np.asarray(matrix, dtype=float)[np.ix_(TWIST_AXES, TWIST_AXES)]


def lumped_stiffness(jacobian_local: np.ndarray, joint_compliance_rad_per_nm: np.ndarray) -> np.ndarray:
    """The stiffness [N/m, Nm/rad] on the deflection joints of joints with compliance ``C``: the inverse of the
    :data:`TWIST_AXES` block of ``J C J^T``.

    ``jacobian_local``: the tool frame's Jacobian in its own axes, ``[v; w]`` per joint rate.
    """
    J = np.asarray(jacobian_local, dtype=float)
    compliance = (J * np.asarray(joint_compliance_rad_per_nm, dtype=float)) @ J.T
    return np.linalg.inv(_block(compliance))


def modal_damping(stiffness: np.ndarray, inertia_6x6: np.ndarray, damping_ratio: float) -> np.ndarray:
    """The damping giving each mode of the payload (spatial ``inertia_6x6`` at the tool origin, tool axes) on
    ``stiffness`` the ratio ``damping_ratio``: ``2 zeta M^(1/2) sqrt(M^(-1/2) K M^(-1/2)) M^(1/2)``."""
    m_w, m_v = np.linalg.eigh(_block(inertia_6x6))
    m_half = (m_v * np.sqrt(m_w)) @ m_v.T
    m_inv_half = (m_v / np.sqrt(m_w)) @ m_v.T
    a_w, a_v = np.linalg.eigh(m_inv_half @ stiffness @ m_inv_half)
    omega = (a_v * np.sqrt(np.maximum(a_w, 0.0))) @ a_v.T
    return 2.0 * damping_ratio * m_half @ omega @ m_half


def payload_load(tool_rotation: np.ndarray, com_in_tool_m: np.ndarray, weight_world_n: np.ndarray) -> np.ndarray:
    """The payload's weight as a load on the deflection joints: the :data:`TWIST_AXES` of ``[F; r x F]`` in tool
    axes, about the tool origin."""
    f = np.asarray(tool_rotation, dtype=float).T @ np.asarray(weight_world_n, dtype=float)
    r = np.asarray(com_in_tool_m, dtype=float)
    m = (r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0])  # r x f (np.cross is slow)
    return np.array([*f, *m])[list(TWIST_AXES)]


def deflection_torques(
    q: np.ndarray, v: np.ndarray, stiffness: np.ndarray, damping: np.ndarray, static_load: np.ndarray
) -> np.ndarray:
    """Generalised forces of the structure on the deflection joints at coordinates ``q``, rates ``v``:
    it carries the static load at no deflection, and resists a deflection with ``K q + D v``."""
    return -np.asarray(static_load) - stiffness @ np.asarray(q) - damping @ np.asarray(v)
