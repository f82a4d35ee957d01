"""Geometry of the nozzle-dam fixture: the insertion plate and the variable-tolerance receptacle.

Everything is box primitives (``robot.urdf.Box``) so that pybullet, python-fcl
and the contact estimator share one description. Dimensions follow
``docs/testbed.md`` (copied from the thesis' spec); *chosen* values are marked.

Frames
------
- Plate frame ``P``: origin at the centre of the plate's lower face (the bottom
  of the underside tubes), x along the short side (381 mm), y along the long
  side (1016 mm), z up through the thickness.
- Tool frame: the gripped pose has P's axes parallel to the tool's; the
  handle's grip bar is at the tool origin.
- Receptacle frame ``R``: origin at the centre of the receptacle floor (top of
  the base plate), axes parallel to the base frame's (yaw is a parameter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .robot.model import ModelError
from .robot.urdf import Box, PayloadBody

__all__ = [
    "PlateGeometry",
    "ReceptacleGeometry",
    "SeatCheck",
    "seat_check",
    "box_inertia",
    "misalignment_pose",
]

INCH = 0.0254


def misalignment_pose(misalign: tuple[float, ...]) -> np.ndarray:
    """4x4 of a misalignment (dx, dy, dz [m], droll, dpitch, dyaw [rad]); rotation Rz Ry Rx."""
    if len(misalign) != 6 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in misalign):
        raise ModelError(f"misalignment: expected 6 finite values (dx dy dz droll dpitch dyaw), got {misalign!r}")
    r, p, y = misalign[3:]
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = misalign[:3]
    return T


def box_inertia(mass_kg: float, size_m: tuple[float, float, float]) -> np.ndarray:
    """Inertia [kg m^2] of a solid box about its centre, box axes."""
    a, b, c = size_m
    return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass_kg / 12.0


def _composite(parts: list[tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, CoM and inertia about the CoM of (mass, centre, inertia-about-centre) parts."""
    m = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / m
    inertia = np.zeros((3, 3))
    for mi, ci, ii in parts:
        d = ci - com
        inertia += ii + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return m, com, inertia


@dataclass(frozen=True)
class PlateGeometry:
    """The replica centre plate with its underside tubes and welded handle (18 kg in all)."""

    length_m: float = 40 * INCH  # long side, along P y
    width_m: float = 15 * INCH  # short side, along P x
    thickness_m: float = 0.5 * INCH
    tube_m: float = 1.0 * INCH  # square tube side (*chosen*)
    plate_mass_kg: float = 13.27  # 2700 kg/m^3 aluminium
    tubes_mass_kg: float = 1.96  # 3 mm wall extrusion, 2.69 m in all
    handle_mass_kg: float = 2.77  # the rest of the published 18 kg
    grip_height_m: float = 0.030  # handle grip bar above the plate's top face (*chosen*)
    handle_size_m: tuple[float, float, float] = (0.16, 0.10, 0.030)  # (*chosen*)
    handle_x_in_tool_m: float = 0.04  # handle centre along tool x (*chosen*)
    com_x_in_tool_m: float = 0.25  # the nominal model's payloads.plate.com_in_tool x

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "thickness_m", "tube_m", "plate_mass_kg", "tubes_mass_kg"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ModelError(f"PlateGeometry.{name}: must be a finite number > 0, got {v!r}")
        if 2 * self.tube_m >= self.width_m:
            raise ModelError(f"PlateGeometry.tube_m: tubes ({self.tube_m!r} m) do not fit the plate width")

    @property
    def mass_kg(self) -> float:
        return self.plate_mass_kg + self.tubes_mass_kg + self.handle_mass_kg

    @property
    def top_z_m(self) -> float:
        """Height of the plate's top face in P."""
        return self.tube_m + self.thickness_m

    def boxes_in_plate(self) -> tuple[Box, ...]:
        """Collision boxes in the plate frame P: plate, four tubes, handle (handle last)."""
        L, W, t, s = self.length_m, self.width_m, self.thickness_m, self.tube_m
        tube_z = s / 2
        return (
            Box("plate", (W, L, t), (0.0, 0.0, s + t / 2)),
            Box("tube_xpos", (s, L, s), (W / 2 - s / 2, 0.0, tube_z)),
            Box("tube_xneg", (s, L, s), (-W / 2 + s / 2, 0.0, tube_z)),
            Box("tube_ypos", (W - 2 * s, s, s), (0.0, L / 2 - s / 2, tube_z)),
            Box("tube_yneg", (W - 2 * s, s, s), (0.0, -L / 2 + s / 2, tube_z)),
            Box("handle", self.handle_size_m, self._handle_centre_in_plate()),
        )

    def _handle_centre_in_plate(self) -> tuple[float, float, float]:
        ox, _, oz = self.tool_origin_in_plate()
        return (ox + self.handle_x_in_tool_m, 0.0, oz - self.handle_size_m[2] / 2)

    def tool_origin_in_plate(self) -> tuple[float, float, float]:
        """The tool origin (grip point) in P, chosen so the composite CoM lies at tool x = com_x_in_tool_m."""
        m_pt = self.plate_mass_kg + self.tubes_mass_kg
        # CoM_x (tool) = (m_pt * (-ox) + m_h * handle_x) / m = com_x  ->  solve for ox (P x of the tool origin)
        ox = -(self.com_x_in_tool_m * self.mass_kg - self.handle_mass_kg * self.handle_x_in_tool_m) / m_pt
        return (ox, 0.0, self.top_z_m + self.grip_height_m)

    def plate_in_tool(self) -> np.ndarray:
        """4x4 pose of P in the tool frame (axes parallel, origin offset)."""
        T = np.eye(4)
        T[:3, 3] = -np.asarray(self.tool_origin_in_plate())
        return T

    def payload_body(self) -> PayloadBody:
        """The plate as a rigid payload body in tool coordinates, with box collision shapes."""
        offset = -np.asarray(self.tool_origin_in_plate())
        boxes = self.boxes_in_plate()
        masses = {"plate": self.plate_mass_kg, "handle": self.handle_mass_kg}
        tube_len = 2 * self.length_m + 2 * (self.width_m - 2 * self.tube_m)
        parts, tool_boxes = [], []
        for b in boxes:
            mass = masses.get(b.name, self.tubes_mass_kg * max(b.size_m[0], b.size_m[1]) / tube_len)
            centre = np.asarray(b.xyz_m) + offset
            parts.append((mass, centre, box_inertia(mass, b.size_m)))
            tool_boxes.append(Box(b.name, b.size_m, tuple(centre.tolist()), b.rpy_rad))  # type: ignore[arg-type]
        m, com, inertia = _composite(parts)
        return PayloadBody(
            name="plate",
            mass_kg=m,
            com_m=tuple(com.tolist()),  # type: ignore[arg-type]
            inertia_kgm2=tuple(tuple(r) for r in inertia.tolist()),  # type: ignore[arg-type]
            boxes=tuple(tool_boxes),
        )

    def lower_face_corners(self) -> np.ndarray:
        """The four corners of the lower face in P (4x3)."""
        x, y = self.width_m / 2, self.length_m / 2
        return np.array([[x, y, 0.0], [-x, y, 0.0], [-x, -y, 0.0], [x, -y, 0.0]])


@dataclass(frozen=True)
class ReceptacleGeometry:
    """The variable-tolerance receptacle on its stand.

    ``clearance_m`` is the total clearance per axis: the opening is the plate's
    footprint plus ``clearance_m`` in x and in y. The +x and +y sides are the
    adjustable inner rails, standing ``adjust_gap_m`` in front of fixed outer rails.
    """

    plate: PlateGeometry = field(default_factory=PlateGeometry)
    clearance_m: float = 0.001  # *chosen* default: 1.0 mm total per axis
    centre_in_base_m: tuple[float, float, float] = (1.55, 0.0, -0.05)  # *chosen*: 1.3 m is out of reach with this grip
    yaw_rad: float = 0.0
    rail_m: float = 1.0 * INCH
    base_plate_thickness_m: float = 0.5 * INCH
    adjust_gap_m: float = 0.010
    stand_height_m: float = 0.60
    friction: float = 0.2
    misalign: tuple[float, ...] = (0.0,) * 6  # where the receptacle truly is vs. the nominal placement (m, rad)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clearance_m) and self.clearance_m > -0.005):
            raise ModelError(f"ReceptacleGeometry.clearance_m: expected a finite clearance above -5 mm, got {self.clearance_m!r}")
        if len(self.centre_in_base_m) != 3 or not all(math.isfinite(v) for v in self.centre_in_base_m):
            raise ModelError(f"ReceptacleGeometry.centre_in_base_m: expected 3 finite numbers, got {self.centre_in_base_m!r}")
        if not (0 <= self.friction <= 2):
            raise ModelError(f"ReceptacleGeometry.friction: expected 0..2, got {self.friction!r}")
        misalignment_pose(self.misalign)  # validates

    @property
    def opening_m(self) -> tuple[float, float]:
        """Inner opening (x, y) between the rails."""
        return (self.plate.width_m + self.clearance_m, self.plate.length_m + self.clearance_m)

    def pose_in_base(self) -> np.ndarray:
        """4x4 pose of R in the base frame: the nominal placement, then the misalignment."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        T[:3, 3] = self.centre_in_base_m
        return T @ misalignment_pose(self.misalign)

    def nominal(self) -> "ReceptacleGeometry":
        """The same receptacle where the planner is told it is (no misalignment)."""
        return replace(self, misalign=(0.0,) * 6)

    def boxes_in_receptacle(self) -> tuple[Box, ...]:
        """Static collision boxes in R: base plate, stand, the four boundary rails, two outer rails."""
        ox, oy = self.opening_m
        r, h = self.rail_m, self.rail_m
        bx, by = ox + 2 * r + 2 * (r + self.adjust_gap_m), oy + 2 * r + 2 * (r + self.adjust_gap_m)
        bp = self.base_plate_thickness_m
        z = h / 2
        gap = self.adjust_gap_m
        return (
            Box("base_plate", (bx, by, bp), (0.0, 0.0, -bp / 2)),
            Box("stand", (0.8 * bx, 0.8 * by, self.stand_height_m), (0.0, 0.0, -bp - self.stand_height_m / 2)),
            Box("rail_xneg", (r, oy + 2 * r, h), (-ox / 2 - r / 2, 0.0, z)),
            Box("rail_yneg", (ox, r, h), (0.0, -oy / 2 - r / 2, z)),
            Box("rail_xpos_inner", (r, oy, h), (ox / 2 + r / 2, 0.0, z)),
            Box("rail_ypos_inner", (ox, r, h), (0.0, oy / 2 + r / 2, z)),
            Box("rail_xpos_outer", (r, oy + 2 * r + 2 * gap + 2 * r, h), (ox / 2 + r + gap + r / 2, 0.0, z)),
            Box("rail_ypos_outer", (ox + r, r, h), (r / 2, oy / 2 + r + gap + r / 2, z)),
        )


@dataclass(frozen=True)
class SeatCheck:
    """Result of the geometric part of "inserted" (testbed.md)."""

    seated: bool
    max_height_above_floor_m: float
    max_xy_outside_m: float
    yaw_rad: float
    detail: str


def seat_check(
    plate_pose_in_receptacle: np.ndarray, receptacle: ReceptacleGeometry, height_tol_m: float = 0.0005
) -> SeatCheck:
    """Is the plate seated: lower face on the floor within ``height_tol_m`` and every side inside the rails?"""
    T = np.asarray(plate_pose_in_receptacle, dtype=float)
    corners = receptacle.plate.lower_face_corners() @ T[:3, :3].T + T[:3, 3]
    height = float(np.max(np.abs(corners[:, 2])))
    ox, oy = receptacle.opening_m
    outside = float(np.max(np.maximum(np.abs(corners[:, 0]) - ox / 2, np.abs(corners[:, 1]) - oy / 2)))
    yaw = math.atan2(T[1, 0], T[0, 0])
    ok = height <= height_tol_m and outside <= 1e-4
    if ok:
        detail = "seated"
    elif outside > 1e-4:
        detail = f"a corner is {outside * 1e3:.2f} mm outside the rails"
    else:
        detail = f"a corner is {height * 1e3:.2f} mm above the floor"
    return SeatCheck(ok, height, max(outside, 0.0), yaw, detail)
