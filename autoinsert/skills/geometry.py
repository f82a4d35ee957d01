"""The pose maths of the plate and its receptacle: pure functions of numpy arrays (and the frozen geometry).

Frames: ``B`` is the *believed* receptacle frame (4x4 in the base frame), the
planner's current estimate of where the receptacle is; skills refine it as
they find the floor and the rails. Plate poses are expressed in ``B``; the
arm is commanded in tool poses, ``tool = B . P . inv(plate_in_tool)``.

Nothing here reads the blackboard or keeps state between calls (the plate's
vertices and edges are computed once per plate geometry and cached).
Rotations go through pinocchio's ``exp3`` so that every result is the same,
to the last bit, as the skills have always computed it.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..fixture import ReceptacleGeometry

__all__ = [
    "rotation_about",
    "pivot",
    "tool_target",
    "plate_pose_in",
    "lowest_corner",
    "tilted_plate_pose",
    "plate_solid",
    "extreme_below",
    "extreme_point_below",
    "points_below",
    "lowest_z",
    "face_heading",
    "edge_heading",
    "floor_frame",
]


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



def tilted_plate_pose(corner_B: np.ndarray, roll_rad: float, pitch_rad: float, corner_P: np.ndarray,
                      yaw_rad: float = 0.0) -> np.ndarray:
    """Plate pose (believed frame) tilted so that its corner ``corner_P`` is lowest and sits at ``corner_B``.

    Roll raises the +y end, pitch raises the +x side (the (-x, -y) corner is
    lowest with both positive), yaw (about the vertical through the corner,
    applied last) turns the plate.
    """
    R = rotation_about(np.array([0.0, 0, 1]), yaw_rad) @ rotation_about(np.array([1.0, 0, 0]), roll_rad) @ \
        rotation_about(np.array([0, 1.0, 0]), -pitch_rad)
    P = np.eye(4)
    P[:3, :3] = R
    P[:3, 3] = corner_B - R @ corner_P
    return P

_SOLIDS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def plate_solid(receptacle: ReceptacleGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plate's boxes (handle excluded, plate frame) as vertices (n, 3) and edges (index arrays a, b); cached
    per plate geometry."""
    key = hash(receptacle.plate)
    if key not in _SOLIDS:
        verts: list[np.ndarray] = []
        a: list[int] = []
        b: list[int] = []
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
        _SOLIDS[key] = (np.array(verts), np.array(a), np.array(b))
    return _SOLIDS[key]


_plate_geometry = plate_solid  # the older name


def points_below(P: np.ndarray, receptacle: ReceptacleGeometry, z_max_m: float) -> np.ndarray:
    """Where the plate at ``P`` can touch anything below the height ``z_max_m`` (frame of ``P``).

    The part of a box below a horizontal plane is a convex polytope; its
    extreme points are the box's vertices below the plane and the points where
    its edges cross the plane. Returns those points (k, 3) for all of the
    plate's boxes (the handle is above everything it could meet).
    """
    V, a, b = plate_solid(receptacle)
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
    V, _, _ = plate_solid(receptacle)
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

