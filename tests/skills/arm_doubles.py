"""Scripted doubles of the Cartesian arm: a skill's decisions tested without the simulator's physics.

:class:`ScriptedArm` goes exactly where it is told (no slew), unless the
test's ``blocker`` says the new pose is not allowed, in which case it stays;
the wrist reads whatever the test's ``wrench`` function says for the pose it
is at (tool axes, no noise). A skill sees only what a real arm would give it:
:class:`autoinsert.robot.arm.ArmSample`.

:func:`run_skill` ticks one behaviour (with the sensing handler in front, as
the runner does) until it ends.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import py_trees
from py_trees.common import Status

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.arm import ArmSample
from autoinsert.skills import InsertionParams
from autoinsert.skills.context import (KEYS, NAMESPACE, backend_params, lowest_corner, plate_pose_in, points_below,
                                      tool_target)
from autoinsert.trees.sensing import Sensing

Pose = np.ndarray
STD = np.array([4.5, 3.7, 5.9, 0.26, 0.33, 0.16])  # what the wrist says its noise is (not added here)


def tracking_params(**overrides: object) -> InsertionParams:
    """The parameters for an arm that goes exactly where it is told (the kinematic backend's), with ``overrides``."""
    return InsertionParams.from_mapping(overrides or None, backend_params("kinematic"))


class ScriptedArm:
    """A :class:`CartesianArm` whose motion and wrench are scripted functions of the tool pose."""

    period_s = 0.01

    def __init__(self, start: Pose, constrain: Callable[[Pose, Pose], Pose] | None = None,
                 wrench: Callable[[Pose], np.ndarray] | None = None) -> None:
        self.pose = np.asarray(start, dtype=float).copy()
        self.goal = self.pose.copy()
        self.constrain = constrain or (lambda current, goal: goal)
        self.wrench = wrench or (lambda T: np.zeros(6))
        self.ticks = 0
        self.commands: list[Pose] = []
        self.holds = 0

    def start(self) -> ArmSample:
        return self._sample()

    def command(self, target: Pose) -> None:
        self.goal = np.asarray(target, dtype=float).copy()
        self.commands.append(self.goal.copy())

    def hold(self) -> None:
        self.goal = self.pose.copy()
        self.holds += 1

    def stop(self, reason: str) -> None:
        self.hold()

    def at_goal(self) -> bool:
        return bool(np.allclose(self.pose, self.goal, atol=1e-12))

    def tick(self) -> ArmSample:
        reached = np.asarray(self.constrain(self.pose, self.goal), dtype=float)
        if not np.allclose(reached, self.goal, atol=1e-12):
            self.goal = reached.copy()  # a blocked arm does not wind up
        self.pose = reached.copy()
        self.ticks += 1
        return self._sample()

    def _sample(self) -> ArmSample:
        return ArmSample(self.ticks * self.period_s, self.ticks, self.pose.copy(), np.asarray(self.wrench(self.pose), float),
                         STD.copy())


class StiffArm(ScriptedArm):
    """The arm as force-only sensing meets it: it goes where it is told unless a surface stops it, and there it
    stays while its set-point runs on (a blocked hydraulic arm winds up); the wrist reads the push of a stiff
    spring, ``stiffness_n_per_m`` times how far the set-point is into the surfaces, along their normals.

    ``orientation_error`` (3x3, tool axes) is the arm's own: the true tool is the reported one turned by it, so
    the believed plate is off by it at the grip's lever, as on the testbed, where GEC corrects only positions.
    """

    def __init__(self, start: Pose, push: Callable[[Pose], Pose], world: "PlateWorld",
                 stiffness_n_per_m: float = 1.0e5, orientation_error: np.ndarray | None = None) -> None:
        self.E = np.eye(4)
        if orientation_error is not None:
            self.E[:3, :3] = orientation_error
        self.push = push
        self.world = world
        self.k = stiffness_n_per_m
        super().__init__(start)
        self.true_pose = self.push(self.goal @ self.E)
        self.pose = self.true_pose @ np.linalg.inv(self.E)

    def stop(self, reason: str) -> None:
        self.hold()

    def at_goal(self) -> bool:
        return bool(np.allclose(self.set_point(), self.goal, atol=1e-12))

    def set_point(self) -> Pose:
        return self.goal

    def tick(self) -> ArmSample:
        self.true_pose = self.push(self.goal @ self.E)
        self.pose = self.true_pose @ np.linalg.inv(self.E)
        self.ticks += 1
        return self._sample()

    def hold(self) -> None:
        self.holds += 1  # the set-point stays where it is: the push stays

    def _sample(self) -> ArmSample:
        into_B = self.world.B[:3, :3].T @ (self.true_pose[:3, 3] - (self.goal @ self.E)[:3, 3])
        force_B = self.k * into_B  # the surfaces push the set-point back out
        return ArmSample(self.ticks * self.period_s, self.ticks, self.pose.copy(),
                         self.world.wrench_B(self.true_pose, force_B), STD.copy())  # the sensor is on the true tool


class PlateWorld:
    """Helpers in the believed receptacle frame of a nominal receptacle (the frame the skills plan in)."""

    def __init__(self, receptacle: ReceptacleGeometry | None = None) -> None:
        self.rec = (receptacle or ReceptacleGeometry()).nominal()
        self.B = self.rec.pose_in_base()

    def tool(self, P_B: Pose) -> Pose:
        return tool_target(self.B, P_B, self.rec)

    def plate(self, tool: Pose) -> Pose:
        return plate_pose_in(self.B, tool, self.rec)

    def points(self, tool: Pose) -> np.ndarray:
        """The plate's box vertices (handle excluded) in the believed frame."""
        from autoinsert.skills.geometry import plate_solid

        V, _, _ = plate_solid(self.rec)
        P = self.plate(tool)
        return V @ P[:3, :3].T + P[:3, 3]

    def wrench_B(self, tool: Pose, force_B: np.ndarray) -> np.ndarray:
        """The wrist reading (tool axes, no moment) of a contact force given in the believed axes."""
        return np.concatenate([tool[:3, :3].T @ (self.B[:3, :3] @ np.asarray(force_B, float)), np.zeros(3)])

    def tilted(self, params: InsertionParams, inset_x: float, inset_y: float, height: float = 0.0) -> Pose:
        """The tool pose with the plate tilted as the exploratory tree tilts it (``params``' roll, pitch and yaw
        bias), its low corner ``height`` above the believed floor, inset from the believed -x and -y rails."""
        from autoinsert.skills.geometry import tilted_plate_pose

        ox, oy = self.rec.opening_m
        corner = np.array([-ox / 2 + inset_x, -oy / 2 + inset_y, height])
        P = tilted_plate_pose(corner, math.radians(params.roll_deg), math.radians(params.pitch_deg),
                              lowest_corner(self.rec), -math.radians(params.yaw_bias_deg))
        return self.tool(P)

    def shift_B(self, tool: Pose, d_B: np.ndarray) -> Pose:
        """``tool`` moved by ``d_B`` (believed axes)."""
        out = tool.copy()
        out[:3, 3] += self.B[:3, :3] @ np.asarray(d_B, float)
        return out

    def floor_and_rails(self, floor_z: Callable[[np.ndarray], np.ndarray] | float | None = 0.0,
                        rails: tuple[tuple[int, float, float], ...] = (),
                        rail_top: float | None = None) -> tuple[Callable, Callable]:
        """A scripted fixture in the believed frame: a floor (a height, a height as a function of (x, y)
        points, or None) and rail faces ``(axis, sign, position)`` (sign -1: a rail on the minus side, whose face
        the plate may not pass going minus). Returns ``(constrain, wrench)`` for :class:`ScriptedArm`: a pose
        that would sink into them is pushed back out by translation (exactly, with the plate's geometry below
        the rail top), and the wrist reads 50 N from each surface touched."""
        top = self.rec.rail_m if rail_top is None else rail_top
        if floor_z is None:
            fz = None
        else:
            fz = floor_z if callable(floor_z) else (lambda xy, h=float(floor_z): np.full(len(xy), h))

        def push(tool: Pose) -> tuple[Pose, np.ndarray]:
            d = np.zeros(3)
            force = np.zeros(3)
            for _ in range(3):
                P = self.plate(self.shift_B(tool, d))
                if fz is not None:
                    pts = self.points(self.shift_B(tool, d))
                    sink = float(np.max(fz(pts[:, :2]) - pts[:, 2]))
                    if sink > -1e-9:
                        d[2] += max(sink, 0.0)
                        force[2] = 50.0
                low = points_below(P, self.rec, top)
                for axis, sign, pos in rails:
                    if low.size == 0:
                        continue
                    extreme = low[:, axis].min() if sign < 0 else low[:, axis].max()
                    pen = float(sign * (extreme - pos))  # how far the plate is into the rail
                    if pen > -1e-9:
                        d[axis] -= sign * max(pen, 0.0)
                        force[axis] = -sign * 50.0
            return self.shift_B(tool, d), force

        def constrain(current: Pose, goal: Pose) -> Pose:
            return push(goal)[0]

        def wrench(tool: Pose) -> np.ndarray:
            return self.wrench_B(tool, push(tool)[1])

        self.push = lambda tool: push(tool)[0]  # for StiffArm: where the surfaces stop a pose, by translation
        return constrain, wrench


def run_skill(skill: py_trees.behaviour.Behaviour, arm: ScriptedArm, world: PlateWorld,
              params: InsertionParams | None = None, max_ticks: int = 20000,
              belief: Pose | None = None) -> tuple[Status, Sensing, int]:
    """Tick ``skill`` (a behaviour or a phase's sub-tree) on ``arm`` until it succeeds or fails; returns (status,
    sensing, ticks)."""
    params = params or tracking_params()
    py_trees.blackboard.Blackboard.clear()
    sensing = Sensing(params, world.B if belief is None else belief)
    sensing.ingest(arm.start())
    py_trees.trees.setup(skill, arm=arm, receptacle=world.rec, params=params)  # a skill, or a phase's sub-tree
    for k in range(max_ticks):
        skill.tick_once()
        if skill.status is not Status.RUNNING:
            return skill.status, sensing, k
        sensing.ingest(arm.tick())
    return skill.status, sensing, max_ticks


def failure_mode() -> str | None:
    return py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/{KEYS.FAILURE}")


def belief() -> Pose:
    return py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/{KEYS.BELIEF}")
