"""The thesis' own kinematic insertion simulator (section 5.4), fast, behind the Cartesian-arm seam.

- The plate perfectly tracks the slew-limited commanded pose, except that it
  cannot sink into the fixture: a step that would penetrate deeper than
  ``max_penetration_m`` is cut at first contact and the rest of the step is
  tried with its component into the contact normals removed (the plate slides
  along the surface it touches). A blocked rotation stays blocked.
- Penetration is the exact box-box penetration depth from the separating-axis
  test (the 15 axes of two boxes), vectorised over every plate box against
  every fixture box, and over many candidate poses at once: cutting a step at
  first contact evaluates 16 fractions of it per call, twice (resolution 1/289
  of a step, finer than a micrometre at the slew limit), instead of a serial
  bisection. In the true receptacle's frame every fixture box is axis-aligned
  and every plate box shares the plate's rotation, so the 15 axes are common
  to all pairs. Each tick's pose is tested by :class:`_FastPairDepths`: the
  same depths in a few numpy calls, the rotation's share kept while a slide
  changes the rotation by rounding only, with :class:`_PairDepths` itself
  deciding whenever a depth is within the fast one's error bound of a threshold.
- python-fcl box intersections (plate, tubes, handle vs. floor and rails), for
  the pairs the separating-axis test finds overlapping, give the contact
  points and normals; the simulated contact force is the sum of the contact
  normals scaled to a constant magnitude, plus friction mu = 0.2 opposing the
  motion, plus thesis Table 2 Gaussian noise.
- The true receptacle (``ReceptacleGeometry.misalign``) sits displaced from
  where the planner is told it is by the trial's random initial misalignment.

The arm's belief of its tool pose is the commanded pose itself (perfect
tracking); the misalignment is what the planner does not know.
"""

from __future__ import annotations

import itertools
import math
import operator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

import fcl
import numpy as np

from autoinsert.backends import World
from autoinsert.fixture import ReceptacleGeometry, seat_check
from autoinsert.robot.arm import ArmSample
from autoinsert.robot.cartesian import SlewLimits
from autoinsert.robot.compliance import Admittance, Compliance
from autoinsert.robot.ik import rpy_matrix
from autoinsert.robot.model import ModelError, default_model
from autoinsert.robot.urdf import Box

__all__ = ["KinematicConfig", "KinematicSim", "Contact", "box_depths"]

_FRACTIONS = np.linspace(0.0, 1.0, 17)[1:]  # candidate fractions of a blocked step, per refinement round


@dataclass(frozen=True)
class KinematicConfig:
    """The kinematic backend's settings."""

    receptacle: ReceptacleGeometry = field(default_factory=ReceptacleGeometry)  # the TRUE one (with misalign)
    force_n: float = 50.0  # constant contact-force magnitude (thesis' simulation)
    friction: float = 0.2
    max_penetration_m: float = 0.0001
    noise: bool = True
    seed: int = 0
    slew: SlewLimits = field(default_factory=SlewLimits)
    period_s: float = 0.01

    def __post_init__(self) -> None:
        if not (self.force_n > 0 and math.isfinite(self.force_n)):
            raise ModelError(f"KinematicConfig.force_n: must be > 0, got {self.force_n!r}")
        if not (0 <= self.friction <= 2):
            raise ModelError(f"KinematicConfig.friction: expected 0..2, got {self.friction!r}")
        if not (0 < self.max_penetration_m < 0.005):
            raise ModelError(f"KinematicConfig.max_penetration_m: expected (0, 5 mm), got {self.max_penetration_m!r}")
        if not (0 < self.period_s <= 0.1 and math.isfinite(self.period_s)):
            raise ModelError(f"KinematicConfig.period_s: expected (0, 0.1] s, got {self.period_s!r}")


@dataclass(frozen=True)
class Contact:
    point_m: np.ndarray  # base frame
    normal: np.ndarray  # unit, pointing into the plate (the force direction on the plate)
    depth_m: float
    plate_box: str
    fixture_box: str


def _objects(boxes: tuple[Box, ...]) -> list[tuple[str, fcl.CollisionObject, np.ndarray]]:
    out = []
    for b in boxes:
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(*b.rpy_rad)
        T[:3, 3] = b.xyz_m
        out.append((b.name, fcl.CollisionObject(fcl.Box(*b.size_m)), T))
    return out


_EYE3, _EYE4 = np.eye(3), np.eye(4)
_EYE3.flags.writeable = _EYE4.flags.writeable = False


def _skew(w: "np.ndarray | tuple[float, float, float]") -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _log3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of ``R`` (the inverse of :func:`_exp3`).

    In plain floats, operation for operation what numpy did on the matrix's
    entries (the same IEEE results); near a half turn, numpy as before.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    c = max(-1.0, min(1.0, (r00 + r11 + r22 - 1.0) / 2.0))
    vx, vy, vz = r21 - r12, r02 - r20, r10 - r01
    angle = math.acos(c)
    if angle < 1e-6:
        return np.array((vx / 2.0, vy / 2.0, vz / 2.0))
    if angle > math.pi - 1e-4:  # near a half turn: from the symmetric part
        v = np.array((vx, vy, vz))
        B = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(B), 0.0, None))
        k = int(np.argmax(axis))
        axis = B[k] / axis[k]
        axis /= np.linalg.norm(axis)
        if np.dot(axis, v) < 0:
            axis = -axis
        return axis * angle
    k = angle / (2.0 * math.sin(angle))
    return np.array((vx * k, vy * k, vz * k))


def _exp3_many(w: np.ndarray) -> np.ndarray:
    """Rotation matrices (K, 3, 3) of rotation vectors ``w`` (K, 3) (Rodrigues)."""
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-12
    k = w / np.where(small, 1.0, theta)[:, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(theta)[:, None, None], (1.0 - np.cos(theta))[:, None, None]
    return np.eye(3)[None] + s * K + c * (K @ K)


def _exp3(w: tuple[float, float, float]) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues). The norm and the unit axis in plain floats (the
    norm of three as numpy's dot sums them, in order); the matrix sums and product numpy's."""
    wx, wy, wz = w
    theta = math.sqrt((wx * wx + wy * wy) + wz * wz)
    if theta < 1e-12:
        return np.eye(3)
    K = _skew((wx / theta, wy / theta, wz / theta))
    return _EYE3 + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


def _axis_map() -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with the 15 separating axes (rows) = (A @ R.flatten() + b).reshape(15, 3), for a rotation R.

    Rows 0-2: the fixed frame's axes e_k; 3-5: the rotated axes u_m (columns of
    R); 6-14: e_k x u_m (k-major).
    """
    A = np.zeros((15, 3, 3, 3))
    b = np.zeros((15, 3))
    b[np.arange(3), np.arange(3)] = 1.0
    for m in range(3):
        for c in range(3):
            A[3 + m, c, c, m] = 1.0
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    for k in range(3):
        for m in range(3):
            A[6 + 3 * k + m, :, :, m] += eps[:, k, :]  # (e_k x u)[c] = eps[c, k, j] R[j, m]
    return A.reshape(45, 9), b.reshape(45)


_AXES_A, _AXES_B = _axis_map()
_DEGENERATE = 1e3  # added to the overlap along an axis that does not exist (parallel edges): never the minimum


def _overlaps(R: np.ndarray, t: np.ndarray, centres: np.ndarray, halves: np.ndarray,
              fixture_centres: np.ndarray, fixture_halves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Overlaps (K, 15, P, F) along the 15 separating axes, and the unit axes (K, 15, 3)."""
    K = len(R)
    L = (R.reshape(K, 9) @ _AXES_A.T + _AXES_B).reshape(K, 15, 3)
    norm = np.sqrt(np.einsum("kad,kad->ka", L, L))
    degenerate = norm < 1e-9
    L /= np.where(degenerate, 1.0, norm)[..., None]
    rA = np.abs(L @ R) @ halves.T  # (K, 15, P)
    rB = np.abs(L) @ fixture_halves.T  # (K, 15, F)
    C = centres @ np.swapaxes(R, 1, 2) + t[:, None, :]  # (K, P, 3)
    pc = L @ np.swapaxes(C, 1, 2)  # (K, 15, P)
    pd = L @ fixture_centres.T  # (K, 15, F)
    overlap = (rA + _DEGENERATE * degenerate[..., None])[..., :, None] + rB[..., None, :]
    overlap -= np.abs(pd[..., None, :] - pc[..., :, None])
    return overlap, L


class _PairDepths:
    """:func:`box_depths` of one pose (P, F), with far fewer numpy calls: the hot path of every tick in contact.

    The same 15 axes, but each overlap is computed along the unnormalised axis
    and divided by its length at the end, and an axis that does not exist
    (parallel edges) is replaced by the fixed frame's x axis (which is already
    among the 15, so it cannot change the minimum). Agrees with
    :func:`box_depths` to rounding (about 1e-16 m); the simulator only ever
    compares these depths with thresholds and uses them as a lower bound of the
    distance, never as values that move the plate.
    """

    def __init__(self, centres: np.ndarray, halves: np.ndarray, fixture_centres: np.ndarray,
                 fixture_halves: np.ndarray) -> None:
        self.centres_T = np.ascontiguousarray(centres.T)  # (3, P)
        self.halves_T = np.ascontiguousarray(halves.T)
        self.fix_centres_T = np.ascontiguousarray(fixture_centres.T)  # (3, F)
        self.fix_halves_T = np.ascontiguousarray(fixture_halves.T)
        self.P, self.F = len(centres), len(fixture_centres)

    def __call__(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        L = (_AXES_A @ R.ravel() + _AXES_B).reshape(15, 3)  # unnormalised axes
        n2 = np.einsum("ad,ad->a", L, L)
        if n2.min() < 1e-18:  # parallel edges: no such axis; use e_x (row 0) in its place
            bad = n2 < 1e-18
            L[bad] = _AXES_B[:3]
            n2[bad] = 1.0
        M = L @ R  # the axes in the plate's frame
        pc = M @ self.centres_T + (L @ t)[:, None]  # (15, P): the plate boxes' centres along each axis
        ra = np.abs(M) @ self.halves_T  # (15, P)
        pd = L @ self.fix_centres_T  # (15, F)
        rb = np.abs(L) @ self.fix_halves_T
        overlap = ra[:, :, None] + rb[:, None, :]
        overlap -= np.abs(pd[:, None, :] - pc[:, :, None])
        overlap /= np.sqrt(n2)[:, None, None]
        return overlap.min(axis=0)


def _unit_axes(R: list[list[float]]) -> tuple[list[float], float]:
    """The 15 separating axes of :func:`_axis_map` for the rotation ``R`` (3 lists), each of unit length, flat
    (45 floats), and the length of the shortest edge-edge axis before it was normalised. An edge-edge axis that
    does not exist (parallel edges: squared length below 1e-18) is the fixed frame's x axis, as in
    :class:`_PairDepths`."""
    (a, b, c), (d, e, f), (g, h, i) = R
    out = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    cols = ((a, d, g), (b, e, h), (c, f, i))
    for ux, uy, uz in cols:
        n = math.sqrt((ux * ux + uy * uy) + uz * uz)
        out += (ux / n, uy / n, uz / n)
    shortest = math.inf
    for k in range(3):
        for ux, uy, uz in cols:
            x, y, z = ((0.0, -uz, uy), (uz, 0.0, -ux), (-uy, ux, 0.0))[k]  # e_k x u
            n2 = (x * x + y * y) + z * z
            if n2 < 1e-18:
                out += (1.0, 0.0, 0.0)
                shortest = 0.0
                continue
            n = math.sqrt(n2)
            shortest = min(shortest, n)
            out += (x / n, y / n, z / n)
    return out, shortest


class _FastPairDepths:
    """:class:`_PairDepths`' depths (P, F) of one pose in six numpy calls, with a bound [m] of how far they may be
    from its.

    Along each unit axis ``n`` the overlap of plate box ``p`` and fixture box
    ``f`` is ``S[n, p, f] - |D[n, p, f] - n . t|``: the radii ``S`` and the
    centres' separation ``D`` without the plate's translation ``t`` depend on
    its rotation alone, and are kept while it stays close to the rotation they
    were built for (a slide changes it by rounding only). A rotation that
    differs by ``delta`` (largest entry) moves a depth by at most
    ``delta * (4 + 4 / shortest) * lever``, with ``shortest`` the shortest
    edge-edge axis's length and ``lever`` the boxes' sizes and offsets plus
    ``|t|`` (1-norms, metres); past ``MAX_ERR_M`` they are rebuilt, and a
    rotation with an edge-edge axis shorter than ``MIN_AXIS`` is never kept.
    ``ROUNDING_M`` covers the two formulas' different roundings (about 1e-15 m).
    """

    MAX_ERR_M = 1e-9
    MIN_AXIS = 1e-6
    ROUNDING_M = 1e-12

    def __init__(self, centres: np.ndarray, halves: np.ndarray, fixture_centres: np.ndarray,
                 fixture_halves: np.ndarray) -> None:
        self.centres_T = np.ascontiguousarray(centres.T)  # (3, P), tool frame
        self.halves_T = np.ascontiguousarray(halves.T)
        self.fix_centres_T = np.ascontiguousarray(fixture_centres.T)  # (3, F), true receptacle frame
        self.fix_halves_T = np.ascontiguousarray(fixture_halves.T)
        self.lever_m = float(np.max(np.abs(halves).sum(axis=1) + 2.0 * np.abs(centres).sum(axis=1))
                             + np.max(np.abs(fixture_halves).sum(axis=1) + np.abs(fixture_centres).sum(axis=1)))
        self._R: tuple[float, ...] | None = None  # the rotation (9 entries) the kept S and D are for
        self._gain = math.inf  # 4 + 4 / shortest edge-edge axis of that rotation
        self._axes = np.zeros((15, 3))
        self._S = self._D = np.zeros((15, len(centres), len(fixture_centres)))

    def __call__(self, X: np.ndarray, Xl: list[list[float]]) -> tuple[np.ndarray, float]:
        """The depths (P, F) at the pose ``X`` (4x4 in the true receptacle frame; ``Xl``: its nested lists) and the
        bound [m] of their difference from :class:`_PairDepths`'."""
        (a, b, c, tx), (d, e, f, ty), (g, h, i, tz), _ = Xl
        err = math.inf
        if self._R is not None:
            a0, b0, c0, d0, e0, f0, g0, h0, i0 = self._R
            delta = max(abs(a - a0), abs(b - b0), abs(c - c0), abs(d - d0), abs(e - e0), abs(f - f0),
                        abs(g - g0), abs(h - h0), abs(i - i0))
            err = delta * self._gain * (self.lever_m + abs(tx) + abs(ty) + abs(tz))
        if not err <= self.MAX_ERR_M:
            self._build([row[:3] for row in Xl[:3]])
            err = 0.0
        sep = self._D - (self._axes @ X[:3, 3])[:, None, None]
        np.abs(sep, out=sep)
        np.subtract(self._S, sep, out=sep)
        return np.minimum.reduce(sep, axis=0), err + self.ROUNDING_M

    def _build(self, R: list[list[float]]) -> None:
        """The axes, radii ``S`` and separations ``D`` of rotation ``R`` (3 lists)."""
        flat, shortest = _unit_axes(R)
        L = np.array(flat).reshape(15, 3)
        M = L @ np.array(R)  # the axes in the plate's (the tool's) frame
        ra, rb = np.abs(M) @ self.halves_T, np.abs(L) @ self.fix_halves_T  # (15, P), (15, F)
        self._S = ra[:, :, None] + rb[:, None, :]
        self._D = (L @ self.fix_centres_T)[:, None, :] - (M @ self.centres_T)[:, :, None]
        self._axes = L
        self._R = tuple(R[0] + R[1] + R[2]) if shortest >= self.MIN_AXIS else None
        self._gain = 4.0 + 4.0 / shortest if shortest > 0.0 else math.inf


def box_depths(R: np.ndarray, t: np.ndarray, centres: np.ndarray, halves: np.ndarray,
               fixture_centres: np.ndarray, fixture_halves: np.ndarray) -> np.ndarray:
    """Separating-axis penetration depths of boxes sharing a rotation against axis-aligned boxes.

    ``R`` (K, 3, 3) and ``t`` (K, 3) are K poses of a body made of boxes with
    ``centres`` and ``halves`` (P, 3) in the body frame; the fixture boxes
    (F, 3) are axis-aligned in the frame the poses are given in. Returns the
    depth of every pair (K, P, F): positive when they overlap (the minimum
    overlap over the 15 axes, which for two boxes is the penetration depth),
    negative when apart (then a lower bound of minus the distance).
    """
    return _overlaps(R, t, centres, halves, fixture_centres, fixture_halves)[0].min(axis=1)


class KinematicSim:
    """The kinematic backend: implements :class:`autoinsert.robot.arm.CartesianArm`."""

    def __init__(self, config: KinematicConfig | None = None, start_pose: np.ndarray | None = None) -> None:
        self.config = config or KinematicConfig()
        rec = self.config.receptacle
        self.period_s = self.config.period_s
        self._rng = np.random.default_rng(self.config.seed)
        self._std = np.asarray(default_model().wrist_noise.stddev, dtype=float)
        self._std_l = self._std.tolist()
        self.true_receptacle_pose = rec.pose_in_base()
        self._R_inv = np.linalg.inv(self.true_receptacle_pose)
        self._plate_in_tool = rec.plate.plate_in_tool()
        self._plate_objs = _objects(rec.plate.boxes_in_plate())
        self._fixture_objs = _objects(rec.boxes_in_receptacle())
        for (_, obj, T) in self._fixture_objs:
            W = self.true_receptacle_pose @ T
            obj.setTransform(fcl.Transform(W[:3, :3], W[:3, 3]))
        if any(np.any(np.abs(T[:3, :3] - np.eye(3)) > 1e-12) for _, _, T in self._plate_objs + self._fixture_objs):
            raise ModelError("KinematicSim: the plate's and the fixture's boxes must be axis-aligned in their frames")
        # separating-axis data, in the true receptacle frame, of the plate expressed about the TOOL frame
        self._centres = np.array([T[:3, 3] for _, _, T in self._plate_objs]) + self._plate_in_tool[:3, 3]
        self._halves = np.array([np.asarray(b.size_m) / 2 for b in rec.plate.boxes_in_plate()])
        self._fix_centres = np.array([T[:3, 3] for _, _, T in self._fixture_objs])
        self._fix_halves = np.array([np.asarray(b.size_m) / 2 for b in rec.boxes_in_receptacle()])
        self._req = fcl.CollisionRequest(enable_contact=True, num_max_contacts=16)
        self._plate_tfs = [fcl.Transform() for _ in self._plate_objs]  # reused, one per plate box
        if start_pose is None:
            start_pose = hover_pose(rec.nominal())
        self._tool = np.asarray(start_pose, dtype=float).copy()
        self._set = self._tool.copy()
        self._goal = self._tool.copy()
        self._tick = 0
        self._last_motion = np.zeros(3)  # the plate's motion in the last tick [m], base frame (and as floats)
        self._last_motion_l = (0.0, 0.0, 0.0)
        V = np.array([np.asarray(b.xyz_m) + np.asarray(b.size_m) / 2 * [sx, sy, sz]
                      for b in rec.plate.boxes_in_plate() for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        self._r_max = float(np.max(np.linalg.norm(V + self._plate_in_tool[:3, 3], axis=1)))  # from the tool origin
        self._sat = _PairDepths(self._centres, self._halves, self._fix_centres, self._fix_halves)
        self._fast = _FastPairDepths(self._centres, self._halves, self._fix_centres, self._fix_halves)
        self._gap, self._gap_pose = 0.0, None  # _gap_pose: the pose of the last full evaluation, as nested lists
        self._cache_key: list | None = None  # the pose (nested lists) of the cached _pair_depths result
        self._cache_verdict: tuple[float, list[tuple[int, int]]] | None = None
        self._raw_contacts: list[tuple] = []  # fcl's (pos, normal, depth) and the boxes' names, at _contacts_key
        self._contact_objects: list[Contact] | None = None  # the same as Contact objects, made when asked for
        self._contacts_key: list | None = None  # the pose (nested lists) the contacts were found at
        self._contact_lists: tuple[list, list] = ([], [])  # their normals (into the plate) and points, as floats
        self.admittance = Admittance(self._plate_in_tool)
        self._displacement: np.ndarray | None = None  # the admittance's, while a compliance is active
        self._last_wrench = np.zeros(6)
        self._stopped = ""  # why the arm was stopped for good (a fault), or ""
        self._update_contacts()

    # ---------------------------------------------------------------- geometry
    def _in_receptacle(self, tools: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotations and origins (K, 3, 3), (K, 3) of tool poses (K, 4, 4) in the true receptacle frame."""
        X = self._R_inv @ tools
        return X[:, :3, :3], X[:, :3, 3]

    def _pair_depths(self, tool_pose: np.ndarray,
                     key: list | None = None) -> tuple[float, list[tuple[int, int]]] | None:
        """The separating-axis verdict at ``tool_pose`` (``key``: its nested lists): the deepest pair's depth [m]
        (negative: apart) and the overlapping pairs (plate box, fixture box), in the order ``np.nonzero`` gives.

        None when the plate cannot touch anything there: since the last full
        evaluation it has moved less than its clearance then (every plate point
        moves at most ``|dt| + angle * r_max``, and the separating-axis gap is a
        lower bound of the distance), so no pair can overlap. The last verdict
        is cached by pose. The depths come from :class:`_FastPairDepths`; when
        a depth is within its error bound of 0 (overlapping or not), or the
        deepest within it of ``max_penetration_m`` (the step's test), they come
        from :class:`_PairDepths`, so that every decision is the one it makes.
        """
        key = tool_pose.tolist() if key is None else key  # list equality is np.array_equal's (0.0 == -0.0)
        if key == self._cache_key:
            return self._cache_verdict
        if self._gap > 0.0:
            (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), _ = self._gap_pose
            (x0, x1, x2, x3), (y0, y1, y2, y3), (z0, z1, z2, z3), _ = key
            # the trace of (gap rotation)^T (rotation): cos of the angle turned since; the distance moved
            tr = a0 * x0 + a1 * x1 + a2 * x2 + b0 * y0 + b1 * y1 + b2 * y2 + c0 * z0 + c1 * z1 + c2 * z2
            c = max(-1.0, min(1.0, (tr - 1.0) / 2.0))
            dx, dy, dz = x3 - a3, y3 - b3, z3 - c3
            if math.sqrt(dx * dx + dy * dy + dz * dz) + math.acos(c) * self._r_max < self._gap:
                self._cache_key, self._cache_verdict = key, None  # the same verdict for the same pose
                return None
        X = self._R_inv @ tool_pose
        depths, err = self._fast(X, X.tolist())
        flat = depths.ravel().tolist()  # pair (i, j) at i * F + j: np.nonzero's order
        worst = max(flat)
        overlapping: list[tuple[int, int]] = []
        if worst > -err:  # touching, or too close to tell from the fast depths alone
            near = [v for v in flat if v > -err]
            if abs(worst - self.config.max_penetration_m) <= err or any(abs(v) <= err for v in near):
                exact = self._sat(X[:3, :3], X[:3, 3])
                worst = float(exact.max())
                I, J = np.nonzero(exact > 0)
                overlapping = list(zip(I.tolist(), J.tolist()))
            else:
                F = depths.shape[1]
                overlapping = [divmod(k, F) for k, v in enumerate(flat) if v > 0.0]
        self._gap, self._gap_pose = (-worst - err, key) if worst < -err else (0.0, None)
        verdict = (worst, overlapping)
        self._cache_key, self._cache_verdict = key, verdict
        return verdict

    def _depths(self, tools: np.ndarray) -> np.ndarray:
        """Deepest penetration (K,) of each of the tool poses (K, 4, 4); negative: clear of the fixture."""
        R, t = self._in_receptacle(tools)
        d = box_depths(R, t, self._centres, self._halves, self._fix_centres, self._fix_halves)
        return d.reshape(len(tools), -1).max(axis=1)

    def _depth(self, tool_pose: np.ndarray, key: list | None = None) -> float:
        """The deepest penetration [m] at ``tool_pose`` (negative: clear of the fixture); ``key``: its nested lists."""
        verdict = self._pair_depths(tool_pose, key)
        return -self._gap if verdict is None else verdict[0]

    def _normals(self, tool_pose: np.ndarray) -> list[np.ndarray]:
        """Contact normals (base frame, into the plate) of the overlapping pairs: their separating-axis directions."""
        R, t = self._in_receptacle(tool_pose[None])
        overlap, L = _overlaps(R, t, self._centres, self._halves, self._fix_centres, self._fix_halves)
        depth = overlap[0].min(axis=0)
        C = self._centres @ R[0].T + t[0]
        out = []
        for i, j in zip(*np.nonzero(depth > 0)):
            n = L[0, int(np.argmin(overlap[0, :, i, j]))].copy()
            if np.dot(C[i] - self._fix_centres[j], n) < 0:
                n = -n
            out.append(self.true_receptacle_pose[:3, :3] @ n)
        return out

    def _fcl_contacts(self, tool_pose: np.ndarray, verdict: tuple[float, list[tuple[int, int]]] | None) -> list[tuple]:
        """fcl's contacts of the overlapping pairs of ``verdict`` at ``tool_pose``: (point, normal from the plate box
        to the fixture box, depth, plate box, fixture box) each, fcl's own arrays."""
        if verdict is None or not verdict[1]:
            return []
        W_plate = tool_pose @ self._plate_in_tool
        out = []
        placed: dict[int, None] = {}
        req, collide, Result = self._req, fcl.collide, fcl.CollisionResult
        for i, j in verdict[1]:
            pname, pobj, T = self._plate_objs[i]
            fname, fobj, _ = self._fixture_objs[j]
            if i not in placed:
                W = W_plate @ T
                tf = self._plate_tfs[i]
                tf.setRotation(W[:3, :3])
                tf.setTranslation(W[:3, 3])
                pobj.setTransform(tf)
                placed[i] = None
            res = Result()
            if collide(pobj, fobj, req, res):
                for c in res.contacts:
                    out.append((c.pos, c.normal, c.penetration_depth, pname, fname))
        return out

    def contacts_at(self, tool_pose: np.ndarray) -> list[Contact]:
        """fcl contacts of the plate at ``tool_pose`` with the true fixture (separating-axis test first)."""
        T = np.asarray(tool_pose, dtype=float)
        return _as_contacts(self._fcl_contacts(T, self._pair_depths(T)))

    # ---------------------------------------------------------------- CartesianArm
    def start(self) -> ArmSample:
        return self._sample()

    def tool_pose(self) -> np.ndarray:
        return self._tool.copy()

    def command(self, target: np.ndarray) -> None:
        if self._stopped:
            return
        T = np.asarray(target, dtype=float)
        if T.shape != (4, 4) or not all(map(math.isfinite, T.ravel().tolist())):
            from autoinsert.robot.arm import TargetError

            raise TargetError("target pose must be a finite 4x4 matrix")
        self._goal = T.copy()

    def hold(self) -> None:
        self._set = self._tool.copy()
        self._goal = self._tool.copy()
        if self._displacement is not None:  # the goal is undisplaced: the plate stays where it is
            self._goal = self._tool @ np.linalg.inv(self._displacement)

    def comply(self, compliance: Compliance | None) -> None:
        """The same admittance as the position layer's (:mod:`autoinsert.robot.compliance`), on this simulator's
        contact wrench: it displaces the goal the plate is moved towards. None: stiff again, the goal where
        the displacement had put it."""
        if self._stopped:
            return
        if self._displacement is not None:
            self._goal = self._goal @ self._displacement
        self.admittance.set(compliance)
        self._displacement = None if compliance is None else np.eye(4)

    def at_goal(self) -> bool:
        return _max_abs_diff(self._set.tolist(), self._goal.tolist()) <= 1e-9

    def stop(self, reason: str) -> None:
        """Stop for good (a fault): the plate stays where it is, later commands and compliance are ignored."""
        self.comply(None)
        self.hold()
        self._stopped = reason

    def tick(self) -> ArmSample:
        dt = self.period_s
        lim = self.config.slew
        goal = self._goal
        if self._displacement is not None:
            self._displacement = self.admittance.step(self._last_wrench, dt)
            goal = goal @ self._displacement
        set_l = self._set.tolist()
        new_set, new_l = _slew(self._set, goal, lim.linear_m_s * dt, lim.angular_rad_s * dt, set_l)
        tool_l = self._tool.tolist()
        moved = (new_l[0][3], new_l[1][3], new_l[2][3]) != (set_l[0][3], set_l[1][3], set_l[2][3])
        self._set = new_set
        bx, by, bz = tool_l[0][3], tool_l[1][3], tool_l[2][3]
        if new_l == tool_l:
            self._tool = new_set.copy()
        else:
            self._tool = self._move_towards(self._tool, new_set, new_l)
            tool_l = new_l if self._tool is new_set else self._tool.tolist()
        if moved:
            self._last_motion_l = (tool_l[0][3] - bx, tool_l[1][3] - by, tool_l[2][3] - bz)
            self._last_motion = np.array(self._last_motion_l)
        else:
            self._last_motion_l = (0.0, 0.0, 0.0)
            self._last_motion = np.zeros(3)
        # the set-point never runs away from a blocked plate (position control would wind up)
        if tool_l != new_l and _max_abs_diff(tool_l, new_l) > 1e-9:
            self._set = self._tool.copy()
        self._tick += 1
        return self._sample(tool_l)

    # ---------------------------------------------------------------- motion
    def _move_towards(self, current: np.ndarray, target: np.ndarray, target_l: list | None = None) -> np.ndarray:
        """Where the plate gets when told to go from ``current`` to ``target`` without sinking in.

        The largest fraction of the whole step (translation and rotation) that
        does not penetrate is taken; the rest of the *translation* may then slide
        along the touched surfaces. A blocked rotation stays blocked: the plate
        is never pushed aside to make room for it. ``target_l``: the target's nested lists, if known.
        """
        tol = self.config.max_penetration_m
        if self._depth(target, target_l) <= tol:
            return target
        w = _log3(current[:3, :3].T @ target[:3, :3])
        turning = float(np.linalg.norm(w)) > 1e-12
        if self._raw_contacts and not turning:  # resting on something already: slide along it
            slide = _without_normal_motion(current, target, [c.normal for c in self._contact_list()])
            if self._depth(slide) <= tol:
                return slide
            target = slide  # the slide meets something new: go along it as far as that allows, below
        lo, hi = 0.0, 1.0
        for _ in range(2):  # two rounds of 16 fractions: the first blocked one and the last free one before it
            s = lo + (hi - lo) * _FRACTIONS
            ok = self._depths(_interp_many(current, target, w, s)) <= tol
            bad = np.nonzero(~ok)[0]
            first_bad = int(bad[0]) if bad.size else len(s)
            if first_bad < len(s):
                hi = float(s[first_bad])
            lo = float(s[first_bad - 1]) if first_bad > 0 else lo
        reached = _interp_many(current, target, w, np.array([lo]))[0]
        rest = reached.copy()
        rest[:3, 3] = target[:3, 3]  # the translation still to go, at the rotation reached
        normals = self._normals(_interp_many(current, target, w, np.array([hi]))[0])
        slide = _without_normal_motion(reached, rest, normals)
        return slide if self._depth(slide) <= tol else reached

    def _sample(self, tool_l: list | None = None) -> ArmSample:
        """This tick's sample at the plate's pose (``tool_l``: its nested lists, if known): the contacts' wrench
        plus the wrist's noise, ``wrench + N(0, 1) * std`` channel by channel in plain floats (numpy's ops)."""
        self._update_contacts(self._tool.tolist() if tool_l is None else tool_l)
        wrench = self._wrench_values(len(self._raw_contacts))
        if self.config.noise:
            z = self._rng.normal(0.0, 1.0, 6).tolist()
            wrench = [w + zk * sk for w, zk, sk in zip(wrench, z, self._std_l)]
        self._last_wrench = np.array(wrench)
        return ArmSample(self._tick * self.period_s, self._tick, self._tool.copy(), self._last_wrench, self._std.copy())

    def _update_contacts(self, key: list | None = None) -> None:
        """The contacts at the plate's pose (``key``: its nested lists), kept while it does not move."""
        key = self._tool.tolist() if key is None else key
        if key == self._contacts_key:
            return
        self._raw_contacts = self._fcl_contacts(self._tool, self._pair_depths(self._tool, key))
        self._contact_objects = None
        self._contacts_key = key
        if self._raw_contacts:
            normals = []
            for _, n, _, _, _ in self._raw_contacts:  # fcl's normal points into the fixture: the force's is minus it
                nx, ny, nz = n.tolist()
                normals.append((-nx, -ny, -nz))
            self._contact_lists = (normals, [c[0].tolist() for c in self._raw_contacts])

    def _contact_list(self) -> list[Contact]:
        """The contacts at the plate's pose, as :class:`Contact` objects (made on the first call for that pose)."""
        if self._contact_objects is None:
            self._contact_objects = _as_contacts(self._raw_contacts)
        return self._contact_objects

    def _contact_wrench(self, contacts: list[Contact]) -> np.ndarray:
        """Constant-magnitude normal force shared over the contacts, friction against the motion; tool frame.

        ``contacts``: the simulator's own contacts (:attr:`contacts`) at the plate's pose (only their number is read).
        """
        return np.array(self._wrench_values(len(contacts)))

    def _wrench_values(self, n: int) -> list[float]:
        """:meth:`_contact_wrench` of the ``n`` contacts at the plate's pose, as six floats."""
        if not n:
            return [0.0] * 6
        # In plain floats, operation for operation what the array version did (the same IEEE results): per-contact
        # normal force, friction along the sliding direction, the forces summed in order, and the products with the
        # tool's rotation (numpy multiplies a vector by a matrix in order, without fused multiply-adds); the product
        # of the normals with the motion and the sum of the moments stay numpy. The moments r x f were an F-ordered
        # array (fancy-indexed columns), whose sum over the contacts numpy does pairwise: so they are summed as one.
        per = self.config.force_n / n
        normals, points = self._contact_lists
        assert self._contacts_key is not None  # the pose the contacts are for: the plate's
        (r00, r01, r02, tx), (r10, r11, r12, ty), (r20, r21, r22, tz), _ = self._contacts_key
        mx, my, mz = self._last_motion_l
        sliding = mx != 0.0 or my != 0.0 or mz != 0.0  # numpy's any(): nan counts as moving
        if sliding:
            if n == 1:  # a (1, 3) by (3,) product: numpy's dot, summed in order
                (nx, ny, nz), = normals
                along = [(nx * mx + ny * my) + nz * mz]
            else:  # numpy's matrix-vector product fuses multiply-adds: left to it
                along = (np.array(normals) @ self._last_motion).tolist()
            mu_per = self.config.friction * per
        Fx = Fy = Fz = 0.0
        moments = []
        for k, ((nx, ny, nz), (px, py, pz)) in enumerate(zip(normals, points)):
            fx, fy, fz = per * nx, per * ny, per * nz
            if sliding:
                s = along[k]
                ux, uy, uz = mx - s * nx, my - s * ny, mz - s * nz
                un = math.sqrt((ux * ux + uz * uz) + uy * uy)  # numpy's einsum order for a row of three
                if un > 1e-9:
                    fx -= mu_per * ux / un
                    fy -= mu_per * uy / un
                    fz -= mu_per * uz / un
            rx, ry, rz = px - tx, py - ty, pz - tz
            if k == 0:
                Fx, Fy, Fz = fx, fy, fz
            else:
                Fx, Fy, Fz = Fx + fx, Fy + fy, Fz + fz
            moments.append((ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx))
        Mx, My, Mz = moments[0] if len(moments) == 1 else np.array(moments, order="F").sum(axis=0).tolist()
        return [(Fx * r00 + Fy * r10) + Fz * r20, (Fx * r01 + Fy * r11) + Fz * r21, (Fx * r02 + Fy * r12) + Fz * r22,
                (Mx * r00 + My * r10) + Mz * r20, (Mx * r01 + My * r11) + Mz * r21, (Mx * r02 + My * r12) + Mz * r22]

    # ---------------------------------------------------------------- truth
    def plate_pose_in_receptacle(self) -> np.ndarray:
        """True plate pose in the true receptacle frame (evaluation only)."""
        return self._R_inv @ self._tool @ self._plate_in_tool

    def seated(self) -> bool:
        return seat_check(self.plate_pose_in_receptacle(), self.config.receptacle).seated

    @property
    def contacts(self) -> list[Contact]:
        return list(self._contact_list())


def hover_pose(receptacle: ReceptacleGeometry, height_m: float = 0.06) -> np.ndarray:
    """The tool pose (base frame) with the plate level, centred ``height_m`` above its seated pose."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(receptacle.plate.tool_origin_in_plate()) + [0.0, 0.0, height_m]
    return receptacle.pose_in_base() @ T


def _slew(current: np.ndarray, goal: np.ndarray, max_linear_m: float, max_angle_rad: float,
          c: list | None = None) -> tuple[np.ndarray, list]:
    """``robot.cartesian.slew_step`` (the same maths, without pinocchio objects): the next set-point and its nested
    lists (``c``: the current one's, if known).

    The translation in plain floats (numpy's dot of three sums in order: the
    same IEEE results); the rotation products stay numpy's (they fuse
    multiply-adds), and the test "within one step" is first made on a plain
    trace, numpy's deciding when the two are within 1e-12 of the limit.
    """
    c = current.tolist() if c is None else c
    g = goal.tolist()
    dx, dy, dz = g[0][3] - c[0][3], g[1][3] - c[1][3], g[2][3] - c[2][3]
    dist = math.sqrt((dx * dx + dy * dy) + dz * dz)
    cos_max = math.cos(max_angle_rad)
    if dist <= max_linear_m and _turn_within(current, goal, c, g, cos_max):  # within one step: there already
        return goal.copy(), g
    w = _log3(current[:3, :3].T @ goal[:3, :3])
    wx, wy, wz = w.tolist()
    ang = math.sqrt((wx * wx + wy * wy) + wz * wz)
    frac = 1.0
    if dist > max_linear_m:
        frac = min(frac, max_linear_m / dist)
    if ang > max_angle_rad:
        frac = min(frac, max_angle_rad / ang)
    out = _EYE4.copy()
    out[:3, 3] = (c[0][3] + frac * dx, c[1][3] + frac * dy, c[2][3] + frac * dz)
    out[:3, :3] = current[:3, :3] @ _exp3((frac * wx, frac * wy, frac * wz))
    return out, out.tolist()


def _turn_within(current: np.ndarray, goal: np.ndarray, c: list, g: list, cos_max: float) -> bool:
    """Is the rotation from ``current`` to ``goal`` (``c``, ``g``: their nested lists) at most the angle whose cosine
    is ``cos_max``? The trace of ``Rc^T Rg`` in plain floats; within 1e-12 of the limit (they differ by about
    1e-15), numpy's product decides, as :func:`_slew` always did."""
    d0 = (c[0][0] * g[0][0] + c[1][0] * g[1][0]) + c[2][0] * g[2][0]
    d1 = (c[0][1] * g[0][1] + c[1][1] * g[1][1]) + c[2][1] * g[2][1]
    d2 = (c[0][2] * g[0][2] + c[1][2] * g[1][2]) + c[2][2] * g[2][2]
    cos = (d0 + d1 + d2 - 1.0) / 2.0
    if abs(cos - cos_max) > 1e-12:
        return cos >= cos_max
    Rrel = current[:3, :3].T @ goal[:3, :3]
    return bool((Rrel[0, 0] + Rrel[1, 1] + Rrel[2, 2] - 1.0) / 2.0 >= cos_max)


def _max_abs_diff(a: list, b: list) -> float:
    """The largest absolute difference between two poses' entries (nested lists)."""
    return max(map(abs, map(operator.sub, itertools.chain.from_iterable(a), itertools.chain.from_iterable(b))))


def _as_contacts(raw: list[tuple]) -> list[Contact]:
    """:class:`Contact` objects of :meth:`KinematicSim._fcl_contacts`' tuples (the normal turned into the plate)."""
    return [Contact(np.asarray(pos), -np.asarray(normal), float(depth), pname, fname)
            for pos, normal, depth, pname, fname in raw]


def _without_normal_motion(current: np.ndarray, target: np.ndarray, normals: list[np.ndarray]) -> np.ndarray:
    """``target`` with the translation into any of the contact ``normals`` removed (rotation kept)."""
    rest = target[:3, 3] - current[:3, 3]
    for n in normals:
        into = float(np.dot(rest, n))
        if into < 0:
            rest = rest - into * n
    out = target.copy()
    out[:3, 3] = current[:3, 3] + rest
    return out


def _interp_many(a: np.ndarray, b: np.ndarray, w: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The poses (K, 4, 4) fractions ``s`` (K,) of the way from ``a`` to ``b``; ``w`` = log3(Ra^T Rb)."""
    out = np.zeros((len(s), 4, 4))
    out[:, 3, 3] = 1.0
    out[:, :3, 3] = a[:3, 3] + s[:, None] * (b[:3, 3] - a[:3, 3])
    out[:, :3, :3] = a[:3, :3] @ _exp3_many(s[:, None] * w[None, :])
    return out


__all__ += ["hover_pose"]


@contextmanager
def open_world(receptacle: ReceptacleGeometry, *, seed: int = 0, fault: object = None) -> Iterator[World]:
    """The kinematic backend's world (registered as ``kinematic``): the simulator around the true ``receptacle``,
    judged and observed by its own truth; ``fault``: an :class:`autoinsert.faults.FaultSpec` to inject."""
    ksim = KinematicSim(KinematicConfig(receptacle=receptacle, seed=seed))
    judge = lambda: seat_check(ksim.plate_pose_in_receptacle(), receptacle)  # noqa: E731
    if fault is None:
        yield World(ksim, judge, ksim.plate_pose_in_receptacle)
        return
    from .faults import FaultyKinematic

    arm = FaultyKinematic(ksim, fault)  # type: ignore[arg-type]
    yield World(arm, judge, ksim.plate_pose_in_receptacle, probe=arm.probe)


__all__ += ["open_world"]
