"""The contact-estimation benchmark on the pybullet testbed (``autoinsert bench contact``).

How each case is made (the *synthetic-wrench path*, documented in docs/benchmarks.md):

1. **Geometry (pybullet).** The plate's and the receptacle's box primitives
   are loaded into a pybullet collision world as the testbed builds them
   (``sims.testbed.static_boxes``; receptacle rails set to 5 mm clearance). A
   plate pose is sampled and driven (translation or rotation, bisection) until
   it touches with 0.1 mm of penetration; ``getClosestPoints`` gives the true
   contact points and normals. A case is *multi* when its contact points
   spread more than 5 mm, else *single*. Tilts and yaws are at least 1.5 deg
   where a single contact is wanted, and exactly zero in the flush family, so
   that no case is "almost flush" (within a degree: neither one rigid point
   nor a line). Families: generic drops onto the receptacle (corner or edge
   on a rail top, a rail edge or the floor), side contacts inside the opening,
   a 40 mm probe cube pressing a vertex into chosen faces and edges (tube
   underside, plate top and sides, handle), flush contacts (level drops onto
   the rails, single-axis tilts onto an edge, square pushes against a rail), a
   pivot about a first contact to a second one (two-point), and yawing between
   the side rails (jam).
2. **Forces.** Each contact point gets a normal force along pybullet's normal
   and a friction force inside the mu = 0.2 cone; the total magnitude is
   scaled to the swept value (20 to 300 N).
3. **Sensor path (the testbed's own).** The true arm (hidden errors) is placed
   by IK so that the plate has that pose; ``PybulletTestbed.place`` gives the
   resolver angles and the noisy bridge volts of the payload's weight
   (Table-2 noise and bias, the hidden coupled calibration); the contact
   wrench at the *true* sensor frame is added through the testbed's bridge
   model (``sims.sensors.WristBridgeModel``, its linear part). The free-space
   reference is read the same way 60 mm above, within 1 deg of the contact
   orientation (the approach).
4. **Estimate (what the controller knows).** The bridge readings are averaged
   (1 to 200), calibrated with the hung-mass calibration identified on the
   testbed (:mod:`autoinsert.perception.wrist_experiment`), gravity-compensated
   with the identified payload and the free-space reference, and handed to
   :class:`~autoinsert.perception.contact.ContactEstimator` with the plate and
   receptacle geometry and the believed plate pose: by default the project's
   GEC position (fitted to a simulated theodolite log) with the nominal
   orientation's tilt corrected by the measured gravity (the rotation about
   the vertical stays about 2.5 deg off); ``belief="nominal"``: the nominal
   kinematics alone (about 35 mm and 3 deg off on this arm).
5. **Score against truth.** Point error in the plate frame; the face is
   correct when the true point lies within 1 mm of the estimated face's flat
   surface (coplanar faces that touch count as one: the plate's side is the
   plate's and the tube's outer face); the multi-contact flag.

Nothing of the estimate reads the simulator's truth or hidden sensor model;
truth only places the arm, builds the wrench and scores the answer.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Iterable, Sequence

import numpy as np

__all__ = ["BenchConfig", "ContactCase", "make_cases", "run_benchmark", "default_gec", "FORCES_N", "WINDOWS"]

FORCES_N = (20.0, 50.0, 100.0, 200.0, 300.0)
WINDOWS = (1, 10, 50, 100, 200)
REFERENCE = (100.0, 100)
PROBE_SIZE_M = 0.04
PENETRATION_M = 1e-4
MULTI_SPREAD_M = 0.005


@dataclass(frozen=True)
class BenchConfig:
    """What to sweep and how many cases of each family."""

    forces_n: tuple[float, ...] = FORCES_N
    windows: tuple[int, ...] = WINDOWS
    n_drop: int = 40
    n_side: int = 16
    n_probe: int = 48
    n_flush: int = 30
    n_pivot: int = 20
    n_jam: int = 10
    seed: int = 0
    reference_readings: int = 200
    friction: float = 0.2
    clearance_m: float = 0.005  # receptacle clearance (adjustable rails): room for 1.5-5 deg tilts inside
    belief: str = "gec"  # believed plate pose: "gec" (GEC position, tilt from gravity) or "nominal" kinematics

    def pose_std(self) -> tuple[float, float, float, float]:
        """(horizontal [m], vertical [m], about the vertical [rad], tilt [rad]) uncertainty of the believed pose given to the estimator."""
        return (0.015, 0.004, 0.045, 0.004) if self.belief == "gec" else (0.04, 0.04, 0.05, 0.05)

    @classmethod
    def quick(cls) -> "BenchConfig":
        return cls(forces_n=(20.0, 100.0, 300.0), windows=(1, 100), n_drop=12, n_side=6, n_probe=12, n_flush=10,
                   n_pivot=6, n_jam=4)

    def __post_init__(self) -> None:
        for f in self.forces_n:
            if not (20.0 <= f <= 1000.0):
                raise ValueError(f"BenchConfig.forces_n: {f!r} N is outside 20..1000 N")
        for w in self.windows:
            if not (isinstance(w, int) and 1 <= w <= 200):
                raise ValueError(f"BenchConfig.windows: {w!r} is not a whole number of readings in 1..200")
        if self.belief not in ("gec", "nominal"):
            raise ValueError(f"BenchConfig.belief: expected 'gec' or 'nominal', got {self.belief!r}")


@dataclass(frozen=True)
class ContactCase:
    """One true contact situation: plate pose in R, the probe (if any), true contact points and normals (R)."""

    family: str
    location: str
    plate_in_receptacle: np.ndarray
    probe_in_receptacle: np.ndarray | None
    points_r: np.ndarray  # (k, 3) on the plate
    normals_r: np.ndarray  # (k, 3) direction of the force on the plate (frictionless)
    multi: bool


# --------------------------------------------------------------------------- geometry world
class _World:
    """A pybullet collision world with the receptacle, the plate and a probe cube (poses in R)."""

    def __init__(self, receptacle: Any) -> None:
        import pybullet as pb

        from autoinsert.robot.urdf import Box
        from .testbed import static_boxes

        self.pb = pb
        self.rec = receptacle
        self.c = pb.connect(pb.DIRECT)
        self.fixture = static_boxes(self.c, receptacle.boxes_in_receptacle(), np.eye(4))
        self.plate = static_boxes(self.c, receptacle.plate.boxes_in_plate(), np.eye(4))
        self.probe = static_boxes(self.c, (Box("probe", (PROBE_SIZE_M,) * 3, (0.0, 0.0, 0.0)),), np.eye(4))
        self.set_probe(None)

    def close(self) -> None:
        self.pb.disconnect(self.c)

    def _pose(self, body: int, T: np.ndarray) -> None:
        import pinocchio as pin

        q = pin.Quaternion(T[:3, :3])
        self.pb.resetBasePositionAndOrientation(body, T[:3, 3].tolist(), [q.x, q.y, q.z, q.w], physicsClientId=self.c)

    def set_plate(self, T: np.ndarray) -> None:
        self._pose(self.plate, T)

    def set_probe(self, T: np.ndarray | None) -> None:
        if T is None:
            T = np.eye(4)
            T[:3, 3] = (0.0, 0.0, 50.0)
        self._pose(self.probe, T)

    def closest(self, reach: float = 0.2) -> list[tuple[np.ndarray, np.ndarray, float, int]]:
        out = []
        for body in (self.fixture, self.probe):
            for p in self.pb.getClosestPoints(self.plate, body, reach, physicsClientId=self.c):
                out.append((np.asarray(p[5]), np.asarray(p[7]), float(p[8]), body))
        return out

    def min_distance(self, reach: float = 0.2) -> float:
        pts = self.closest(reach)
        return min((p[2] for p in pts), default=reach)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    import pinocchio as pin

    a = np.asarray(axis, dtype=float)
    return pin.exp3(a / np.linalg.norm(a) * angle)


def _pose(R: np.ndarray, p: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    from autoinsert.robot.ik import rpy_matrix

    return np.asarray(rpy_matrix(r, p, y))


def _bisect(world: _World, pose_at: Any, lo: float, hi: float, target: float = -PENETRATION_M) -> float | None:
    """Parameter in [lo, hi] where the minimal distance crosses ``target`` (distance decreasing in s)."""
    world.set_plate(pose_at(lo))
    if world.min_distance() <= 0:
        return None
    world.set_plate(pose_at(hi))
    if world.min_distance() > target:
        return None
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        world.set_plate(pose_at(mid))
        if world.min_distance() > target:
            lo = mid
        else:
            hi = mid
    return hi


def _contacts(world: _World, T: np.ndarray, family: str, probe: np.ndarray | None) -> ContactCase | None:
    world.set_plate(T)
    pts = [p for p in world.closest(0.01) if p[2] <= 0.0]
    if not pts:
        return None
    P = np.array([p[0] for p in pts])
    N = np.array([p[1] for p in pts])
    spread = float(np.max(np.linalg.norm(P[:, None] - P[None], axis=2)))
    multi = spread > MULTI_SPREAD_M
    if not multi:  # one contact: keep the deepest point
        k = int(np.argmin([p[2] for p in pts]))
        P, N = P[k:k + 1], N[k:k + 1]
    loc = _location(world.rec.plate, np.linalg.inv(T), P, multi)
    return ContactCase(family, loc, T, probe, P, N / np.linalg.norm(N, axis=1, keepdims=True), multi)


def _location(plate: Any, T_PR: np.ndarray, points_r: np.ndarray, multi: bool) -> str:
    """A label for where the (first) contact is on the plate: corner, edge, tube underside, handle, face."""
    if multi:
        return "multi"
    from autoinsert.perception.contact import boxes_in_frame

    p = T_PR[:3, :3] @ points_r[0] + T_PR[:3, 3]
    boxes = boxes_in_frame(plate.boxes_in_plate())
    for b in boxes:
        if b.distance(p) > 2e-4:
            continue
        o = b.local(p)
        on = [i for i in range(3) if abs(abs(o[i]) - b.half[i]) < 1e-3]
        if b.name == "handle":
            return "handle"
        if len(on) >= 3:
            return "corner"
        if len(on) == 2:
            return "edge"
        if b.name.startswith("tube") and on == [2] and o[2] < 0:
            return "tube underside"
        return "face"
    return "face"


def make_cases(cfg: BenchConfig, receptacle: Any) -> list[ContactCase]:
    """Sample the contact situations of every family (seeded)."""
    rng = np.random.default_rng(cfg.seed)
    world = _World(receptacle)
    plate = receptacle.plate
    cases: list[ContactCase] = []
    try:
        def add(case: ContactCase | None, want_multi: bool | None) -> bool:
            if case is None or (want_multi is not None and case.multi != want_multi):
                return False
            cases.append(case)
            return True

        def signed(lo: float, hi: float) -> float:
            return float(rng.uniform(lo, hi) * rng.choice([-1.0, 1.0]))

        # generic drops: tilted in two axes -> a corner touches a rail top or the floor
        n = 0
        for _ in range(20 * cfg.n_drop):
            if n >= cfg.n_drop:
                break
            R = _rpy(signed(1.5, 5.0) * math.pi / 180, signed(1.5, 5.0) * math.pi / 180, signed(0.0, 3.0) * math.pi / 180)
            xy = rng.uniform(-0.015, 0.015, 2)
            z = _bisect(world, lambda s: _pose(R, (xy[0], xy[1], -s)), -0.12, 0.03)
            if z is not None:
                n += add(_contacts(world, _pose(R, (xy[0], xy[1], -z)), "drop", None), False)
        # side contacts inside the opening: the corner's vertical edge inclined >= 1.5 deg towards the rail
        n = 0
        corners = np.array([[sx * plate.width_m / 2, sy * plate.length_m / 2, z] for sx in (-1, 1) for sy in (-1, 1)
                            for z in (0.0, plate.top_z_m)])
        for _ in range(20 * cfg.n_side):
            if n >= cfg.n_side:
                break
            axis = int(rng.integers(2))
            lean = signed(1.5, 3.0) * math.pi / 180
            other = signed(0.0, 0.3) * math.pi / 180
            yaw = signed(0.05, 0.25) * math.pi / 180
            R = _rpy(other, lean, yaw) if axis == 0 else _rpy(lean, other, yaw)
            direction = np.zeros(3)
            direction[axis] = rng.choice([-1.0, 1.0])
            z0 = -float(np.min((corners @ R.T)[:, 2])) + float(rng.uniform(0.001, 0.005))
            s = _bisect(world, lambda s: _pose(R, direction * s + (0, 0, z0)), 0.0, 0.02)
            if s is not None:
                n += add(_contacts(world, _pose(R, direction * s + (0, 0, z0)), "side", None), False)
        # probe cube pressing a vertex into a chosen face or edge of the hovering plate
        cases.extend(_probe_cases(world, plate, cfg.n_probe, rng))
        # flush: level drops onto the rails, single-axis tilts onto an edge, side pushes with no yaw
        n = 0
        for k in range(20 * cfg.n_flush):
            if n >= cfg.n_flush:
                break
            mode = k % 3
            if mode == 0:
                R = np.eye(3)
                xy = np.zeros(2)
                xy[int(rng.integers(2))] = signed(0.004, 0.020)
                z = _bisect(world, lambda s: _pose(R, (xy[0], xy[1], -s)), -0.12, 0.03)
                T = None if z is None else _pose(R, (xy[0], xy[1], -z))
            elif mode == 1:
                axis = int(rng.integers(2))
                rp = [0.0, 0.0]
                rp[axis] = signed(1.5, 5.0) * math.pi / 180
                R = _rpy(rp[0], rp[1], 0.0)
                xy = rng.uniform(-0.012, 0.012, 2)
                z = _bisect(world, lambda s: _pose(R, (xy[0], xy[1], -s)), -0.12, 0.03)
                T = None if z is None else _pose(R, (xy[0], xy[1], -z))
            else:
                R = np.eye(3)
                direction = np.zeros(3)
                direction[int(rng.integers(2))] = rng.choice([-1.0, 1.0])
                z0 = float(rng.uniform(0.004, 0.015))
                s = _bisect(world, lambda s: _pose(R, direction * s + (0, 0, z0)), 0.0, 0.01)
                T = None if s is None else _pose(R, direction * s + (0, 0, z0))
            if T is not None:
                n += add(_contacts(world, T, "flush", None), True)
        # pivot: from a corner on a rail top, rotate about the contact until a second contact
        n = 0
        for _ in range(40 * cfg.n_pivot):
            if n >= cfg.n_pivot:
                break
            R = _rpy(signed(1.5, 5.0) * math.pi / 180, signed(1.5, 5.0) * math.pi / 180, signed(0.0, 3.0) * math.pi / 180)
            xy = rng.uniform(-0.015, 0.015, 2)
            z = _bisect(world, lambda s: _pose(R, (xy[0], xy[1], -s)), -0.12, 0.03)
            if z is None:
                continue
            T0 = _pose(R, (xy[0], xy[1], -z))
            first = _contacts(world, T0, "pivot", None)
            if first is None or first.multi:
                continue
            c = first.points_r[0]
            axis = np.cross([0.0, 0.0, 1.0], c - T0[:3, 3])
            axis = axis / np.linalg.norm(axis) * rng.choice([-1.0, 1.0])

            def pivoted(a: float, T0: np.ndarray = T0, c: np.ndarray = c, axis: np.ndarray = axis) -> np.ndarray:
                Rr = _rot(axis, a)
                return _pose(Rr @ T0[:3, :3], Rr @ (T0[:3, 3] - c) + c)

            a = _bisect_second(world, pivoted, 0.0, 0.12, c)
            if a is not None:
                n += add(_contacts(world, pivoted(a), "pivot", None), True)
        # jam: centred inside the opening, yawed until two diagonal corners touch opposite rails
        n = 0
        for _ in range(20 * cfg.n_jam):
            if n >= cfg.n_jam:
                break
            z0 = float(rng.uniform(0.004, 0.015))
            sgn = rng.choice([-1.0, 1.0])
            off = rng.uniform(-1e-5, 1e-5, 2)
            a = _bisect(world, lambda s: _pose(_rpy(0, 0, sgn * s), (off[0], off[1], z0)), 0.0, 0.02)
            if a is not None:
                T = _pose(_rpy(0, 0, sgn * a), (off[0], off[1], z0))
                n += add(_contacts(world, T, "jam", None), True)
    finally:
        world.close()
    return cases


def _bisect_second(world: _World, pose_at: Any, lo: float, hi: float, pivot: np.ndarray) -> float | None:
    """Smallest parameter in [lo, hi] where a contact away from ``pivot`` (R) reaches the penetration depth."""
    def second(s: float) -> float:
        world.set_plate(pose_at(s))
        d = [p[2] for p in world.closest(0.2) if np.linalg.norm(p[0] - pivot) > MULTI_SPREAD_M]
        return min(d, default=0.2)

    if second(lo) <= 0:
        return None
    step = (hi - lo) / 60
    s = lo
    while s < hi and second(s + step) > -PENETRATION_M:
        s += step
    if s >= hi:
        return None
    a, b = s, s + step
    for _ in range(40):
        m = 0.5 * (a + b)
        if second(m) > -PENETRATION_M:
            a = m
        else:
            b = m
    return b


def _bisect_probe(world: _World, probe_at: Any, lo: float, hi: float) -> float | None:
    """Probe advance where its distance to the plate reaches the penetration depth."""
    def dist(s: float) -> float:
        world.set_probe(probe_at(s))
        pts = [p[2] for p in world.closest(0.05) if p[3] == world.probe]
        return min(pts, default=0.05)

    if dist(lo) <= 0 or dist(hi) > -PENETRATION_M:
        return None
    for _ in range(40):
        m = 0.5 * (lo + hi)
        if dist(m) > -PENETRATION_M:
            lo = m
        else:
            hi = m
    return hi


def _probe_cases(world: _World, plate: Any, n: int, rng: np.random.Generator) -> list[ContactCase]:
    """A probe cube's vertex pressed into sampled points of chosen faces (and edges) of a hovering plate."""
    from autoinsert.perception.contact import boxes_in_frame

    boxes = {b.name: b for b in boxes_in_frame(plate.boxes_in_plate())}
    targets = [  # (box, axis, sign, second (axis, sign) for an edge or None, label)
        ("tube_xpos", 2, -1, None), ("tube_xneg", 2, -1, None), ("tube_ypos", 2, -1, None), ("tube_yneg", 2, -1, None),
        ("plate", 2, 1, None), ("plate", 2, -1, None), ("handle", 2, 1, None), ("handle", 0, 1, None),
        ("handle", 1, -1, None), ("plate", 0, 1, None), ("plate", 1, -1, None),
        ("plate", 2, 1, (0, -1)), ("plate", 2, 1, (1, 1)), ("handle", 2, 1, (0, -1)), ("tube_xpos", 2, -1, (0, 1)),
    ]
    out: list[ContactCase] = []
    tries = 0
    while len(out) < n and tries < 40 * n:
        tries += 1
        name, axis, sign, edge = targets[len(out) % len(targets)]
        b = boxes[name]
        o = np.zeros(3)
        for j in range(3):
            o[j] = rng.uniform(-b.half[j] * 0.9, b.half[j] * 0.9)
        o[axis] = sign * b.half[axis]
        nrm = np.zeros(3)
        nrm[axis] = sign
        if edge is not None:
            o[edge[0]] = edge[1] * b.half[edge[0]]
            e2 = np.zeros(3)
            e2[edge[0]] = edge[1]
            beta = rng.uniform(0.25, 0.75) * math.pi / 2
            nrm = math.cos(beta) * nrm + math.sin(beta) * e2
        p_plate = b.world(o)
        n_plate = b.rotation @ nrm
        # hover pose of the plate above the receptacle, slightly tilted
        T = _pose(_rpy(*(rng.uniform(-0.03, 0.03, 3))), (rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.15))
        p = T[:3, :3] @ p_plate + T[:3, 3]
        nr = T[:3, :3] @ n_plate
        # the cube's body diagonal along the outward normal, its vertex at the point, random spin about it
        diag = np.ones(3) / math.sqrt(3)
        v = np.cross(diag, nr)
        ang = math.acos(float(np.clip(diag @ nr, -1, 1)))
        Rp = (_rot(v, ang) if np.linalg.norm(v) > 1e-9 else np.eye(3)) @ _rot(diag, rng.uniform(0, 2 * math.pi))
        world.set_plate(T)
        reach = PROBE_SIZE_M / 2 * math.sqrt(3)

        def probe_at(s: float, Rp: np.ndarray = Rp, p: np.ndarray = p, nr: np.ndarray = nr) -> np.ndarray:
            return _pose(Rp, p + nr * (reach - s))

        s = _bisect_probe(world, probe_at, -0.01, 0.01)
        if s is None:
            continue
        P = probe_at(s)
        world.set_probe(P)
        case = _contacts(world, T, "probe", P)
        world.set_probe(None)
        if case is None or case.multi:
            continue
        if any(np.linalg.norm(case.points_r[0] - p) > 2e-3 for _ in [0]):
            continue
        out.append(replace(case, location=case.location if edge is None else "edge"))
    return out


# --------------------------------------------------------------------------- sensor path and estimate
class _Rig:
    """The testbed, the true kinematics (for placing the arm only), the estimator side."""

    def __init__(self, receptacle: Any, calibration: Any, seed: int, gec: Any | None = None) -> None:
        from autoinsert.robot.kinematics import Kinematics
        from autoinsert.robot.model import default_model
        from .sensors import WristBridgeModel
        from .testbed import PybulletTestbed, TestbedConfig, payload_for
        from .true_arm import true_model

        from autoinsert.perception.contact import ContactEstimator, plate_in_sensor
        from autoinsert.perception.wrist import GravityCompensator

        model = default_model()
        cfg = TestbedConfig(model=model, receptacle=None, payload="plate", seed=seed)
        self.tb = PybulletTestbed(cfg)
        self.tb.configure()
        self.rec = receptacle
        self.true_kin = Kinematics(true_model(model, cfg.errors), payload_for("plate", model))  # truth: placing, scoring
        self.bridges = WristBridgeModel.make(model.wrist_noise.mean, model.wrist_noise.stddev, cfg.wrist_seed)
        self.kin = Kinematics(model)  # nominal: what the controller has
        self.cal = calibration
        payload = calibration.payload
        self.gravity = GravityCompensator.for_model(payload, model)
        self.T_SP = plate_in_sensor(receptacle.plate, model)
        self.T_BR = receptacle.pose_in_base()
        self.seed_q = np.array([0.0, -0.6, 2.0, -1.35, 0.0, 0.0])
        self.estimator_cls = ContactEstimator
        self.gec = gec

    def close(self) -> None:
        self.tb.shutdown()

    def q_for(self, T_RP: np.ndarray) -> np.ndarray:
        from autoinsert.robot.ik import solve_ik

        tool = self.T_BR @ T_RP @ np.linalg.inv(self.rec.plate.plate_in_tool())
        q = solve_ik(self.true_kin, tool, self.seed_q).q_rad
        self.seed_q = q
        return q

    def contact_wrench_true_sensor(self, q_true: np.ndarray, points_b: np.ndarray, forces_b: np.ndarray) -> np.ndarray:
        s = self.true_kin.frame_pose(q_true, "wrist_sensor")
        F = forces_b.sum(axis=0)
        M = np.cross(points_b - s.position_m, forces_b).sum(axis=0)
        return np.concatenate([s.rotation.T @ F, s.rotation.T @ M])

    def readings(self, q_true: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        states = [self.tb.place(q_true) for _ in range(n)]
        return np.array([s.wrist_bridges_v for s in states]), states[-1].q_rad

    def believed_plate_in_receptacle(self, q_meas: np.ndarray) -> np.ndarray:
        """Where the controller believes the plate is: nominal kinematics, or GEC position + tilt from gravity."""
        from autoinsert.perception.contact import believed_plate_pose

        p = self.kin.frame_pose(q_meas, "tool")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = p.rotation, p.position_m
        plate_in_tool = self.rec.plate.plate_in_tool()
        if self.gec is None:
            return believed_plate_pose(T, plate_in_tool, self.T_BR)
        return believed_plate_pose(
            T, plate_in_tool, self.T_BR,
            tool_position=self.gec.predict_position(q_meas, "plate"),
            sensor_rotation=self.kin.frame_pose(q_meas, "wrist_sensor").rotation,
            corrected_sensor_rotation=self.gravity.tilt_corrected_rotation(q_meas),
        )


def default_gec(seed: int = 0) -> Any:
    """The project's GEC model (order 2) fitted to a simulated 400-pose theodolite log of the testbed arm."""
    from autoinsert.robot.gec import fit_gec
    from .theodolite import sample_configurations, theodolite_log

    rng = np.random.default_rng(2024 + seed)
    q = sample_configurations(400, rng)
    payloads = [("empty", "plate", "heavy")[i % 3] for i in range(400)]
    log = theodolite_log(q, payloads, seed=2024 + seed)
    return fit_gec(log.subset(np.arange(350)), 2, holdout=log.subset(np.arange(350, 400)))


def _forces(case: ContactCase, total_n: float, mu: float, rng: np.random.Generator) -> np.ndarray:
    """Contact forces (R axes) at the case's points: normal + friction inside the cone, sum of norms = total."""
    k = len(case.points_r)
    w = rng.dirichlet(np.full(k, 1.5)) if k > 1 else np.ones(1)
    slide = rng.normal(size=3)
    mu_s = rng.uniform(0.0, 0.95 * mu)
    out = []
    for wi, n in zip(w, case.normals_r):
        t = slide - (slide @ n) * n
        t = t / np.linalg.norm(t) if np.linalg.norm(t) > 1e-9 else np.zeros(3)
        if k == 1:
            t2 = rng.normal(size=3)
            t2 -= (t2 @ n) * n
            t = t2 / np.linalg.norm(t2)
        out.append(wi * (n + mu_s * t))
    f = np.array(out)
    return f * (total_n / np.sum(np.linalg.norm(f, axis=1)))


def _face_distance(plate_boxes: Any, face: str, p: np.ndarray) -> float:
    """Distance from ``p`` (P) to the rectangle of the named face."""
    from autoinsert.perception.contact import face_name

    for b in plate_boxes:
        for axis in range(3):
            for sign in (1, -1):
                if face_name(b.name, axis, sign) == face:
                    o = b.local(p)
                    q = np.clip(o, -b.half, b.half)
                    q[axis] = sign * b.half[axis]
                    return float(np.linalg.norm(q - o))
    return math.inf


def _run_case(rig: _Rig, ci: int, case: ContactCase, cfg: BenchConfig, rng: np.random.Generator,
              plate_boxes: Any) -> list[tuple[dict[str, Any], Any]]:
    """Every (force, window) condition of one case: result rows and the estimates."""
    from autoinsert.robot.urdf import Box

    rec, calibration = rig.rec, rig.cal
    q_true = rig.q_for(case.plate_in_receptacle)
    # the free-space reference: 60 mm above, within 1 deg of the contact orientation (the approach)
    hover = case.plate_in_receptacle.copy()
    hover[:3, :3] = _rot(rng.normal(size=3), math.radians(rng.uniform(0.0, 1.0))) @ hover[:3, :3]
    hover[2, 3] += 0.06
    q_ref = rig.q_for(hover)
    ref_b, q_ref_meas = rig.readings(q_ref, cfg.reference_readings)
    rig.gravity.set_reference(calibration.read(ref_b), q_ref_meas)
    env = rec.boxes_in_receptacle()
    if case.probe_in_receptacle is not None:
        from pinocchio import rpy as _r

        P = case.probe_in_receptacle
        env = env + (Box("probe", (PROBE_SIZE_M,) * 3, tuple(P[:3, 3]), tuple(_r.matrixToRpy(P[:3, :3]))),)
    pos_std, vert_std, ori_std, tilt_std = cfg.pose_std()
    estimator = rig.estimator_cls(rec.plate.boxes_in_plate(), rig.T_SP, env, friction=cfg.friction,
                                  pose_std_m=pos_std, vertical_std_m=vert_std, orientation_std_rad=ori_std,
                                  tilt_std_rad=tilt_std)
    T_BR = rig.T_BR
    pts_b = case.points_r @ T_BR[:3, :3].T + T_BR[:3, 3]
    T_PR = np.linalg.inv(case.plate_in_receptacle)
    true_pts_p = case.points_r @ T_PR[:3, :3].T + T_PR[:3, 3]
    base_b, q_meas = rig.readings(q_true, max(cfg.windows))
    believed = rig.believed_plate_in_receptacle(q_meas)
    zero_b = rig.bridges.bridges(np.zeros(6), None)
    out = []
    for force in cfg.forces_n:
        f_r = _forces(case, force, cfg.friction, rng)
        f_b = f_r @ T_BR[:3, :3].T
        w_c = rig.contact_wrench_true_sensor(q_true, pts_b, f_b)
        contact_b = rig.bridges.bridges(w_c, None) - zero_b  # linear response of the bridges
        for n in cfg.windows:
            reading = calibration.read(base_b[:n] + contact_b)
            cw = rig.gravity.contact_wrench(reading, q_meas)
            t0 = time.thread_time()
            e = estimator.estimate(cw, believed)
            cpu_ms = (time.thread_time() - t0) * 1e3
            row: dict[str, Any] = dict(case=ci, family=case.family, location=case.location, multi=case.multi,
                                       force_n=force, window=n, kind=e.kind, multi_cause=e.multi_cause,
                                       estimate_cpu_ms=cpu_ms)
            if not case.multi:
                p_true = true_pts_p[0]
                if e.kind == "point":
                    row["point_error_mm"] = float(np.linalg.norm(np.asarray(e.point_plate_m) - p_true) * 1e3)
                    row["face_ok"] = min(_face_distance(plate_boxes, f, p_true) for f in e.surface.split("|")) <= 1e-3
                else:
                    row["face_ok"] = False
            out.append((row, e))
    return out


def run_benchmark(cfg: BenchConfig | None = None, *, calibration: Any | None = None, progress: Any = None) -> dict[str, Any]:
    """Run the sweep; returns the headline figures, the per-condition table and how they were made."""
    from autoinsert.fixture import ReceptacleGeometry

    from autoinsert.perception.contact import boxes_in_frame
    from .wrist_experiment import calibrate_wrist

    cfg = cfg or BenchConfig()
    t0 = time.perf_counter()
    rec = ReceptacleGeometry(clearance_m=cfg.clearance_m)
    if calibration is None:
        calibration = calibrate_wrist(seed=cfg.seed)
    if calibration.payload is None:
        raise ValueError("the wrist calibration has no payload model; run 'autoinsert calibrate wrist' with the plate")
    cases = make_cases(cfg, rec)
    rig = _Rig(rec, calibration, seed=cfg.seed + 1, gec=default_gec(cfg.seed) if cfg.belief == "gec" else None)
    plate_boxes = boxes_in_frame(rec.plate.boxes_in_plate())
    rows: list[dict[str, Any]] = []
    try:
        for ci, case in enumerate(cases):
            if progress:
                progress(ci, len(cases))
            rng = np.random.default_rng([cfg.seed, 2, ci])  # per case: any case can be rerun alone
            rows.extend(r for r, _ in _run_case(rig, ci, case, cfg, rng, plate_boxes))
    finally:
        rig.close()
    return _summarise(rows, cases, cfg, calibration, time.perf_counter() - t0)


def _count(items: Iterable[Any]) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in items:
        out[str(x)] = out.get(str(x), 0) + 1
    return out


def _percentiles(ms: list[float]) -> dict[str, float]:
    """CPU per estimate [ms]: what the control loop would pay to run it inline (issue 17: p99 <= 2 ms)."""
    return {k: round(float(np.percentile(ms, q)), 3) for k, q in (("p50", 50), ("p90", 90), ("p99", 99))} | \
        {"max": round(max(ms), 3), "n": len(ms)}


def _summarise(rows: list[dict[str, Any]], cases: list[ContactCase], cfg: BenchConfig, cal: Any, wall: float) -> dict[str, Any]:
    def stats(sel: list[dict[str, Any]]) -> dict[str, Any]:
        single = [r for r in sel if not r["multi"]]
        multi = [r for r in sel if r["multi"]]
        errs = [r["point_error_mm"] for r in single if "point_error_mm" in r]
        return {
            "median_point_error_mm": float(np.median(errs)) if errs else None,
            "p90_point_error_mm": float(np.percentile(errs, 90)) if errs else None,
            "face_accuracy": float(np.mean([r["face_ok"] for r in single])) if single else None,
            "point_verdict_rate": float(np.mean([r["kind"] == "point" for r in single])) if single else None,
            "no_contact_rate": float(np.mean([r["kind"] == "no_contact" for r in single])) if single else None,
            "multi_contact_recall": float(np.mean([r["kind"] == "multi" for r in multi])) if multi else None,
            "multi_contact_false_rate": float(np.mean([r["kind"] == "multi" for r in single])) if single else None,
            "n_single": len(single),
            "n_multi": len(multi),
            "false_flag_causes": _count(r["multi_cause"] for r in single if r["kind"] == "multi"),
            "missed_multi_verdicts": _count(r["kind"] for r in multi if r["kind"] != "multi"),
        }

    ref = [r for r in rows if r["force_n"] == REFERENCE[0] and r["window"] == REFERENCE[1]]
    head = stats(ref) if ref else stats(rows)
    table = []
    for f in cfg.forces_n:
        for n in cfg.windows:
            s = stats([r for r in rows if r["force_n"] == f and r["window"] == n])
            table.append({"force_n": f, "window": n, **s})
    by_location = {}
    for loc in sorted({r["location"] for r in ref}):
        by_location[loc] = stats([r for r in ref if r["location"] == loc])
    by_family = {fam: stats([r for r in ref if r["family"] == fam]) for fam in sorted({r["family"] for r in ref})}
    causes: dict[str, int] = {}
    for r in ref:
        if r["multi"] and r["kind"] == "multi":
            causes[r["multi_cause"]] = causes.get(r["multi_cause"], 0) + 1
    return {
        "median_point_error_mm": head["median_point_error_mm"],
        "face_accuracy": head["face_accuracy"],
        "multi_contact_recall": head["multi_contact_recall"],
        "multi_contact_false_rate": head["multi_contact_false_rate"],
        "reference_condition": {"force_n": REFERENCE[0], "window": REFERENCE[1]},
        "targets": {"median_point_error_mm": 5.0, "face_accuracy": 0.99, "multi_contact_recall": 0.95,
                    "multi_contact_false_rate": 0.01},
        "reference": head,
        "by_location": by_location,
        "by_family": by_family,
        "multi_causes": causes,
        "estimate_cpu_ms": _percentiles([r["estimate_cpu_ms"] for r in rows]),
        "sweep": table,
        "cases": {"single": sum(not c.multi for c in cases), "multi": sum(c.multi for c in cases),
                  "families": {f: sum(c.family == f for c in cases) for f in sorted({c.family for c in cases})}},
        "calibration": {"condition_number": cal.fit.condition_number, "residual_rms": list(cal.fit.residual_rms)},
        "belief": cfg.belief,
        "path": "synthetic-wrench: pybullet contact geometry; testbed sensor path (placed arm, Table-2 noise, hidden "
                "coupled calibration); estimate from the calibrated bridges, resolver angles and nominal model"
                + (" with the GEC position and gravity tilt" if cfg.belief == "gec" else ""),
        "seed": cfg.seed,
        "wall_time_s": round(wall, 1),
    }
