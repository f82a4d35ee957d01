"""What every insertion skill shares: parameters, blackboard keys, and the pose maths of the plate.

Frames: ``B`` is the *believed* receptacle frame (4x4 in the base frame), the
planner's current estimate of where the receptacle is; skills refine it as
they find the floor and the rails. Plate poses are expressed in ``B``; the
arm is commanded in tool poses, ``tool = B . P . inv(plate_in_tool)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from ..fixture import ReceptacleGeometry
from ..robot.model import ModelError

__all__ = [
    "InsertionParams",
    "KEYS",
    "NAMESPACE",
    "rotation_about",
    "pivot",
    "tool_target",
    "plate_pose_in",
    "lowest_corner",
    "extreme_below",
    "extreme_point_below",
]

NAMESPACE = "/insertion"


class KEYS:
    """Blackboard keys (under :data:`NAMESPACE`)."""

    SAMPLE = "sample"  # the latest ArmSample
    T_S = "t_s"  # simulated (or hardware) time of the latest sample
    WRENCH = "wrench_tool"  # averaged contact wrench, tool axes about the tool origin
    FORCE_N = "force_n"  # magnitude of the averaged contact force
    PEAK_FORCE_N = "peak_force_n"  # the largest averaged force so far
    CONTACT = "contact"  # the latest ContactEstimate (perception)
    BELIEF = "belief"  # believed receptacle pose (4x4, base frame)
    COMMAND = "command"  # last commanded tool pose
    PHASE = "phase"  # what the active skill is doing, in words
    FAILURE = "failure_mode"  # the word a failing skill or guard leaves (hung, lost_contact, ...)
    SENSOR_OK = "sensor_ok"  # the sanity handler's verdict
    WORKSPACE_OK = "workspace_ok"  # False once the arm refused a commanded pose


@dataclass(frozen=True)
class InsertionParams:
    """Tunable parameters of the insertion trees (lengths m, angles deg, forces N, speeds m/s, times s)."""

    roll_deg: float = 3.0  # approach tilt raising the plate's +y end
    pitch_deg: float = 6.0  # approach tilt raising the plate's +x side
    flat_roll_deg: float = 1.5  # roll kept while squaring finely: the whole long edge below the rail top
    flat_pitch_deg: float = 1.5  # pitch kept while squaring finely
    corner_inset_m: float = 0.040  # where the low corner first lands, inside the believed corner
    approach_height_m: float = 0.030  # corner height above the believed floor before descending
    approach_speed_m_s: float = 0.010
    slide_speed_m_s: float = 0.010
    rotate_speed_deg_s: float = 1.0
    touch_force_n: float = 15.0
    light_force_n: float = 8.0  # kept while sliding: well below the touch threshold, above the noise
    rail_force_n: float = 15.0
    moment_flush_nm: float = 10.0  # moment change about the pivot that says a second contact appeared
    force_limit_n: float = 400.0
    max_descent_m: float = 0.060
    max_slide_m: float = 0.080
    max_attempts: int = 3
    average_window: int = 10  # wrench readings averaged for decisions
    phase_timeout_s: float = 60.0
    total_timeout_s: float = 240.0
    probe_m: float = 0.002  # verification probe beyond the clearance

    def __post_init__(self) -> None:
        limits = {
            "roll_deg": (0.2, 10.0),
            "pitch_deg": (0.2, 15.0),
            "flat_roll_deg": (0.0, 10.0),
            "flat_pitch_deg": (0.0, 15.0),
            "corner_inset_m": (0.0, 0.1),
            "approach_height_m": (0.0, 0.1),
            "approach_speed_m_s": (1e-4, 0.1),
            "slide_speed_m_s": (1e-4, 0.1),
            "rotate_speed_deg_s": (0.01, 10.0),
            "touch_force_n": (1.0, 200.0),
            "light_force_n": (1.0, 300.0),
            "rail_force_n": (1.0, 300.0),
            "moment_flush_nm": (0.1, 100.0),
            "force_limit_n": (20.0, 5000.0),
            "max_descent_m": (0.005, 0.3),
            "max_slide_m": (0.005, 0.5),
            "max_attempts": (1, 20),
            "average_window": (1, 500),
            "phase_timeout_s": (1.0, 3600.0),
            "total_timeout_s": (1.0, 36000.0),
            "probe_m": (0.0, 0.02),
        }
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = limits[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ModelError(f"InsertionParams.{f.name}: expected a number in [{lo:g}, {hi:g}], got {v!r}")
        for name in ("max_attempts", "average_window"):
            if not isinstance(getattr(self, name), int):
                raise ModelError(f"InsertionParams.{name}: expected an integer, got {getattr(self, name)!r}")
        if self.force_limit_n <= max(self.light_force_n, self.touch_force_n, self.rail_force_n):
            raise ModelError(f"InsertionParams.force_limit_n: {self.force_limit_n:g} N must exceed the working forces")

    @classmethod
    def from_mapping(cls, raw: object) -> "InsertionParams":
        """Parameters from a parsed config file; unknown keys are refused with the list of known ones."""
        if raw is None:
            return cls()
        if not isinstance(raw, dict):
            raise ModelError(f"tree parameters must be a mapping, got {type(raw).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ModelError(f"unknown tree parameter {unknown[0]!r}; known: {', '.join(sorted(known))}")
        return cls(**raw)


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """3x3 rotation about the unit ``axis``."""
    a = np.asarray(axis, dtype=float)
    return pin.exp3(a / np.linalg.norm(a) * angle_rad)


def pivot(P: np.ndarray, point: np.ndarray, axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotate the pose ``P`` (4x4) by ``angle_rad`` about the line through ``point`` along ``axis`` (same frame)."""
    R = rotation_about(axis, angle_rad)
    out = P.copy()
    out[:3, :3] = R @ P[:3, :3]
    out[:3, 3] = point + R @ (P[:3, 3] - point)
    return out


def tool_target(belief: np.ndarray, plate_in_B: np.ndarray, receptacle: ReceptacleGeometry) -> np.ndarray:
    """The tool pose (base frame) that puts the plate at ``plate_in_B`` in the believed frame."""
    return belief @ plate_in_B @ np.linalg.inv(receptacle.plate.plate_in_tool())


def plate_pose_in(belief: np.ndarray, tool_pose: np.ndarray, receptacle: ReceptacleGeometry) -> np.ndarray:
    """The plate pose in the believed frame, from a tool pose in the base frame."""
    return np.linalg.inv(belief) @ tool_pose @ receptacle.plate.plate_in_tool()


def lowest_corner(receptacle: ReceptacleGeometry) -> np.ndarray:
    """The lower-face corner (-x, -y) of the plate frame, the one the exploratory tree lands first."""
    p = receptacle.plate
    return np.array([-p.width_m / 2, -p.length_m / 2, 0.0])


def _box_vertices(receptacle: ReceptacleGeometry) -> np.ndarray:
    out = []
    for b in receptacle.plate.boxes_in_plate():
        if b.name == "handle":
            continue
        h = np.asarray(b.size_m) / 2
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    out.append(np.asarray(b.xyz_m) + h * [sx, sy, sz])
    return np.array(out)


_EDGE_POINTS: dict[int, np.ndarray] = {}


def _edge_points(receptacle: ReceptacleGeometry) -> np.ndarray:
    """Points along every edge of the plate's boxes (handle excluded), 64 per edge, plate frame; cached."""
    key = hash(receptacle.plate)
    if key not in _EDGE_POINTS:
        pts = []
        for box in _box_vertices(receptacle).reshape(-1, 8, 3):
            for i in range(8):
                for j in range(i + 1, 8):
                    if np.count_nonzero(np.abs(box[i] - box[j]) > 1e-12) == 1:
                        pts.append(np.linspace(box[i], box[j], 64))
        _EDGE_POINTS[key] = np.concatenate(pts)
    return _EDGE_POINTS[key]


def extreme_point_below(P: np.ndarray, receptacle: ReceptacleGeometry, axis: int, sign: float,
                        z_max_m: float, tie_m: float = 2e-4) -> np.ndarray | None:
    """The plate's points furthest along ``sign * axis`` (frame of ``P``) among points below ``z_max_m``.

    A tilted plate touches a rail with whatever part of it stands furthest out
    below the rail's top: that is where it touches, and where the rail face is.
    Returns all points within ``tie_m`` of the extreme (an edge parallel to the
    rail touches along its length), shape (k, 3).
    """
    pts = _edge_points(receptacle) @ P[:3, :3].T + P[:3, 3]
    low = pts[pts[:, 2] <= z_max_m + 1e-9]
    if low.size == 0:
        return None
    d = sign * low[:, axis]
    return low[d >= d.max() - tie_m]


def extreme_below(P: np.ndarray, receptacle: ReceptacleGeometry, axis: int, sign: float, z_max_m: float) -> float:
    """The coordinate along ``axis`` of :func:`extreme_point_below` (NaN when nothing is that low)."""
    p = extreme_point_below(P, receptacle, axis, sign, z_max_m, tie_m=0.0)
    return float("nan") if p is None else float(p[0, axis])


__all__ += ["ModelError"]
