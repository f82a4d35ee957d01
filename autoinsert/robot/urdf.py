"""Generate the Titan II URDF from the nominal model (the one source of truth).

The same text feeds pinocchio (kinematics, Jacobians, gravity) and the pybullet
testbed. A payload is attached as a body rigidly fixed to the ``tool`` frame:
either the nominal point mass of a :class:`~autoinsert.robot.model.PayloadSpec`
or a rigid body with box collision shapes (the insertion plate).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from xml.sax.saxutils import escape

import numpy as np

from .model import ModelError, NominalModel, PayloadSpec

__all__ = [
    "Box", "PayloadBody", "payload_body", "urdf_from_model", "BASE_LINK", "PAYLOAD_LINK", "PYBULLET_FRAME_MASS_KG",
    "DEFLECTION_JOINTS", "DEFLECTION_AXES",
]

BASE_LINK = "base"
PAYLOAD_LINK = "payload"
#: mass [kg] given to the fixed frames' links in a URDF for pybullet, which gives a link without an inertial 1 kg
PYBULLET_FRAME_MASS_KG = 1e-3
#: the passive joints between the tool frame and a compliant payload: translations along the tool's x and z and
#: the rotation about its y, at the tool origin (the plane of the arm's parallel pitch joints 2-4 when the wrist's
#: yaw and roll are near zero); for small deflections, those components of the payload's tool-frame twist
DEFLECTION_JOINTS = ("deflect_x", "deflect_z", "deflect_ry")
#: each one's kind and axis (tool frame), and its index in a twist ``[v; w]``
DEFLECTION_AXES = (("prismatic", "1 0 0", 0), ("prismatic", "0 0 1", 2), ("revolute", "0 1 0", 4))
_DEFLECTION_LIMIT = {"prismatic": 0.05, "revolute": 0.2}  # [m, rad]: far beyond any elastic deflection


@dataclass(frozen=True)
class Box:
    """A box primitive: full side lengths [m], centre and orientation (rpy) in its parent frame."""

    name: str
    size_m: tuple[float, float, float]
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if any(not (s > 0) for s in self.size_m):
            raise ModelError(f"box {self.name}.size_m: all sides must be > 0, got {self.size_m!r}")


@dataclass(frozen=True)
class PayloadBody:
    """A rigid payload fixed to the tool frame.

    ``com_m`` and ``inertia_kgm2`` (3x3 about the CoM, tool axes) describe the
    mass distribution; ``boxes`` (in tool coordinates) are its collision shapes.
    """

    name: str
    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_kgm2: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),) * 3
    boxes: tuple[Box, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if not (self.mass_kg >= 0):
            raise ModelError(f"payload {self.name}.mass_kg: must be >= 0, got {self.mass_kg!r}")


def payload_body(spec: PayloadSpec) -> PayloadBody:
    """The nominal point-mass payload of the model, as a body without collision shapes."""
    return PayloadBody(name=spec.name, mass_kg=spec.mass_kg, com_m=spec.com_in_tool_m)


def _f(x: float) -> str:
    return repr(float(x))


def _v(xs: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_f(x) for x in xs)


def _inertial(mass: float, com: tuple[float, ...], inertia: np.ndarray) -> str:
    i = inertia
    return (
        f'    <inertial><origin xyz="{_v(com)}" rpy="0 0 0"/><mass value="{_f(mass)}"/>'
        f'<inertia ixx="{_f(i[0, 0])}" ixy="{_f(i[0, 1])}" ixz="{_f(i[0, 2])}" '
        f'iyy="{_f(i[1, 1])}" iyz="{_f(i[1, 2])}" izz="{_f(i[2, 2])}"/></inertial>\n'
    )


def _box_elements(boxes: tuple[Box, ...], visual: bool) -> str:
    out = []
    for b in boxes:
        geom = f'<origin xyz="{_v(b.xyz_m)}" rpy="{_v(b.rpy_rad)}"/><geometry><box size="{_v(b.size_m)}"/></geometry>'
        out.append(f'    <collision name="{escape(b.name)}">{geom}</collision>\n')
        if visual:
            out.append(f'    <visual name="{escape(b.name)}">{geom}</visual>\n')
    return "".join(out)


def _fixed(name: str, parent: str, child: str, xyz: tuple[float, ...], rpy: tuple[float, ...]) -> str:
    return (
        f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/></joint>\n'
    )


def _deflection_chain(frame_inertial: str) -> tuple[str, str]:
    """The passive :data:`DEFLECTION_JOINTS` from ``tool``: the URDF text and the name of the last link, which the
    payload is fixed to."""
    parts, parent = [], "tool"
    for name, (kind, axis, _) in zip(DEFLECTION_JOINTS, DEFLECTION_AXES):
        limit = _DEFLECTION_LIMIT[kind]
        link = f"{name}_link"
        parts.append(f'  <link name="{link}">\n{frame_inertial}  </link>\n')
        parts.append(
            f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{link}"/>'
            f'<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="{axis}"/>'
            f'<limit lower="{_f(-limit)}" upper="{_f(limit)}" effort="1e6" velocity="10"/></joint>\n'
        )
        parent = link
    return "".join(parts), parent


def urdf_from_model(
    model: NominalModel, payload: PayloadBody | None = None, *, visual: bool = False, frame_mass_kg: float = 0.0,
    compliant_payload: bool = False,
) -> str:
    """The URDF text of ``model`` with ``payload`` (if any) fixed to the tool frame.

    Fixed frames (``wrist_sensor``, ``tool``) are links on fixed joints, so
    pinocchio keeps them as frames and pybullet as links whose state it reports.
    They are massless by default (pinocchio); pybullet gives a link without an
    inertial element 1 kg, so its URDF sets ``frame_mass_kg`` to a negligible mass.
    ``compliant_payload`` puts the passive :data:`DEFLECTION_JOINTS` between the tool frame and the
    payload (the testbed's lumped structural compliance drives them as springs; not for pinocchio).
    """
    frame_inertial = ""
    if frame_mass_kg > 0:
        frame_inertial = _inertial(frame_mass_kg, (0.0, 0.0, 0.0), np.eye(3) * frame_mass_kg * 1e-4)
    parts = [
        f'<?xml version="1.0"?>\n<robot name="{escape(model.name)}">\n',
        f'  <link name="{BASE_LINK}">\n{frame_inertial}  </link>\n',
    ]
    parent = BASE_LINK
    for j in model.joints:
        inertia = np.diag(j.link.inertia_diag_kgm2)
        parts.append(f'  <link name="{j.name}">\n{_inertial(j.link.mass_kg, j.link.com_m, inertia)}  </link>\n')
        parts.append(
            f'  <joint name="{j.name}" type="revolute"><parent link="{parent}"/><child link="{j.name}"/>'
            f'<origin xyz="{_v(j.origin_xyz_m)}" rpy="{_v(j.origin_rpy_rad)}"/><axis xyz="{_v(j.axis)}"/>'
            f'<limit lower="{_f(j.lower_rad)}" upper="{_f(j.upper_rad)}" effort="{_f(j.max_torque_nm)}" '
            f'velocity="{_f(j.max_speed_rad_s)}"/></joint>\n'
        )
        parent = j.name
    for fr in model.frames:
        parts.append(f'  <link name="{fr.name}">\n{frame_inertial}  </link>\n')
        parts.append(_fixed(f"{fr.name}_joint", fr.parent, fr.name, fr.xyz_m, fr.rpy_rad))
    if payload is not None and payload.mass_kg > 0:
        inertia = np.asarray(payload.inertia_kgm2, dtype=float)
        body = _inertial(payload.mass_kg, payload.com_m, inertia) + _box_elements(payload.boxes, visual)
        parts.append(f'  <link name="{PAYLOAD_LINK}">\n{body}  </link>\n')
        holder = "tool"
        if compliant_payload:
            chain, holder = _deflection_chain(frame_inertial)
            parts.append(chain)
        parts.append(_fixed(f"{PAYLOAD_LINK}_joint", holder, PAYLOAD_LINK, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    parts.append("</robot>\n")
    return "".join(parts)
