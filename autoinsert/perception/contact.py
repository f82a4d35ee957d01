"""Contact estimation from one wrist wrench and the known geometry (thesis 5.2, eq. 5-12 to 5-15).

The contact wrench (zeroed, calibrated, gravity compensated:
:mod:`autoinsert.perception.wrist`) is moved into the plate frame ``P``; then

- eq. 5-12: the contact force is the measured force;
- eq. 5-13: the line of action ``r = F x M / |F|^2 + alpha F``;
- eq. 5-14: ``alpha`` where the line meets the plate surface Gamma, the union
  of the plate's boxes (plate, four underside tubes, handle): every point
  where the line *enters* a box and is not inside or on another box (a
  shared face is inside the plate, not on its surface). Because the line is
  only known to its noise, the plate's convex edges and vertices that the
  line passes within its uncertainty of are candidates too (a corner
  contact's line misses the corner by a millimetre as often as it hits it);
- eq. 5-15: only features whose normal cone (widened by the friction cone,
  ``mu``) contains the force pointing into the plate, ``n . F <= 0``.

The plate is not convex, so several points can satisfy these equations (a
horizontal push at tube height enters both a tube's outer face and the
opposite tube's inner face). Each candidate is scored by friction and by the
mating geometry in the believed pose of the plate in the environment
(receptacle boxes, python-fcl primitives): a single point contact needs a
mating feature near the point that can make one with the candidate's
feature (a vertex on anything, crossing edges), whose own normal cone admits
the force, and which the plate can touch without going into the
environment elsewhere (``fcl.collide`` with ``CollisionRequest(enable_contact=True)``).
A face on a face, an edge on a face and parallel edges make line or face
contacts instead. "Parallel" is judged over the belief's orientation
uncertainty, which is anisotropic: the tilt comes accurately from gravity,
the rotation about the vertical from the arm's kinematics. Every candidate is
reported with its likelihood.

When no single point explains the wrench the verdict is ``multi``:

- ``torque_residual``: the moment along the line of action is above the noise
  (a point contact transmits no torque about the line through it);
- ``couple``: a moment no force within the noise could make anywhere on the
  plate (two opposing contacts, a jam);
- ``no_admissible_point``: the line misses the plate, the force is outside
  the friction cone everywhere it enters, or no modelled surface near it can
  touch the plate there;
- ``distributed``: a line or face contact explains the wrench far better than
  any point contact (a plate edge or face flush against a rail), named in
  ``flush``.

Everything is in SI units; poses are 4x4 homogeneous matrices.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from .records import ContactCandidate, ContactEstimate
from .wrist import WristReading, skew

__all__ = [
    "OrientedBox",
    "BoxSet",
    "SurfaceHit",
    "boxes_in_frame",
    "wrench_transform",
    "transform_wrench",
    "line_of_action",
    "line_entries",
    "angle_to_cone",
    "face_name",
    "surface_groups",
    "plate_in_sensor",
    "believed_plate_pose",
    "ContactEstimator",
]

AXES = "xyz"
CHI2_3_999 = 16.27  # chi-square, 3 dof, p = 0.001
_CLEAN_TOL = 1e-6


def face_name(box: str, axis: int, sign: float) -> str:
    """``<box><+|-><x|y|z>``: the face of ``box`` whose outward normal is ``sign`` along ``axis``."""
    return f"{box}{'+' if sign > 0 else '-'}{AXES[axis]}"


def _feature_name(box: str, parts: Sequence[tuple[int, int]]) -> str:
    kind = {1: "face", 2: "edge", 3: "vertex"}[len(parts)]
    return f"{kind} {box}" + "".join(f"{'+' if s > 0 else '-'}{AXES[a]}" for a, s in sorted(parts))


@dataclass(frozen=True)
class OrientedBox:
    """A box in some frame: its axes (columns of ``rotation``), centre [m] and half extents [m]."""

    name: str
    rotation: np.ndarray
    centre: np.ndarray
    half: np.ndarray

    def __post_init__(self) -> None:
        if np.asarray(self.half).shape != (3,) or not np.all(np.asarray(self.half) > 0):
            raise ValueError(f"OrientedBox.half ({self.name}): expected 3 half extents > 0, got {self.half!r}")

    @classmethod
    def from_box(cls, box: Any, T: np.ndarray | None = None) -> "OrientedBox":
        """From a ``robot.urdf.Box`` given in a frame F, expressed in the frame where F has pose ``T``."""
        from autoinsert.robot.ik import rpy_matrix

        R = rpy_matrix(*box.rpy_rad)
        c = np.asarray(box.xyz_m, dtype=float)
        if T is not None:
            R = T[:3, :3] @ R
            c = T[:3, :3] @ c + T[:3, 3]
        return cls(box.name, np.asarray(R, dtype=float), c, np.asarray(box.size_m, dtype=float) / 2.0)

    def local(self, p: np.ndarray) -> np.ndarray:
        return self.rotation.T @ (np.asarray(p, dtype=float) - self.centre)

    def world(self, p_local: np.ndarray) -> np.ndarray:
        return self.rotation @ np.asarray(p_local, dtype=float) + self.centre

    def distance(self, p: np.ndarray) -> float:
        """Distance [m] from ``p`` to the box (0 inside)."""
        o = self.local(p)
        return _norm(o - _clip(o, -self.half, self.half))

    def fcl_object(self) -> Any:
        import fcl

        return fcl.CollisionObject(fcl.Box(*(2.0 * self.half)), fcl.Transform(self.rotation, self.centre))


class BoxSet(tuple):
    """A tuple of :class:`OrientedBox` with vectorized point queries (distances to every box)."""

    def __new__(cls, boxes: Iterable[OrientedBox]) -> "BoxSet":
        return super().__new__(cls, tuple(boxes))

    @functools.cached_property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Rotations (n,3,3), centres (n,3), half extents (n,3), corners (n,8,3)."""
        R = np.array([b.rotation for b in self]).reshape(-1, 3, 3)
        c = np.array([b.centre for b in self]).reshape(-1, 3)
        h = np.array([b.half for b in self]).reshape(-1, 3)
        signs = np.array(list(itertools.product((1, -1), repeat=3)), dtype=float)
        corners = c[:, None, :] + np.einsum("nij,nkj->nki", R, signs[None, :, :] * h[:, None, :]) if len(self) else np.zeros((0, 8, 3))
        return R, c, h, corners

    @functools.cached_property
    def fcl_objects(self) -> list[Any]:
        """python-fcl collision objects of the boxes (``fcl.Box`` primitives)."""
        return [b.fcl_object() for b in self]

    def distances(self, p: np.ndarray) -> np.ndarray:
        """Distance [m] from ``p`` to each box (0 inside)."""
        R, c, h, _ = self.arrays
        o = np.einsum("nji,nj->ni", R, np.asarray(p, dtype=float)[None, :] - c)
        d = o - np.minimum(np.maximum(o, -h), h)  # np.clip and np.linalg.norm, without their per-call cost
        return np.sqrt(np.add.reduce(d * d, axis=1))

    def extents_in(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Each box's extent (lower and upper corners, (n, 3)) along the axes of box ``k``, in its local
        coordinates: worked out once per ``k``."""
        cache = self.__dict__.setdefault("_extents", {})
        if k not in cache:
            b, corners = self[k], self.arrays[3]
            local = [(corners[j] - b.centre) @ b.rotation for j in range(len(self))]
            cache[k] = (np.array([v.min(axis=0) for v in local]), np.array([v.max(axis=0) for v in local]))
        return cache[k]

    def distances_many(self, points: np.ndarray) -> np.ndarray:
        """:meth:`distances` of each of ``points`` (m, 3): (m, n), in one call (the same values element by
        element: tests/perception/test_contact_geometry.py)."""
        R, c, h, _ = self.arrays
        o = np.einsum("nji,mnj->mni", R, np.asarray(points, dtype=float)[:, None, :] - c[None, :, :])
        d = o - np.minimum(np.maximum(o, -h), h)
        return np.sqrt(np.add.reduce(d * d, axis=2))


def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``np.clip(x, lo, hi)`` (the same values) without its per-call cost, which on 3-vectors is most of it."""
    return np.minimum(np.maximum(x, lo), hi)


def _norm(x: np.ndarray) -> float:
    """``float(np.linalg.norm(x))`` of a vector (the same value: the square root of its dot with itself)."""
    return math.sqrt(float(x.dot(x)))


def boxes_in_frame(boxes: Sequence[Any], T: np.ndarray | None = None) -> BoxSet:
    """``robot.urdf.Box`` primitives of frame F as :class:`OrientedBox` in the frame where F has pose ``T``."""
    return BoxSet(OrientedBox.from_box(b, T) for b in boxes)


def wrench_transform(T_frame_in_sensor: np.ndarray) -> np.ndarray:
    """6x6 ``A`` with ``W_frame = A W_sensor``: force in the frame's axes, moment about its origin."""
    T = np.asarray(T_frame_in_sensor, dtype=float)
    R, p = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R.T
    A[3:, 3:] = R.T
    A[3:, :3] = -R.T @ skew(p)
    return A


def transform_wrench(wrench_sensor: np.ndarray, T_frame_in_sensor: np.ndarray) -> np.ndarray:
    """The sensor-frame wrench expressed in a frame whose pose in the sensor frame is ``T``."""
    return wrench_transform(T_frame_in_sensor) @ np.asarray(wrench_sensor, dtype=float)


def line_of_action(force: np.ndarray, moment: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5-13: the point of the line of action nearest the origin, ``F x M / |F|^2``, and its unit direction."""
    F = np.asarray(force, dtype=float)
    M = np.asarray(moment, dtype=float)
    f2 = float(F @ F)
    if not (f2 > 0 and math.isfinite(f2)):
        raise ValueError(f"line_of_action: the force {F.tolist()!r} has no direction")
    return np.cross(F, M) / f2, F / math.sqrt(f2)


@dataclass(frozen=True)
class SurfaceHit:
    """Where the line enters the surface: point [m], line parameter ``t`` [m], box index, face axis and sign."""

    point: np.ndarray
    t: float
    box: int
    axis: int
    sign: int
    face: str
    normal: np.ndarray


def _enter(r0: np.ndarray, d: np.ndarray, b: OrientedBox) -> tuple[float, int, int] | None:
    """Slab test: parameter, axis and sign of the face through which the line enters ``b``."""
    o = b.local(r0)
    u = b.rotation.T @ d
    half = b.half + 1e-9
    t_in, t_out, axis, sign = -math.inf, math.inf, -1, 0
    for i in range(3):
        if abs(u[i]) < 1e-12:
            if abs(o[i]) > half[i]:
                return None
            continue
        t1 = (-half[i] - o[i]) / u[i]
        t2 = (half[i] - o[i]) / u[i]
        lo, hi = (t1, t2) if t1 < t2 else (t2, t1)
        if lo > t_in:
            t_in, axis, sign = lo, i, (-1 if u[i] > 0 else 1)
        t_out = min(t_out, hi)
    if axis < 0 or t_in > t_out:
        return None
    return t_in, axis, sign


def line_entries(r0: np.ndarray, d: np.ndarray, boxes: Sequence[OrientedBox], tol: float = 1e-7) -> list[SurfaceHit]:
    """Eq. 5-14/5-15: the points where the line ``r0 + t d`` enters the union of ``boxes``.

    Entry faces are exactly those with ``n . d < 0``; a point inside or on
    another box is not on the union's surface and is dropped. Sorted by ``t``.
    """
    hits = []
    for k, b in enumerate(boxes):
        e = _enter(r0, d, b)
        if e is None:
            continue
        t, axis, sign = e
        p = r0 + t * d
        p = b.world(np.clip(b.local(p), -b.half, b.half))
        if any(j != k and other.distance(p) <= tol for j, other in enumerate(boxes)):
            continue
        n = b.rotation[:, axis] * sign
        hits.append(SurfaceHit(p, float(t), k, axis, sign, face_name(b.name, axis, sign), n))
    return sorted(hits, key=lambda h: h.t)


def angle_to_cone(v: np.ndarray, box: OrientedBox, parts: Sequence[tuple[int, int]]) -> float:
    """Angle [rad] from the unit vector ``v`` to the normal cone of a box feature.

    ``parts`` are the (axis, sign) outward normals of the feature's faces in the
    box's axes: one for a face, two for an edge, three for a vertex.
    """
    vl = box.rotation.T @ np.asarray(v, dtype=float)
    pos = [max(0.0, s * vl[a]) for a, s in parts]
    w = math.sqrt(sum(x * x for x in pos))
    if w > 1e-12:
        return math.acos(min(1.0, w))
    return math.pi / 2 + math.asin(min(1.0, max(-s * vl[a] for a, s in parts)))


def plate_in_sensor(plate: Any | None = None, model: Any | None = None, grip_offset_m: Sequence[float] | None = None) -> np.ndarray:
    """4x4 pose of the plate frame P in the wrist-sensor frame: nominal tool pose times the gripped pose.

    ``grip_offset_m`` (sensor axes) shifts it, e.g. by the identified minus the
    drawn centre of mass of the gripped plate.
    """
    from autoinsert.fixture import PlateGeometry

    from .wrist import tool_in_sensor

    plate = plate or PlateGeometry()
    T = tool_in_sensor(model) @ plate.plate_in_tool()
    if grip_offset_m is not None:
        T = T.copy()
        T[:3, 3] += np.asarray(grip_offset_m, dtype=float)
    return T


def believed_plate_pose(
    tool_in_base: np.ndarray,
    plate_in_tool: np.ndarray,
    environment_in_base: np.ndarray,
    *,
    sensor_rotation: np.ndarray | None = None,
    corrected_sensor_rotation: np.ndarray | None = None,
    tool_position: np.ndarray | None = None,
) -> np.ndarray:
    """The believed 4x4 pose of P in the environment frame, for :meth:`ContactEstimator.estimate`.

    From the nominal tool pose at the resolver angles, optionally improved:
    ``tool_position`` replaces the tool's position (e.g. the GEC model's
    prediction, about a millimetre), and ``corrected_sensor_rotation`` (e.g.
    :meth:`GravityCompensator.tilt_corrected_rotation`) replaces the sensor's
    nominal ``sensor_rotation``: the tool turns with it. The rotation about the
    vertical stays the kinematics' (degrees off on this arm).
    """
    T = np.array(tool_in_base, dtype=float)
    if tool_position is not None:
        T[:3, 3] = np.asarray(tool_position, dtype=float)
    if corrected_sensor_rotation is not None:
        if sensor_rotation is None:
            raise ValueError("believed_plate_pose: corrected_sensor_rotation needs the nominal sensor_rotation too")
        T[:3, :3] = np.asarray(corrected_sensor_rotation) @ np.asarray(sensor_rotation).T @ T[:3, :3]
    return np.linalg.inv(np.asarray(environment_in_base, dtype=float)) @ T @ np.asarray(plate_in_tool, dtype=float)


@dataclass(frozen=True)
class _Feature:
    """A feature of a box near a query point: distance, its normal cone, its kind's dimension and direction."""

    box: int
    parts: tuple[tuple[int, int], ...]
    distance: float
    point: np.ndarray
    direction: np.ndarray | None  # edges only: unit direction in the query frame

    @property
    def dim(self) -> int:
        return 3 - len(self.parts)  # face 2, edge 1, vertex 0


def _as_set(boxes: Sequence[OrientedBox]) -> BoxSet:
    return boxes if isinstance(boxes, BoxSet) else BoxSet(boxes)


def _clean(q: np.ndarray, boxes: Sequence[OrientedBox], own: int) -> bool:
    """No other box touches ``q``: it is a convex feature of the union, not a seam."""
    d = _as_set(boxes).distances(q)
    d[own] = np.inf
    return bool(np.min(d) > _CLEAN_TOL) if len(d) else True


def _face_probe(q_l: np.ndarray, b: OrientedBox, axis: int, sign: int) -> np.ndarray:
    """The point (box-local) whose freedom tells whether the face point ``q_l`` is on the union's surface: just
    outside the face, nudged 0.1 mm towards the face's middle."""
    t = -np.sign(q_l) * 1e-4
    t[axis] = 0.0
    probe = q_l + t
    probe[axis] = sign * (b.half[axis] + 1e-4)
    return probe


def _face_rect_distance(a: OrientedBox, fa: tuple[int, int], b: OrientedBox, fb: tuple[int, int]) -> float:
    """Distance between two face rectangles (sampled on a's boundary and interior; exact enough for touching tests)."""
    grid = np.linspace(-1.0, 1.0, 9)
    best = math.inf
    ia, sa = fa
    free = [i for i in range(3) if i != ia]
    ib, sb = fb
    for u, v in itertools.product(grid, grid):
        ql = np.zeros(3)
        ql[ia] = sa * a.half[ia]
        ql[free[0]], ql[free[1]] = u * a.half[free[0]], v * a.half[free[1]]
        x = b.local(a.world(ql))
        y = np.clip(x, -b.half, b.half)
        y[ib] = sb * b.half[ib]
        best = min(best, float(np.linalg.norm(x - y)))
    return best


def surface_groups(boxes: Sequence[OrientedBox]) -> dict[str, str]:
    """Map every box face name to its *surface*: the coplanar faces that touch form one physical face.

    The plate's side is one flat face made of the plate's and the tube's
    outer faces (``plate+x|tube_xpos+x``); the four tube undersides form the
    plate's lower face. Names join the member faces with ``|``.
    """
    faces = [(k, (i, sg)) for k in range(len(boxes)) for i in range(3) for sg in (1, -1)]
    parent = list(range(len(faces)))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    planes = []
    for k, (i, sg) in faces:
        b = boxes[k]
        n = b.rotation[:, i] * sg
        planes.append((n, float(n @ (b.centre + n * b.half[i]))))
    for x, y in itertools.combinations(range(len(faces)), 2):
        (nx, cx), (ny, cy) = planes[x], planes[y]
        if nx @ ny < 1 - 1e-9 or abs(cx - cy) > 1e-9:
            continue
        (kx, fx), (ky, fy) = faces[x], faces[y]
        if kx != ky and _face_rect_distance(boxes[kx], fx, boxes[ky], fy) < 1e-6:
            parent[find(x)] = find(y)
    groups: dict[int, list[str]] = {}
    names = [face_name(boxes[k].name, i, sg) for k, (i, sg) in faces]
    for x in range(len(faces)):
        groups.setdefault(find(x), []).append(names[x])
    out = {}
    for members in groups.values():
        label = "|".join(members)
        for m in members:
            out[m] = label
    return out


def _exposed_many(features: Sequence[tuple[np.ndarray, tuple[int, ...], tuple[int, ...]]], b: OrientedBox,
                  boxes: Sequence[OrientedBox], own: int) -> list[bool]:
    """Is each ``(box-local point, fixed axes, their signs)`` of box ``b`` (``boxes[own]``) on the union's
    surface, in one distance query: a face point (one fixed axis) when its :func:`_face_probe` is free space, an
    edge or a vertex point when it is :func:`_clean`."""
    if not features:
        return []
    probes, tols = [], []
    for q_l, axes, signs in features:
        if len(axes) == 1:
            probes.append(_face_probe(q_l, b, axes[0], signs[0]))
            tols.append(1e-9)
        else:
            probes.append(q_l)
            tols.append(_CLEAN_TOL)
    world = np.einsum("ij,mj->mi", b.rotation, np.array(probes)) + b.centre  # b.world of each, in one call
    d = _as_set(boxes).distances_many(world)
    d[:, own] = np.inf
    if d.shape[1] == 0:
        return [True] * len(features)
    return [bool(m > tol) for m, tol in zip(d.min(axis=1), tols)]


def _escape_points(ql: np.ndarray, b: OrientedBox, free: Sequence[int], boxes: Sequence[OrientedBox], own: int) -> list[np.ndarray]:
    """Points of a face or an edge of ``b`` (local coordinates) just past the boxes that cover ``ql``.

    Each covering box's footprint along the feature's free axes is stepped
    over (both ways, one axis at a time, and both axes for a face's corners);
    the caller keeps the nearest that is exposed.
    """
    out = []
    los, his = _as_set(boxes).extents_in(own)
    q = ql[free]
    covering = np.all((q >= los[:, free] - 1e-6) & (q <= his[:, free] + 1e-6), axis=1)
    covering[own] = False
    for j in np.flatnonzero(covering).tolist():  # the boxes that cover this point along the feature
        lo, hi = los[j], his[j]
        options: list[list[float]] = [[lo[f] - 1e-5, hi[f] + 1e-5] for f in free]
        for f, opts in zip(free, options):
            for v in opts:
                c = ql.copy()
                c[f] = v
                out.append(c)
        if len(free) == 2:
            for v0, v1 in itertools.product(options[0], options[1]):
                c = ql.copy()
                c[free[0]], c[free[1]] = v0, v1
                out.append(c)
    return [_clip(c, -b.half, b.half) for c in out]


def _box_features(p: np.ndarray, k: int, boxes: Sequence[OrientedBox], reach: float) -> list[_Feature]:
    """Every exposed face, and clean edge and vertex, of ``boxes[k]`` within ``reach`` of ``p``.

    A face or an edge may be partly covered by a neighbour (the floor under a
    rail): its nearest exposed point is used. A vertex touching another box is
    not a convex feature of the union (a rail's foot on the floor).
    """
    b = boxes[k]
    o = b.local(p)
    out = []
    near = []  # the features within reach, nearest points first-tested for exposure in one call
    for n_fixed in (1, 2, 3):
        for axes in itertools.combinations(range(3), n_fixed):
            for signs in itertools.product((1, -1), repeat=n_fixed):
                ql = _clip(o, -b.half, b.half)
                for a, sg in zip(axes, signs):
                    ql[a] = sg * b.half[a]
                if _norm(ql - o) <= reach:
                    near.append((axes, signs, ql))
    first = _exposed_many([(ql, axes, signs) for axes, signs, ql in near], b, boxes, k)
    for (axes, signs, ql), exposed in zip(near, first):
        free = [i for i in range(3) if i not in axes]
        if not exposed:
            if not free:
                continue
            escapes = _escape_points(ql, b, free, boxes, k)
            found = [c for c, ok in zip(escapes, _exposed_many([(c, axes, signs) for c in escapes], b, boxes, k)) if ok]
            if not found:
                continue
            ql = min(found, key=lambda c: _norm(c - o))
        dist = _norm(ql - o)
        if dist > reach:
            continue
        direction = b.rotation[:, free[0]] if len(axes) == 2 else None
        out.append(_Feature(k, tuple(zip(axes, signs)), dist, b.world(ql), direction))
    return out


def _g(x: float, s: float) -> float:
    return math.exp(-0.5 * (x / s) ** 2) if s > 0 else (1.0 if x == 0 else 0.0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (numpy's is slow for single small vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _line(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    F, M = W[:3], W[3:]
    f2 = float(F @ F)
    return _cross(F, M) / f2, F / math.sqrt(f2)


def _numeric_jacobian(fun: Any, W: np.ndarray) -> np.ndarray:
    """Central differences of ``fun(W)`` (a vector) over the six wrench components."""
    scale = max(float(np.linalg.norm(W[:3])), 1e-3)
    cols = []
    for k in range(6):
        h = 1e-6 * scale * (1.0 if k < 3 else 0.1)
        e = np.zeros(6)
        e[k] = h
        cols.append((np.atleast_1d(fun(W + e)) - np.atleast_1d(fun(W - e))) / (2 * h))
    return np.array(cols).T


@dataclass(frozen=True)
class _PlateEdge:
    box: int
    parts: tuple[tuple[int, int], ...]
    a: np.ndarray
    b: np.ndarray


@dataclass
class _Candidate:
    """A plate feature the line of action can pass through: face entry, edge or vertex."""

    point: np.ndarray
    box: int
    parts: tuple[tuple[int, int], ...]
    face: str
    cov: np.ndarray
    line_m2: float  # squared Mahalanobis distance of the line from the point (0 for a face entry)
    excess: float = 0.0
    plate_L: float = 0.0
    point_L: float = 0.0
    any_L: float = 0.0
    mating: str | None = None
    mating_d: float | None = None
    flush: tuple[str, str] | None = None
    near_env: bool = False

    @property
    def dim(self) -> int:
        return 3 - len(self.parts)


_PLATE_CACHE: dict[tuple[Any, ...], Any] = {}


class ContactEstimator:
    """Contact estimate (point, face, candidates, multi-contact flag) from one contact wrench.

    ``plate_boxes`` are the plate's boxes in P (``PlateGeometry.boxes_in_plate()``),
    ``plate_in_sensor`` the 4x4 pose of P in the sensor frame. ``environment``
    are the mating boxes (``ReceptacleGeometry.boxes_in_receptacle()``) in their
    frame R; :meth:`estimate` then takes the believed pose of P in R, which is
    trusted to ``pose_std_m`` (horizontal position, per axis),
    ``vertical_std_m`` (height; default the same), ``orientation_std_rad``
    (rotation about the environment's vertical) and ``tilt_std_rad`` (about
    the horizontals; default the same).
    ``friction`` is the plate-to-fixture Coulomb coefficient. ``model_error``
    is the relative accuracy of the calibrated wrench (added to the reading's
    covariance); ``geometry_std_m`` the tolerance of the plate's geometry
    (machining, rounded corners) used when a point is snapped to an edge or a
    vertex. ``feature_prior`` weighs vertex, edge and face candidates when
    ranking them: when the line passes within its noise of a corner, the
    corner is the likelier contact than a face point a few millimetres away
    (a first contact between convex bodies is a vertex or a crossing edge);
    the thresholds of the verdict do not use it.
    """

    def __init__(
        self,
        plate_boxes: Sequence[Any],
        plate_in_sensor: np.ndarray,
        environment: Sequence[Any] | None = None,
        *,
        friction: float = 0.2,
        pose_std_m: float = 0.04,
        orientation_std_rad: float = 0.05,
        tilt_std_rad: float | None = None,
        vertical_std_m: float | None = None,
        residual_sigmas: float = 4.0,
        significance_chi2: float = CHI2_3_999,
        point_threshold: float = math.exp(-0.5 * 3.0**2),
        edge_crossing_rad: float = math.radians(1.0),
        model_error: float = 2e-3,
        geometry_std_m: float = 1e-3,
        feature_prior: tuple[float, float, float] = (1.0, 0.6, 0.35),
        distributed_ratio: float = 0.1,
        impossible_threshold: float = math.exp(-0.5 * 4.0**2),
    ) -> None:
        if not (0 <= friction <= 2 and math.isfinite(friction)):
            raise ValueError(f"ContactEstimator.friction: expected 0..2, got {friction!r}")
        if not (pose_std_m > 0 and math.isfinite(pose_std_m)):
            raise ValueError(f"ContactEstimator.pose_std_m: expected > 0, got {pose_std_m!r}")
        if not (orientation_std_rad >= 0 and math.isfinite(orientation_std_rad)):
            raise ValueError(f"ContactEstimator.orientation_std_rad: expected >= 0, got {orientation_std_rad!r}")
        T = np.asarray(plate_in_sensor, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError("ContactEstimator.plate_in_sensor: expected a finite 4x4 pose")
        self.plate = boxes_in_frame(plate_boxes)
        if not self.plate:
            raise ValueError("ContactEstimator.plate_boxes: no boxes")
        self.plate_in_sensor = T
        self._A = wrench_transform(T)
        self.environment = tuple(environment) if environment is not None else None
        self.friction = float(friction)
        self.pose_std_m = float(pose_std_m)
        self.orientation_std_rad = float(orientation_std_rad)
        self.tilt_std_rad = float(orientation_std_rad if tilt_std_rad is None else tilt_std_rad)
        self.vertical_std_m = float(pose_std_m if vertical_std_m is None else vertical_std_m)
        if not (self.vertical_std_m > 0 and math.isfinite(self.vertical_std_m)):
            raise ValueError(f"ContactEstimator.vertical_std_m: expected > 0, got {vertical_std_m!r}")
        self.residual_sigmas = float(residual_sigmas)
        self.significance_chi2 = float(significance_chi2)
        self.point_threshold = float(point_threshold)
        self.edge_crossing_rad = float(edge_crossing_rad)
        self.model_error = float(model_error)
        self.geometry_std_m = float(geometry_std_m)
        if len(feature_prior) != 3 or not all(0 < x <= 1 for x in feature_prior):
            raise ValueError(f"ContactEstimator.feature_prior: expected 3 weights in (0, 1], got {feature_prior!r}")
        self.feature_prior = tuple(float(x) for x in feature_prior)
        if not (0 < distributed_ratio < 1):
            raise ValueError(f"ContactEstimator.distributed_ratio: expected (0, 1), got {distributed_ratio!r}")
        self.distributed_ratio = float(distributed_ratio)
        self.impossible_threshold = float(impossible_threshold)
        try:
            key: Any = tuple(plate_boxes)
            hash(key)
        except TypeError:  # boxes given as arrays: no caching
            key = None
        cached = _PLATE_CACHE.get(key) if key is not None else None
        if cached is None:
            cached = (self._plate_skeleton(), surface_groups(self.plate))
            if key is not None and len(_PLATE_CACHE) < 16:
                _PLATE_CACHE[key] = cached
        (self._vertices, self._edges), self.surfaces = cached
        self._plate_fcl = self.plate.fcl_objects
        # farthest point of the plate from the sensor origin [m]: the longest lever a contact force can have
        self._sensor_reach = max(
            float(np.linalg.norm(T[:3, :3] @ b.world(np.array(sg) * b.half) + T[:3, 3]))
            for b in self.plate for sg in itertools.product((1, -1), repeat=3)
        )

    # ------------------------------------------------------------------ geometry of the plate
    def _plate_skeleton(self) -> tuple[list[tuple[int, tuple[tuple[int, int], ...], np.ndarray]], list[_PlateEdge]]:
        """The union's convex vertices (clean box vertices) and every box edge (cleanliness checked per point)."""
        verts, edges = [], []
        for k, b in enumerate(self.plate):
            for signs in itertools.product((1, -1), repeat=3):
                v = b.world(np.array(signs) * b.half)
                if _clean(v, self.plate, k):
                    verts.append((k, tuple(zip(range(3), signs)), v))
            for i, j in itertools.combinations(range(3), 2):
                free = 3 - i - j
                for si, sj in itertools.product((1, -1), repeat=2):
                    lo = np.zeros(3)
                    lo[i], lo[j], lo[free] = si * b.half[i], sj * b.half[j], -b.half[free]
                    hi = lo.copy()
                    hi[free] = b.half[free]
                    edges.append(_PlateEdge(k, ((i, si), (j, sj)), b.world(lo), b.world(hi)))
        return verts, edges

    def _face_of(self, box: int, parts: Sequence[tuple[int, int]], d: np.ndarray) -> str:
        b = self.plate[box]
        axis, sign = min(parts, key=lambda f: float((b.rotation[:, f[0]] * f[1]) @ d))
        return face_name(b.name, axis, sign)

    def _candidates(self, W: np.ndarray, cov: np.ndarray) -> list[_Candidate]:
        """Face entries (eq. 5-14/5-15), and edges and vertices the line passes within its noise of."""
        r0, d = _line(W)
        F = W[:3]
        fnorm = float(np.linalg.norm(F))
        P = np.eye(3) - np.outer(d, d)
        s0 = self.geometry_std_m
        out: list[_Candidate] = []
        for h in line_entries(r0, d, self.plate):
            n, c = h.normal, float(h.normal @ h.point)

            def plane_point(w: np.ndarray, n: np.ndarray = n, c: float = c) -> np.ndarray:
                r, dd = _line(w)
                return r + ((c - n @ r) / (n @ dd)) * dd

            J = _numeric_jacobian(plane_point, W)
            cp = J @ cov @ J.T
            out.append(_Candidate(h.point, h.box, ((h.axis, h.sign),), h.face, (cp + cp.T) / 2, 0.0))
        # a rough bound on how far the line can be from a feature it passes through (prefilter)
        sig_m = math.sqrt(float(np.trace(cov[3:, 3:]))) / fnorm
        sig_dir = math.sqrt(float(np.trace(P @ cov[:3, :3] @ P))) / fnorm
        for k, parts, v in self._vertices:
            off = P @ (v - r0)
            bound = 6.0 * (sig_m + sig_dir * float(np.linalg.norm(v - r0)) + s0) + 0.01
            if float(np.linalg.norm(off)) > bound:
                continue
            J = _numeric_jacobian(lambda w, v=v: (np.eye(3) - np.outer(_line(w)[1], _line(w)[1])) @ (v - _line(w)[0]), W)
            ce = J @ cov @ J.T + s0**2 * P
            m2 = float(off @ np.linalg.pinv(ce, rcond=1e-10, hermitian=True) @ off)
            if m2 > 25.0:
                continue
            out.append(_Candidate(v, k, parts, self._face_of(k, parts, d), s0**2 * np.eye(3), m2))
        for e in self._edges:
            t = e.b - e.a
            length = float(np.linalg.norm(t))
            t = t / length
            nrm = _cross(d, t)
            sin = float(np.linalg.norm(nrm))
            if sin < 0.05:  # the line runs along the edge: the face entries cover it
                continue
            # closest point on the edge's line to the line of action
            w0 = e.a - r0
            b_ = float(d @ t)
            denom = 1.0 - b_ * b_
            s_edge = (b_ * float(d @ w0) - float(t @ w0)) / denom
            if not (0.0 <= s_edge <= length):
                continue
            x = e.a + s_edge * t
            if not _clean(x, self.plate, e.box):
                continue
            nrm = nrm / sin
            dist = float((x - r0) @ nrm)
            bound = 6.0 * (sig_m + sig_dir * float(np.linalg.norm(x - r0)) + s0) + 0.01
            if abs(dist) > bound:
                continue

            def common(w: np.ndarray, a: np.ndarray = e.a, t: np.ndarray = t) -> np.ndarray:
                r, dd = _line(w)
                nn = _cross(dd, t)
                nn = nn / np.linalg.norm(nn)
                w0_ = a - r
                bb = float(dd @ t)
                se = (bb * float(dd @ w0_) - float(t @ w0_)) / (1.0 - bb * bb)
                return np.array([float((a - r) @ nn), se])

            J = _numeric_jacobian(common, W)
            cc = J @ cov @ J.T
            m2 = dist**2 / (float(cc[0, 0]) + s0**2)
            if m2 > 25.0:
                continue
            cp = (float(cc[1, 1]) + s0**2) * np.outer(t, t) + s0**2 * (np.eye(3) - np.outer(t, t))
            out.append(_Candidate(x, e.box, e.parts, self._face_of(e.box, e.parts, d), cp, m2))
        return out

    def _environment_in_plate(self, plate_in_environment: np.ndarray) -> tuple[OrientedBox, ...]:
        T = np.linalg.inv(np.asarray(plate_in_environment, dtype=float))
        return boxes_in_frame(self.environment or (), T)

    def _near_environment(self, p: np.ndarray, env: Sequence[OrientedBox], reach: float) -> list[_Feature]:
        """Clean features of the environment boxes within ``reach`` of ``p`` (boxes pre-selected with python-fcl)."""
        import fcl

        probe = fcl.CollisionObject(fcl.Sphere(1e-4), fcl.Transform(np.eye(3), np.asarray(p, dtype=float)))
        out: list[_Feature] = []
        objs = _as_set(env).fcl_objects
        for k in range(len(env)):
            res = fcl.DistanceResult()
            dist = fcl.distance(probe, objs[k], fcl.DistanceRequest(), res)
            if dist > reach:
                continue
            out.extend(_box_features(p, k, env, reach))
        return out

    def _plate_direction(self, c: _Candidate) -> np.ndarray:
        """The candidate feature's characteristic direction: an edge's direction, a face's normal (P axes)."""
        b = self.plate[c.box]
        if c.dim == 1:
            (i, _), (j, _) = c.parts
            return b.rotation[:, 3 - i - j]
        if c.dim == 2:
            (i, si), = c.parts
            return b.rotation[:, i] * si
        return np.zeros(3)

    def _belief_rotations(self, vertical: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotations sampling the believed pose's orientation error (+-2.5 sigma about the vertical and the
        horizontals) and their Gaussian weights."""
        import pinocchio as pin

        v = vertical / np.linalg.norm(vertical)
        h1 = np.cross(v, [1.0, 0.0, 0.0])
        if np.linalg.norm(h1) < 0.1:
            h1 = np.cross(v, [0.0, 1.0, 0.0])
        h1 /= np.linalg.norm(h1)
        h2 = np.cross(v, h1)
        sy, st = max(self.orientation_std_rad, 1e-6), max(self.tilt_std_rad, 1e-6)
        rots, weights = [], []
        for a in np.linspace(-2.5, 2.5, 11):
            for b in (-2.0, 0.0, 2.0):
                for c in (-2.0, 0.0, 2.0):
                    rots.append(pin.exp3(a * sy * v) @ pin.exp3(b * st * h1) @ pin.exp3(c * st * h2))
                    weights.append(math.exp(-0.5 * (a * a + b * b + c * c)))
        w = np.array(weights)
        return np.array(rots), w / w.sum()

    def _parallel_probability(self, kind: str, plate_dir: np.ndarray, env_dir: np.ndarray,
                              rotations: tuple[np.ndarray, np.ndarray]) -> float:
        """How consistent "parallel within ``edge_crossing_rad``" is with the belief: lines (edge-edge),
        opposite normals (face-face) or an edge in a face's plane.

        Contact aligns flat features (a face pushed onto a face ends flush), so
        "parallel" is a hypothesis of its own, scored by how far the believed
        angle is from it in units of the belief's orientation error along that
        angle (1 when within it).
        """
        R, w = rotations
        c = (R @ plate_dir) @ env_dir
        if kind == "lines":
            ang = np.arccos(np.clip(np.abs(c), 0.0, 1.0))
        elif kind == "normals":
            ang = np.arccos(np.clip(-c, -1.0, 1.0))
        else:
            ang = np.arcsin(np.clip(np.abs(c), 0.0, 1.0))
        mid = len(ang) // 2  # the unperturbed sample (zero rotation)
        a0 = float(ang[mid])
        spread = math.sqrt(float(w @ (ang - a0) ** 2)) + 1e-4
        return _g(max(0.0, a0 - self.edge_crossing_rad), spread)

    def _crossing_probability(self, plate_dir: np.ndarray, env_dir: np.ndarray, rotations: tuple[np.ndarray, np.ndarray]) -> float:
        """Probability over the belief's orientation error that two edges cross by more than ``edge_crossing_rad``."""
        R, w = rotations
        ang = np.arccos(np.clip(np.abs((R @ plate_dir) @ env_dir), 0.0, 1.0))
        return float(w @ (ang >= self.edge_crossing_rad))

    def _pair_kind(self, plate_dim: int, plate_dir: np.ndarray, env_f: _Feature, env: Sequence[OrientedBox],
                   rotations: tuple[np.ndarray, np.ndarray], d: np.ndarray, cone_rad: float) -> tuple[float, float]:
        """(weight as a single point contact, weight as a line or face contact) of a plate-environment pair.

        A vertex touching anything is a point. Crossing edges are a point,
        parallel edges a line; an edge on a face or two faces are a line or
        face contact when parallel and impossible otherwise. "Parallel" is
        judged within ``edge_crossing_rad`` over the believed pose's
        orientation uncertainty (accurate tilt, poor rotation about the
        vertical), hence weights. An environment edge whose adjacent face's
        normal already explains the force direction (within ``cone_rad``) counts
        as that face when the plate feature can lie on it: a plate edge lying on a rail is a line contact,
        whichever of the rail's top edges it is nearest in the believed pose,
        while a plate edge crossing the rail's edge stays a point.
        """
        if plate_dim == 0 or env_f.dim == 0:
            return 1.0, 0.0
        b = env[env_f.box]
        normals = [b.rotation[:, i] * si for i, si in env_f.parts]
        if env_f.dim == 1:
            on_face = 0.0  # probability that the plate feature lies on an adjacent face that explains the force
            for n_face in normals:
                if math.acos(float(np.clip(n_face @ d, -1.0, 1.0))) <= cone_rad:
                    kind = "in_plane" if plate_dim == 1 else "normals"
                    on_face = max(on_face, self._parallel_probability(kind, plate_dir, n_face, rotations))
            if plate_dim == 1:
                p_cross = self._crossing_probability(plate_dir, env_f.direction, rotations)
                p_par = self._parallel_probability("lines", plate_dir, env_f.direction, rotations)
                return p_cross * (1.0 - on_face), max(p_par, on_face)
            return 0.0, max(on_face, self._parallel_probability("in_plane", env_f.direction, plate_dir, rotations))
        n_face = normals[0]
        kind = "in_plane" if plate_dim == 1 else "normals"
        return 0.0, self._parallel_probability(kind, plate_dir, n_face, rotations)

    def _consistency(self, p: np.ndarray, q: np.ndarray, env: Sequence[OrientedBox], vertical: np.ndarray,
                     s_e: float) -> float:
        """Likelihood factor that the plate can touch the environment feature at ``q`` with its point ``p``.

        The believed pose is shifted by ``q - p`` so that they touch; python-fcl
        then looks for where the plate would go *into* the environment
        (``CollisionRequest(enable_contact=True)``: its default request gives
        no usable normals or depths). Only penetrations along the vertical are
        counted: the believed tilt is accurate (it comes from gravity), the
        rotation about the vertical is not.
        """
        import fcl

        shift = np.asarray(q, dtype=float) - np.asarray(p, dtype=float)
        sv = abs(float(shift @ vertical))
        if float(shift @ shift) < 1e-12 or sv * sv < 0.5 * float(shift @ shift):
            return 1.0  # only a re-anchoring mostly along the vertical is checked (the tilt is well known)
        depth = 0.0
        req = fcl.CollisionRequest(enable_contact=True, num_max_contacts=8)
        env_objs = [fcl.CollisionObject(fcl.Box(*(2.0 * b.half)), fcl.Transform(b.rotation, b.centre - shift)) for b in env]
        for pbox in self._plate_fcl:
            for eo in env_objs:
                res = fcl.CollisionResult()
                if fcl.collide(pbox, eo, req, res):
                    for ct in res.contacts:
                        if abs(float(np.asarray(ct.normal) @ vertical)) > 0.7:
                            depth = max(depth, float(ct.penetration_depth))
        tol = 2e-3
        return _g(max(0.0, depth - tol), s_e)

    def _verdict(self, kind: str, detail: str, n: int, **kw: Any) -> ContactEstimate:
        return ContactEstimate(kind=kind, detail=detail, n_readings=n, **kw)

    # ------------------------------------------------------------------ main
    def estimate(self, contact: WristReading, plate_in_environment: np.ndarray | None = None) -> ContactEstimate:
        """The verdict for the contact wrench ``contact`` (sensor frame, gravity removed).

        ``plate_in_environment`` is the believed 4x4 pose of P in the
        environment frame; without it (or without environment boxes) the
        candidates are ranked by friction alone.
        """
        n = contact.n_readings
        W_s = np.asarray(contact.wrench, dtype=float)
        if not np.all(np.isfinite(W_s)):
            bad = [c for c, v in zip(("Fx", "Fy", "Fz", "Tx", "Ty", "Tz"), W_s) if not math.isfinite(v)]
            return self._verdict("ill_conditioned", f"the wrench has non-finite components ({', '.join(bad)})", n)
        cov_s = np.asarray(contact.covariance, dtype=float)
        if not np.all(np.isfinite(cov_s)) or np.min(np.linalg.eigvalsh((cov_s + cov_s.T) / 2)) <= 0:
            return self._verdict("ill_conditioned", "the wrench covariance is not positive definite", n)
        if plate_in_environment is not None:
            Tpe = np.asarray(plate_in_environment, dtype=float)
            if Tpe.shape != (4, 4) or not np.all(np.isfinite(Tpe)):
                return self._verdict("ill_conditioned", "the believed plate pose is not a finite 4x4 matrix", n)
        eps = self.model_error
        cov_s = cov_s + np.diag([(eps * float(np.linalg.norm(W_s[:3]))) ** 2] * 3 + [(eps * float(np.linalg.norm(W_s[3:]))) ** 2] * 3)
        W = self._A @ W_s
        cov = self._A @ cov_s @ self._A.T
        cov = (cov + cov.T) / 2
        F, M = W[:3], W[3:]
        common: dict[str, Any] = dict(force_n=F, moment_nm=M, wrench_covariance=cov)
        chi_f = float(F @ np.linalg.solve(cov[:3, :3], F))
        chi_m_s = float(W_s[3:] @ np.linalg.solve(cov_s[3:, 3:], W_s[3:]))
        fnorm = float(np.linalg.norm(F))
        if chi_f < self.significance_chi2:
            # Is the moment more than any force within the noise could make anywhere on the plate?
            s_f = math.sqrt(float(np.max(np.linalg.eigvalsh(cov[:3, :3]))))
            s_m = math.sqrt(float(np.max(np.linalg.eigvalsh(cov_s[3:, 3:]))))
            reach = (fnorm + 3.0 * s_f) * self._sensor_reach + 3.0 * s_m
            m_s = float(np.linalg.norm(W_s[3:]))
            if chi_m_s >= self.significance_chi2 and m_s > reach:
                return self._verdict("multi", f"a moment of {m_s:.2f} Nm without a significant net force "
                                     f"({fnorm:.1f} N): opposing contacts (a couple, e.g. jammed on two rails)", n,
                                     multi_cause="couple", **common)
            return self._verdict("no_contact", f"the force ({fnorm:.1f} N) is below the noise floor "
                                 f"(chi2 {chi_f:.1f} < {self.significance_chi2:g})", n, **common)
        r0, d = line_of_action(F, M)
        # eq. 5-13 residual: the moment along the line of action (zero for one point force)
        tau = float(d @ M)
        g = np.concatenate([(M - tau * d) / fnorm, d])
        sigma_tau = math.sqrt(max(float(g @ cov @ g), 1e-18))
        z = tau / sigma_tau
        common.update(residual_torque_nm=tau, residual_sigma=z)
        if abs(z) > self.residual_sigmas:
            return self._verdict("multi", f"residual torque {tau:.3f} Nm about the line of action is {abs(z):.1f} sigma "
                                 "above the noise: no single point contact explains the wrench", n,
                                 multi_cause="torque_residual", **common)
        cands = self._candidates(W, cov)
        if not cands:
            return self._verdict("multi", "the line of action misses the plate: no single contact point on it "
                                 "explains the wrench", n, multi_cause="no_admissible_point", **common)
        P_perp = np.eye(3) - np.outer(d, d)
        sig_dir = math.sqrt(max(float(np.max(np.linalg.eigvalsh(P_perp @ cov[:3, :3] @ P_perp))), 0.0)) / fnorm
        mu_angle = math.atan(self.friction)
        s_ang_p = math.hypot(sig_dir, 0.02)
        s_ang_e = math.sqrt(sig_dir**2 + max(self.orientation_std_rad, self.tilt_std_rad) ** 2 + 0.02**2)
        env = None
        rotations = vertical = None
        if self.environment and plate_in_environment is not None:
            env = self._environment_in_plate(plate_in_environment)
            vertical = np.linalg.inv(np.asarray(plate_in_environment, dtype=float))[:3, 2]
            rotations = self._belief_rotations(vertical)
        for c in cands:
            c.excess = max(0.0, angle_to_cone(-d, self.plate[c.box], c.parts) - mu_angle)
            c.plate_L = math.exp(-0.5 * c.line_m2) * _g(c.excess, s_ang_p)
            c.point_L = c.any_L = c.plate_L
        max_plate_L = max(c.plate_L for c in cands)
        for c in cands:
            if env is None or c.plate_L < 1e-3 * max_plate_L:
                continue
            s_p = math.sqrt(max(float(np.max(np.linalg.eigvalsh(c.cov))), 0.0))
            s_e = math.hypot(self.pose_std_m, s_p)
            s_v = math.hypot(self.vertical_std_m, s_p)
            efeat = self._near_environment(c.point, env, 4.0 * s_e)
            c.near_env = bool(efeat)
            c.point_L = c.any_L = 0.0
            plate_dir = self._plate_direction(c)
            pairs = []
            for ef in efeat:
                ex_e = max(0.0, angle_to_cone(d, env[ef.box], ef.parts) - mu_angle)
                off = ef.point - c.point
                dv = float(off @ vertical)
                dh = math.sqrt(max(float(off @ off) - dv * dv, 0.0))
                L = c.plate_L * _g(dh, s_e) * _g(dv, s_v) * _g(ex_e, s_ang_e)
                if L < 1e-6:
                    continue
                w_point, w_line = self._pair_kind(c.dim, plate_dir, ef, env, rotations, d, mu_angle + 2.0 * s_ang_e)
                pairs.append((L, w_point, w_line, ef))
            # the best explanations, checked for consistency: touching there must not push the plate into the floor
            for L, w_point, w_line, ef in sorted(pairs, key=lambda x: -x[0] * max(x[1], x[2]))[:8]:
                if w_point * L <= c.point_L and w_line * L <= c.any_L:
                    continue
                L = L * self._consistency(c.point, ef.point, env, vertical, s_v)
                if w_point * L > c.point_L:
                    c.point_L, c.mating, c.mating_d = w_point * L, _feature_name(env[ef.box].name, ef.parts), ef.distance
                if w_line * L > c.any_L:
                    c.any_L = w_line * L
                    c.flush = (_feature_name(self.plate[c.box].name, c.parts), _feature_name(env[ef.box].name, ef.parts))
        return self._decide(cands, env is not None, n, common)

    def _decide(self, cands: list[_Candidate], with_env: bool, n: int, common: dict[str, Any]) -> ContactEstimate:
        fnorm = float(np.linalg.norm(common["force_n"]))

        def records(key: str) -> tuple[ContactCandidate, ...]:
            def score(c: _Candidate) -> float:
                return getattr(c, key) * self.feature_prior[c.dim]

            ranked = sorted(cands, key=lambda c: -score(c))
            kept: list[_Candidate] = []
            for c in ranked:  # one entry per place: the best feature within 3 mm
                if all(float(np.linalg.norm(c.point - k.point)) > 3e-3 for k in kept):
                    kept.append(c)
            total = sum(score(c) for c in kept)
            return tuple(
                ContactCandidate(
                    point_plate_m=c.point, face=c.face, feature=_feature_name(self.plate[c.box].name, c.parts),
                    likelihood=(score(c) / total) if total > 0 else 0.0, covariance_m2=c.cov,
                    friction_excess_rad=c.excess, mating=c.mating if key == "point_L" else None,
                    mating_distance_m=c.mating_d if key == "point_L" else None,
                    surface=self.surfaces.get(c.face, c.face),
                )
                for c in kept
            )

        if max(c.plate_L for c in cands) < self.point_threshold:
            worst = min(c.excess for c in cands)
            return self._verdict("multi", f"the force is {math.degrees(worst):.1f} deg outside the friction cone at every "
                                 "feature of the plate its line passes through", n, multi_cause="no_admissible_point",
                                 candidates=records("plate_L"), **common)
        key = "point_L"
        note = ""
        best_point = max(c.point_L for c in cands)
        flushest = max(cands, key=lambda c: c.any_L)
        floor = self.impossible_threshold
        if with_env and flushest.flush is not None and flushest.any_L >= floor and (
            best_point < self.distributed_ratio * flushest.any_L
        ):
            pf, ef = flushest.flush
            return self._verdict("multi", f"distributed contact: {pf} flush against {ef} (the best single-point "
                                 f"explanation is {best_point / flushest.any_L:.2g} times as likely)", n,
                                 multi_cause="distributed", flush=flushest.flush, candidates=records("any_L"), **common)
        if with_env and best_point < floor:
            if any(c.near_env for c in cands) and flushest.any_L < floor:
                return self._verdict("multi", "no modelled surface can touch the plate where the line of action enters "
                                     "it: no single contact explains the wrench", n, multi_cause="no_admissible_point",
                                     candidates=records("plate_L"), **common)
            # Nothing modelled is near (an unmodelled object): fall back to the ranking by friction alone.
            note = "; no modelled mating surface explains it (ranked by friction only)"
            key = "plate_L"
        recs = records(key)
        best = recs[0]
        amb = " (ambiguous: see candidates)" if sum(1 for c in recs if c.likelihood > 0.05) > 1 else ""
        p = best.point_plate_m
        return self._verdict(
            "point",
            f"point contact on {best.face} ({best.feature}) at ({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}, {p[2] * 1e3:.1f}) mm, "
            f"{fnorm:.1f} N, likelihood {best.likelihood:.2f}{amb}{note}",
            n, point_plate_m=p, face=best.face, surface=best.surface, covariance_m2=best.covariance_m2,
            candidates=recs, **common,
        )
