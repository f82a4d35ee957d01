"""The thesis' own kinematic insertion simulator (section 5.4), fast, behind the Cartesian-arm seam.

- The plate perfectly tracks the slew-limited commanded pose, except that it
  cannot sink into the fixture: a step that would penetrate deeper than
  ``max_penetration_m`` is cut at first contact (bisection) and the rest of the
  step is tried with its component into the contact normals removed (the plate
  slides along the surface it touches).
- python-fcl box intersections (plate, tubes, handle vs. floor and rails) give
  the contact points and normals; the simulated contact force is the sum of
  the contact normals scaled to a constant magnitude, plus friction mu = 0.2
  opposing the motion, plus thesis Table 2 Gaussian noise.
- The true receptacle (``ReceptacleGeometry.misalign``) sits displaced from
  where the planner is told it is by the trial's random initial misalignment.

The arm's belief of its tool pose is the commanded pose itself (perfect
tracking); the misalignment is what the planner does not know.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import fcl
import numpy as np
import pinocchio as pin

from autoinsert.fixture import ReceptacleGeometry, seat_check
from autoinsert.robot.arm import ArmSample
from autoinsert.robot.cartesian import SlewLimits, slew_step
from autoinsert.robot.ik import rpy_matrix
from autoinsert.robot.model import ModelError, default_model
from autoinsert.robot.urdf import Box

__all__ = ["KinematicConfig", "KinematicSim", "Contact"]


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


class KinematicSim:
    """The kinematic backend: implements :class:`autoinsert.robot.arm.CartesianArm`."""

    def __init__(self, config: KinematicConfig | None = None, start_pose: np.ndarray | None = None) -> None:
        self.config = config or KinematicConfig()
        rec = self.config.receptacle
        self.period_s = self.config.period_s
        self._rng = np.random.default_rng(self.config.seed)
        self._std = np.asarray(default_model().wrist_noise.stddev)
        self._bias = np.asarray(default_model().wrist_noise.mean)
        self.true_receptacle_pose = rec.pose_in_base()
        self._plate_in_tool = rec.plate.plate_in_tool()
        self._plate_objs = _objects(rec.plate.boxes_in_plate())
        self._fixture_objs = _objects(rec.boxes_in_receptacle())
        centres, halves = [], []
        for (name, obj, T), box in zip(self._fixture_objs, rec.boxes_in_receptacle()):
            W = self.true_receptacle_pose @ T
            obj.setTransform(fcl.Transform(W[:3, :3], W[:3, 3]))
            centres.append(W[:3, 3])
            halves.append(np.abs(W[:3, :3]) @ (np.asarray(box.size_m) / 2))
        self._fixture_centre, self._fixture_half = np.array(centres), np.array(halves)
        self._plate_half = np.array([np.asarray(b.size_m) / 2 for b in rec.plate.boxes_in_plate()])
        self._plate_T = np.array([T for _, _, T in self._plate_objs])
        self._req = fcl.CollisionRequest(enable_contact=True, num_max_contacts=16)
        if start_pose is None:
            start_pose = hover_pose(rec.nominal())
        self._tool = np.asarray(start_pose, dtype=float).copy()
        self._set = self._tool.copy()
        self._goal = self._tool.copy()
        self._tick = 0
        self._contacts: list[Contact] = self.contacts_at(self._tool)
        self._last_motion = np.zeros(3)

    # ---------------------------------------------------------------- geometry
    def contacts_at(self, tool_pose: np.ndarray) -> list[Contact]:
        """fcl contacts of the plate at ``tool_pose`` with the true fixture.

        A vectorised bounding-box test first keeps fcl to the pairs that can touch.
        """
        W = np.einsum("ij,njk->nik", tool_pose @ self._plate_in_tool, self._plate_T)  # (6, 4, 4)
        half = np.einsum("nij,nj->ni", np.abs(W[:, :3, :3]), self._plate_half)  # (6, 3)
        gap = np.abs(self._fixture_centre[None] - W[:, None, :3, 3]) - self._fixture_half[None] - half[:, None]
        out = []
        for i, j in zip(*np.nonzero(np.all(gap <= 1e-3, axis=2))):
            pname, pobj, _ = self._plate_objs[i]
            fname, fobj, _ = self._fixture_objs[j]
            pobj.setTransform(fcl.Transform(W[i, :3, :3], W[i, :3, 3]))
            res = fcl.CollisionResult()
            if fcl.collide(pobj, fobj, self._req, res):
                for c in res.contacts:
                    # fcl's normal points from the first object (plate box) to the second (fixture box)
                    out.append(Contact(np.asarray(c.pos), -np.asarray(c.normal), float(c.penetration_depth), pname, fname))
        return out

    def _depth(self, tool_pose: np.ndarray) -> float:
        cs = self.contacts_at(tool_pose)
        return max((c.depth_m for c in cs), default=0.0)

    # ---------------------------------------------------------------- CartesianArm
    def start(self) -> ArmSample:
        return self._sample()

    def tool_pose(self) -> np.ndarray:
        return self._tool.copy()

    def command(self, target: np.ndarray) -> None:
        T = np.asarray(target, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            from autoinsert.robot.cartesian import TargetError

            raise TargetError("target pose must be a finite 4x4 matrix")
        self._goal = T.copy()

    def hold(self) -> None:
        self._set = self._tool.copy()
        self._goal = self._tool.copy()

    def at_goal(self) -> bool:
        return bool(np.allclose(self._set, self._goal, atol=1e-9))

    def tick(self) -> ArmSample:
        dt = self.period_s
        lim = self.config.slew
        new_set = slew_step(self._set, self._goal, lim.linear_m_s * dt, lim.angular_rad_s * dt)
        step = new_set[:3, 3] - self._set[:3, 3]
        self._set = new_set
        before = self._tool[:3, 3].copy()
        self._tool = self._move_towards(self._tool, self._set)
        self._last_motion = self._tool[:3, 3] - before if np.linalg.norm(step) > 0 else np.zeros(3)
        # the set-point never runs away from a blocked plate (position control would wind up)
        self._set = self._tool.copy() if not np.allclose(self._tool, self._set, atol=1e-9) else self._set
        self._tick += 1
        return self._sample()

    # ---------------------------------------------------------------- motion
    def _move_towards(self, current: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Where the plate gets when told to go from ``current`` to ``target`` without sinking in.

        The largest fraction of the whole step (translation and rotation) that
        does not penetrate is taken; the rest of the *translation* may then slide
        along the touched surfaces. A blocked rotation stays blocked: the plate
        is never pushed aside to make room for it.
        """
        tol = self.config.max_penetration_m
        if self._depth(target) <= tol:
            return target
        turning = float(np.linalg.norm(pin.log3(current[:3, :3].T @ target[:3, :3]))) > 1e-12
        if self._contacts and not turning:  # resting on something already: slide along it
            slide = _without_normal_motion(current, target, [c.normal for c in self._contacts])
            if self._depth(slide) <= tol:
                return slide
        lo, hi = 0.0, 1.0
        for _ in range(12):
            mid = (lo + hi) / 2
            if self._depth(_interp(current, target, mid)) <= tol:
                lo = mid
            else:
                hi = mid
        reached = _interp(current, target, lo)
        rest = reached.copy()
        rest[:3, 3] = target[:3, 3]  # the translation still to go, at the rotation reached
        normals = [c.normal for c in self.contacts_at(_interp(current, target, hi))]
        slide = _without_normal_motion(reached, rest, normals)
        return slide if self._depth(slide) <= tol else reached

    def _sample(self) -> ArmSample:
        self._contacts = self.contacts_at(self._tool)
        wrench = self._contact_wrench(self._contacts)
        if self.config.noise:
            wrench = wrench + self._rng.normal(0.0, 1.0, 6) * self._std
        return ArmSample(self._tick * self.period_s, self._tick, self._tool.copy(), wrench, self._std.copy())

    def _contact_wrench(self, contacts: list[Contact]) -> np.ndarray:
        """Constant-magnitude normal force shared over the contacts, friction against the motion; tool frame."""
        if not contacts:
            return np.zeros(6)
        F_total = self.config.force_n
        per = F_total / len(contacts)
        motion = self._last_motion
        tool = self._tool
        f_base = np.zeros(3)
        m_base = np.zeros(3)
        for c in contacts:
            f = per * c.normal
            tang = motion - np.dot(motion, c.normal) * c.normal
            if np.linalg.norm(tang) > 1e-9:
                f = f - self.config.friction * per * tang / np.linalg.norm(tang)
            r = c.point_m - tool[:3, 3]
            f_base += f
            m_base += np.cross(r, f)
        R = tool[:3, :3]
        return np.concatenate([R.T @ f_base, R.T @ m_base])

    # ---------------------------------------------------------------- truth
    def plate_pose_in_receptacle(self) -> np.ndarray:
        """True plate pose in the true receptacle frame (evaluation only)."""
        return np.linalg.inv(self.true_receptacle_pose) @ self._tool @ self._plate_in_tool

    def seated(self) -> bool:
        return seat_check(self.plate_pose_in_receptacle(), self.config.receptacle).seated

    @property
    def contacts(self) -> list[Contact]:
        return list(self._contacts)


def hover_pose(receptacle: ReceptacleGeometry, height_m: float = 0.06) -> np.ndarray:
    """The tool pose (base frame) with the plate level, centred ``height_m`` above its seated pose."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(receptacle.plate.tool_origin_in_plate()) + [0.0, 0.0, height_m]
    return receptacle.pose_in_base() @ T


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


def _interp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """The pose a fraction ``s`` of the way from ``a`` to ``b`` (translation and rotation together)."""
    out = np.eye(4)
    out[:3, 3] = a[:3, 3] + s * (b[:3, 3] - a[:3, 3])
    out[:3, :3] = a[:3, :3] @ pin.exp3(s * pin.log3(a[:3, :3].T @ b[:3, :3]))
    return out


__all__ += ["hover_pose"]
