"""What every insertion skill shares: parameters, blackboard keys, and the pose maths of the plate.

Frames: ``B`` is the *believed* receptacle frame (4x4 in the base frame), the
planner's current estimate of where the receptacle is; skills refine it as
they find the floor and the rails. Plate poses are expressed in ``B``; the
arm is commanded in tool poses, ``tool = B . P . inv(plate_in_tool)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
import pinocchio as pin

from ..fixture import ReceptacleGeometry
from ..robot.model import ModelError

__all__ = [
    "InsertionParams",
    "KINEMATIC_DEFAULTS",
    "backend_params",
    "KEYS",
    "NAMESPACE",
    "rotation_about",
    "pivot",
    "tool_target",
    "plate_pose_in",
    "lowest_corner",
    "extreme_below",
    "extreme_point_below",
    "points_below",
    "lowest_z",
    "face_heading",
    "edge_heading",
    "floor_frame",
]

NAMESPACE = "/insertion"
CONTACT_SENSING = ("force", "motion+force")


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
    """Tunable parameters of the insertion trees (lengths m, angles deg, forces N, speeds m/s, times s).

    The speeds are those of contact-seeking motion; free-space moves go at the
    arm's slew limits. :data:`KINEMATIC_DEFAULTS` are the faster defaults the
    kinematic backend runs with (see :func:`backend_params`).
    """

    roll_deg: float = 3.0  # approach tilt raising the plate's +y end (above the +y rails, whatever the floor's roll)
    pitch_deg: float = 6.0  # approach tilt raising the plate's +x side (above the +x rails)
    yaw_bias_deg: float = 2.5  # approach yaw turning the far end of the long edge away from the x rail
    corner_inset_m: float = 0.040  # where the low corner first lands, inside the believed x rail
    corner_inset_y_m: float = 0.045  # ... and inside the believed y rail
    approach_height_m: float = 0.045  # corner height above the believed floor before descending
    floor_probe_m: float = 0.120  # the floor is touched again this far along x and along y (its tilt)
    free_speed_m_s: float = 0.020  # moving towards a contact that cannot be nearer than the search margin
    # how far a surface may be from where the initial belief puts it, at the corner: the misalignment bounds
    # (x 10 mm + 2 deg yaw x 0.51 m, y 10 mm + 2 deg x 0.19 m, z 5 mm + 1 deg x 0.51 m + 1 deg x 0.19 m) plus,
    # on the real (or testbed) arm, its own error at the plate that GEC leaves: GEC corrects the tool
    # position, not its orientation, and a few degrees of wrist error over the grip's lever is 10-15 mm
    search_margin_x_m: float = 0.045
    search_margin_y_m: float = 0.040
    search_margin_z_m: float = 0.030
    approach_speed_m_s: float = 0.003
    slide_speed_m_s: float = 0.002
    rotate_speed_deg_s: float = 0.2
    touch_speed_m_s: float = 0.0005  # the slow end of a touch that measures a floor height
    probe_speed_m_s: float = 0.001  # verification probes
    creep_m: float = 0.000005  # per tick, into a surface that is to stay touched (the plate follows it)
    touch_force_n: float = 15.0
    rail_force_n: float = 25.0  # above the floor's sliding friction (0.2 x 50 N) and the noise
    force_limit_n: float = 400.0
    max_descent_m: float = 0.060
    max_slide_m: float = 0.110
    max_square_deg: float = 10.0  # squaring turns at most this far before it gives up (yaw bias + misalignment)
    lift_clearance_m: float = 0.005  # the lowest point clears the rail tops by this before levelling
    max_attempts: int = 3
    average_window: int = 10  # wrench readings averaged for decisions
    phase_timeout_s: float = 150.0
    total_timeout_s: float = 480.0
    probe_m: float = 0.002  # verification probe beyond the clearance
    # how a skill knows it met something: "force" (the averaged wrench alone, motion integrated on the
    # commanded set-point: what a hydraulic arm with 12-bit resolvers allows) or "motion+force" (also
    # "the plate stopped following its last step", exact only where the measured pose tracks the command)
    contact_sensing: str = "force"
    friction_guess: float = 0.2  # aluminium on aluminium: a slide's drag on the floor is not a rail
    square_turn_deg: float = 4.0  # force-only sensing: the x rail is touched again turned this far back ...
    square_search_m: float = 0.010  # ... each within this of where the slide put the rail
    slide_hover_m: float = 0.006  # force-only sensing: slides keep the lowest point this far above the floor
    seat_step_m: float = 0.001  # a plate hung on a rail's edge moves this far away from it (a resolver count)
    floor_tol_m: float = 0.002  # a plate measured this close to the found floor is down on it (resolver counts)
    pushed_ticks: int = 5  # ticks a rail must push back above rail_force_n before it counts as met

    def __post_init__(self) -> None:
        limits = {
            "roll_deg": (0.2, 10.0),
            "pitch_deg": (0.2, 15.0),
            "yaw_bias_deg": (0.0, 10.0),
            "corner_inset_m": (0.0, 0.1),
            "corner_inset_y_m": (0.0, 0.15),
            "approach_height_m": (0.0, 0.1),
            "floor_probe_m": (0.005, 0.3),
            "free_speed_m_s": (1e-4, 0.1),
            "search_margin_x_m": (0.0, 0.2),
            "search_margin_y_m": (0.0, 0.2),
            "search_margin_z_m": (0.0, 0.2),
            "approach_speed_m_s": (1e-4, 0.1),
            "slide_speed_m_s": (1e-4, 0.1),
            "rotate_speed_deg_s": (0.01, 10.0),
            "touch_speed_m_s": (1e-5, 0.01),
            "probe_speed_m_s": (1e-4, 0.05),
            "creep_m": (0.0, 0.0005),
            "touch_force_n": (1.0, 200.0),
            "rail_force_n": (1.0, 300.0),
            "force_limit_n": (20.0, 5000.0),
            "max_descent_m": (0.005, 0.3),
            "max_slide_m": (0.005, 0.5),
            "max_square_deg": (0.5, 20.0),
            "lift_clearance_m": (0.001, 0.05),
            "max_attempts": (1, 20),
            "average_window": (1, 500),
            "phase_timeout_s": (1.0, 3600.0),
            "total_timeout_s": (1.0, 36000.0),
            "probe_m": (0.0, 0.02),
            "friction_guess": (0.0, 1.0),
            "pushed_ticks": (1, 200),
            "floor_tol_m": (0.0001, 0.01),
            "seat_step_m": (0.00005, 0.005),
            "slide_hover_m": (0.0, 0.02),
            "square_turn_deg": (0.5, 15.0),
            "square_search_m": (0.001, 0.05),
        }
        if self.contact_sensing not in CONTACT_SENSING:
            raise ModelError(f"InsertionParams.contact_sensing: expected one of {', '.join(CONTACT_SENSING)}, "
                             f"got {self.contact_sensing!r}")
        for f in fields(self):
            if f.name == "contact_sensing":
                continue
            v = getattr(self, f.name)
            lo, hi = limits[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ModelError(f"InsertionParams.{f.name}: expected a number in [{lo:g}, {hi:g}], got {v!r}")
        for name in ("max_attempts", "average_window", "pushed_ticks"):
            if not isinstance(getattr(self, name), int):
                raise ModelError(f"InsertionParams.{name}: expected an integer, got {getattr(self, name)!r}")
        if self.force_limit_n <= max(self.touch_force_n, self.rail_force_n):
            raise ModelError(f"InsertionParams.force_limit_n: {self.force_limit_n:g} N must exceed the working forces")

    @classmethod
    def from_mapping(cls, raw: object, base: "InsertionParams | None" = None) -> "InsertionParams":
        """Parameters from a parsed config file, over ``base`` (default: the defaults); unknown keys are
        refused with the list of known ones."""
        start = base if base is not None else cls()
        if raw is None:
            return start
        if not isinstance(raw, dict):
            raise ModelError(f"tree parameters must be a mapping, got {type(raw).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ModelError(f"unknown tree parameter {unknown[0]!r}; known: {', '.join(sorted(known))}")
        return replace(start, **raw)


#: The kinematic backend's defaults. Contact-seeking speeds are raised to half the arm's slew limits (50 mm/s,
#: 0.1 rad/s), moves that cannot meet anything at the slew limit: the kinematic simulator has no impact
#: dynamics (a blocked step is cut at first contact, the force has a constant magnitude), so the faster speeds
#: change no contact outcome it can model. Its plate tracks the command exactly, so "it stopped following"
#: is a contact signal, and the search margins need to cover only the drawn misalignment. On the dynamic
#: (pybullet) testbed and on hardware the conservative :class:`InsertionParams` defaults apply.
KINEMATIC_DEFAULTS: dict[str, object] = {
    "contact_sensing": "motion+force",
    "free_speed_m_s": 0.050,
    "approach_speed_m_s": 0.025,
    "slide_speed_m_s": 0.025,
    "rotate_speed_deg_s": 3.0,
    "probe_speed_m_s": 0.010,
    "creep_m": 0.00002,
    "search_margin_x_m": 0.030,
    "search_margin_y_m": 0.020,
    "search_margin_z_m": 0.020,
    "floor_probe_m": 0.020,
    "max_square_deg": 6.0,
    "pushed_ticks": 3,
    "floor_tol_m": 0.001,
    "seat_step_m": 0.0003,
    "phase_timeout_s": 60.0,
    "total_timeout_s": 240.0,
}


def backend_params(sim: str | None, raw: object = None) -> InsertionParams:
    """The tree parameters for backend ``sim`` ("kinematic", "pybullet", or None for the plain defaults),
    with the config mapping ``raw`` (if any) applied over that backend's defaults."""
    base = InsertionParams(**KINEMATIC_DEFAULTS) if sim == "kinematic" else InsertionParams()  # type: ignore[arg-type]
    return InsertionParams.from_mapping(raw, base)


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


_GEOMETRY: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _plate_geometry(receptacle: ReceptacleGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (n, 3) of the plate's boxes (handle excluded, plate frame) and their edges (index pairs a, b); cached."""
    key = hash(receptacle.plate)
    if key not in _GEOMETRY:
        verts, a, b = [], [], []
        for box in receptacle.plate.boxes_in_plate():
            if box.name == "handle":
                continue
            h = np.asarray(box.size_m) / 2
            base = len(verts)
            corners = [np.asarray(box.xyz_m) + h * [sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
            verts.extend(corners)
            for i in range(8):
                for j in range(i + 1, 8):
                    if bin(i ^ j).count("1") == 1:  # differ in one coordinate: an edge
                        a.append(base + i)
                        b.append(base + j)
        _GEOMETRY[key] = (np.array(verts), np.array(a), np.array(b))
    return _GEOMETRY[key]


def points_below(P: np.ndarray, receptacle: ReceptacleGeometry, z_max_m: float) -> np.ndarray:
    """Where the plate at ``P`` can touch anything below the height ``z_max_m`` (frame of ``P``).

    The part of a box below a horizontal plane is a convex polytope; its
    extreme points are the box's vertices below the plane and the points where
    its edges cross the plane. Returns those points (k, 3) for all of the
    plate's boxes (the handle is above everything it could meet).
    """
    V, a, b = _plate_geometry(receptacle)
    W = V @ P[:3, :3].T + P[:3, 3]
    z = W[:, 2]
    za, zb = z[a], z[b]
    cross = (za - z_max_m) * (zb - z_max_m) < 0
    t = (z_max_m - za[cross]) / (zb[cross] - za[cross])
    X = W[a[cross]] + t[:, None] * (W[b[cross]] - W[a[cross]])
    return np.concatenate([W[z <= z_max_m + 1e-12], X])


def extreme_point_below(P: np.ndarray, receptacle: ReceptacleGeometry, axis: int, sign: float,
                        z_max_m: float, tie_m: float = 2e-4) -> np.ndarray | None:
    """The plate's points furthest along ``sign * axis`` (frame of ``P``) among its points below ``z_max_m``.

    A tilted plate touches a rail with whatever part of it stands furthest out
    below the rail's top: that is where it touches, and where the rail face is.
    Returns all candidate points within ``tie_m`` of the extreme, shape (k, 3),
    or None when no part of the plate is that low.
    """
    pts = points_below(P, receptacle, z_max_m)
    if pts.size == 0:
        return None
    d = sign * pts[:, axis]
    return pts[d >= d.max() - tie_m]


def extreme_below(P: np.ndarray, receptacle: ReceptacleGeometry, axis: int, sign: float, z_max_m: float) -> float:
    """The coordinate along ``axis`` of :func:`extreme_point_below` (NaN when nothing is that low)."""
    p = extreme_point_below(P, receptacle, axis, sign, z_max_m, tie_m=0.0)
    return float("nan") if p is None else float(p[0, axis])


def lowest_z(P: np.ndarray, receptacle: ReceptacleGeometry) -> float:
    """Height of the plate's lowest point (frame of ``P``)."""
    V, _, _ = _plate_geometry(receptacle)
    return float(np.min(V @ P[2, :3] + P[2, 3]))


def face_heading(R: np.ndarray, face: str = "-x") -> float:
    """Heading (CCW positive) of the line where the plate's ``face`` ("-x" or "-y") meets a horizontal plane.

    A rail's top edge touches a tilted plate's face along that line. The -x
    face's line is measured from +y (positive: its +y end towards -x), the -y
    face's from +x (positive: its +x end towards +y); on a rolled and pitched
    plate each differs from its bottom edge's own heading by about
    tan(roll) tan(pitch).
    """
    z = np.array([0.0, 0.0, 1.0])
    if face == "-x":
        d = np.cross(R @ np.array([-1.0, 0.0, 0.0]), z)
        return math.atan2(-d[0], d[1])
    if face == "-y":
        d = np.cross(z, R @ np.array([0.0, -1.0, 0.0]))
        return math.atan2(d[1], d[0])
    raise ValueError(f"face_heading: face must be '-x' or '-y', got {face!r}")


def edge_heading(R: np.ndarray) -> float:
    """Heading of the plate's long edge (its y axis) projected on the horizontal, from +y [rad]."""
    return math.atan2(-R[0, 1], R[1, 1])


def floor_frame(points: np.ndarray) -> np.ndarray:
    """The frame (4x4, in the frame of ``points``) whose xy-plane passes through three floor points.

    Its z axis is the plane's upward normal, reached from the old z by the
    smallest rotation (no turn about the vertical), and its origin lies on the
    plane straight below the old origin.
    """
    q = np.asarray(points, dtype=float)
    n = np.cross(q[1] - q[0], q[2] - q[0])
    n = n / np.linalg.norm(n)
    if n[2] < 0:
        n = -n
    axis = np.cross([0.0, 0.0, 1.0], n)
    s = float(np.linalg.norm(axis))
    T = np.eye(4)
    if s > 1e-15:
        T[:3, :3] = rotation_about(axis, math.asin(min(1.0, s)))
    T[:3, 3] = [0.0, 0.0, float(np.dot(n, q[0]) / n[2])]
    return T


__all__ += ["ModelError"]
