"""Drop test: the physics sanity check of the fixture, independent of the arm.

A free plate (the same box primitives, mass and inertia as
:class:`autoinsert.fixture.PlateGeometry`) is held level above the
receptacle at a given yaw, lowered at constant speed by a fixed constraint
with a bounded force, released, and left to settle under gravity. The result
says whether it seated (:func:`autoinsert.fixture.seat_check`) or hung on a
rail.

What it checks is the claim of ``docs/testbed.md`` that the simulated fixture
behaves like the real one: with clearance ``c`` and long side ``L`` the plate
only drops in when its yaw is below about ``c / L`` (1 mrad at 1 mm). If this
does not hold, no insertion result from the arm simulation means anything.
The world uses the testbed's settings (:class:`sims.testbed.PhysicsParams`):
box primitives, friction 0.2 between plate and fixture (Bullet multiplies the two
bodies' coefficients, so each gets sqrt(0.2)), real gravity, 1 ms time step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pybullet as pb

from autoinsert.fixture import PlateGeometry, ReceptacleGeometry, seat_check
from autoinsert.robot.model import ModelError

from .testbed import PhysicsParams, static_boxes

__all__ = ["DropResult", "drop_plate", "GRAVITY_M_S2"]

GRAVITY_M_S2 = 9.81
START_HEIGHT_M = 0.020  # lower face above the rail tops at the start
PUSH_DEPTH_M = 0.002  # the pivot's target: lower face this far below the floor
BLOCKED_LAG_M = 0.005  # the plate lags the pivot by this much: it cannot go further
HOLD_S = 0.1  # time held at the depth target before release
SETTLE_S = 1.0  # free settling time after release
RAIL_CONTACT_TOL_M = 0.001  # a contact this close to the rail tops is "on a rail"


@dataclass(frozen=True)
class DropResult:
    """What a drop did; poses and heights in the receptacle frame R."""

    seated: bool
    outcome: str  # "seated", "hung" (rests on a rail top) or "wedged" (stuck below the rail tops)
    pose_in_receptacle: np.ndarray  # 4x4 pose of the plate frame P in R, after settling
    max_height_above_floor_m: float  # of the lower face's corners, after settling
    peak_normal_force_n: float  # largest total plate-fixture contact normal force in any 1 ms step (impacts included)
    peak_lowering_force_n: float  # the same, while carried by the constraint
    released_height_m: float  # P's origin above the floor when the constraint was removed
    sim_time_s: float
    detail: str


@dataclass(frozen=True)
class _World:
    client: int
    plate: int
    fixture: int
    receptacle: ReceptacleGeometry
    inertial_in_plate: np.ndarray  # 4x4 pose of the plate's inertial frame in P
    dt: float


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _quat(R: np.ndarray) -> list[float]:
    q = pin.Quaternion(np.asarray(R, dtype=float))
    return [q.x, q.y, q.z, q.w]


def _inertial_frame(plate: PlateGeometry) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, principal moments and the 4x4 principal inertial frame in P (pybullet wants a diagonal inertia)."""
    body = plate.payload_body()  # tool coordinates, axes parallel to P
    com = np.asarray(body.com_m) + np.asarray(plate.tool_origin_in_plate())
    moments, axes = np.linalg.eigh(np.asarray(body.inertia_kgm2))
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    return body.mass_kg, moments, _pose(axes, com)


def _plate_body(client: int, plate: PlateGeometry, pose_in_world: np.ndarray, friction: float) -> tuple[int, np.ndarray]:
    """The free plate as one multibody of boxes, link frame = P; returns (id, inertial frame in P)."""
    boxes = plate.boxes_in_plate()
    shape = pb.createCollisionShapeArray(
        shapeTypes=[pb.GEOM_BOX] * len(boxes),
        halfExtents=[[s / 2 for s in b.size_m] for b in boxes],
        collisionFramePositions=[list(b.xyz_m) for b in boxes],
        collisionFrameOrientations=[pb.getQuaternionFromEuler(b.rpy_rad) for b in boxes],
        physicsClientId=client,
    )
    mass, moments, inertial = _inertial_frame(plate)
    body = pb.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=shape,
        basePosition=pose_in_world[:3, 3].tolist(),
        baseOrientation=_quat(pose_in_world[:3, :3]),
        baseInertialFramePosition=inertial[:3, 3].tolist(),
        baseInertialFrameOrientation=_quat(inertial[:3, :3]),
        physicsClientId=client,
    )
    # createMultiBody takes the inertia from the compound shape's AABB; set the composite's principal moments.
    pb.changeDynamics(
        body, -1, localInertiaDiagonal=moments.tolist(), lateralFriction=friction,
        linearDamping=0.0, angularDamping=0.0, physicsClientId=client,
    )
    return body, inertial


def _build(receptacle: ReceptacleGeometry, start_in_r: np.ndarray, physics: PhysicsParams) -> _World:
    c = pb.connect(pb.DIRECT)
    pb.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=c)
    pb.setPhysicsEngineParameter(
        fixedTimeStep=physics.time_step_s,
        numSolverIterations=physics.solver_iterations,
        numSubSteps=0,
        contactERP=physics.contact_erp,
        physicsClientId=c,
    )
    T_wr = receptacle.pose_in_base()
    fixture = static_boxes(c, receptacle.boxes_in_receptacle(), T_wr)
    mu_each = math.sqrt(physics.friction)  # Bullet's combined friction is the product of the two
    pb.changeDynamics(fixture, -1, lateralFriction=mu_each, physicsClientId=c)
    plate, inertial = _plate_body(c, receptacle.plate, T_wr @ start_in_r, mu_each)
    return _World(c, plate, fixture, receptacle, inertial, physics.time_step_s)


def _plate_in_receptacle(w: _World) -> np.ndarray:
    pos, orn = pb.getBasePositionAndOrientation(w.plate, physicsClientId=w.client)
    R = np.asarray(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
    T_w_inertial = _pose(R, np.asarray(pos))
    return np.linalg.inv(w.receptacle.pose_in_base()) @ T_w_inertial @ np.linalg.inv(w.inertial_in_plate)


def _contacts(w: _World) -> tuple:
    return pb.getContactPoints(w.plate, w.fixture, physicsClientId=w.client)


def _normal_force(w: _World) -> float:
    return float(sum(p[9] for p in _contacts(w)))


def _step(w: _World) -> float:
    pb.stepSimulation(physicsClientId=w.client)
    return _normal_force(w)


def _lower(w: _World, speed: float, max_force: float, max_time_s: float) -> tuple[float, float]:
    """Carry the plate down on a fixed constraint until blocked or at the depth target; (peak force, time)."""
    pos, orn = pb.getBasePositionAndOrientation(w.plate, physicsClientId=w.client)
    cid = pb.createConstraint(
        w.plate, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, childFrameOrientation=orn,
        physicsClientId=w.client,
    )
    pb.changeConstraint(cid, maxForce=max_force, physicsClientId=w.client)
    target_z = pos[2] - (_plate_in_receptacle(w)[2, 3] + PUSH_DEPTH_M)  # pivot where P would be below the floor
    pivot, peak, t, held = np.array(pos), 0.0, 0.0, 0.0
    while t < max_time_s and held < HOLD_S:
        pivot[2] = max(pivot[2] - speed * w.dt, target_z)
        pb.changeConstraint(cid, jointChildPivot=pivot.tolist(), jointChildFrameOrientation=orn, maxForce=max_force,
                            physicsClientId=w.client)
        peak, t = max(peak, _step(w)), t + w.dt
        z = pb.getBasePositionAndOrientation(w.plate, physicsClientId=w.client)[0][2]
        if z - pivot[2] > BLOCKED_LAG_M:
            break
        held += w.dt if pivot[2] <= target_z else 0.0
    pb.removeConstraint(cid, physicsClientId=w.client)
    return peak, t


def _settle(w: _World, duration_s: float) -> tuple[float, float]:
    peak, n = 0.0, int(round(duration_s / w.dt))
    for _ in range(n):
        peak = max(peak, _step(w))
    return peak, n * w.dt


def _outcome(w: _World, seated: bool) -> str:
    """seated / hung (a contact at a rail top) / wedged (not seated, no contact on a rail top)."""
    if seated:
        return "seated"
    to_r = np.linalg.inv(w.receptacle.pose_in_base())
    tops = [(to_r @ np.r_[p[6], 1.0])[2] for p in _contacts(w)]  # contact points on the fixture, z in R
    on_rail = any(abs(z - w.receptacle.rail_m) < RAIL_CONTACT_TOL_M for z in tops)
    return "hung" if on_rail else "wedged"


def _check_args(yaw_rad: float, lower_speed_m_s: float, max_force_n: float, offset_xy_m: tuple[float, float]) -> None:
    if not math.isfinite(yaw_rad) or abs(yaw_rad) > math.pi / 4:
        raise ModelError(f"drop_plate: yaw_rad must be finite and within 45 deg, got {yaw_rad!r}")
    if not (0 < lower_speed_m_s <= 1.0):
        raise ModelError(f"drop_plate: lower_speed_m_s must be in (0, 1] m/s, got {lower_speed_m_s!r}")
    if not (max_force_n > 0 and math.isfinite(max_force_n)):
        raise ModelError(f"drop_plate: max_force_n must be a finite force > 0, got {max_force_n!r}")
    if len(offset_xy_m) != 2 or not all(math.isfinite(v) for v in offset_xy_m):
        raise ModelError(f"drop_plate: offset_xy_m must be 2 finite numbers, got {offset_xy_m!r}")


def drop_plate(
    yaw_rad: float,
    clearance_m: float = 0.001,
    *,
    offset_xy_m: tuple[float, float] = (0.0, 0.0),
    physics: PhysicsParams | None = None,
    lower_speed_m_s: float = 0.02,
    max_force_n: float = 300.0,
    settle_s: float = SETTLE_S,
) -> DropResult:
    """Lower a level plate at ``yaw_rad`` (about z, in R) into a receptacle of ``clearance_m`` and report the outcome.

    The carrying constraint is bounded by ``max_force_n`` (the 18 kg plate
    weighs 177 N, so 300 N leaves a modest push); it is removed once the
    plate is blocked (lags the pivot by 5 mm) or has been held 2 mm below the
    floor for 0.1 s, after which the plate settles freely for ``settle_s``.
    """
    _check_args(yaw_rad, lower_speed_m_s, max_force_n, offset_xy_m)
    physics = physics or PhysicsParams()
    rec = ReceptacleGeometry(clearance_m=clearance_m, friction=physics.friction)
    start = _pose(_rot_z(yaw_rad), np.array([*offset_xy_m, rec.rail_m + START_HEIGHT_M]))
    w = _build(rec, start, physics)
    try:
        travel_s = (rec.rail_m + START_HEIGHT_M + PUSH_DEPTH_M) / lower_speed_m_s
        peak_lower, t_lower = _lower(w, lower_speed_m_s, max_force_n, 2.0 * travel_s + 1.0)
        released = float(_plate_in_receptacle(w)[2, 3])
        peak_settle, t_settle = _settle(w, settle_s)
        T = _plate_in_receptacle(w)
        check = seat_check(T, rec)
        return DropResult(
            seated=check.seated,
            outcome=_outcome(w, check.seated),
            pose_in_receptacle=T,
            max_height_above_floor_m=check.max_height_above_floor_m,
            peak_normal_force_n=max(peak_lower, peak_settle),
            peak_lowering_force_n=peak_lower,
            released_height_m=released,
            sim_time_s=t_lower + t_settle,
            detail=check.detail,
        )
    finally:
        pb.disconnect(w.client)
