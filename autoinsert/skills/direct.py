"""DirectInsert: the thesis' first, rule-based algorithm, kept as the baseline.

Lower the level plate straight onto the believed seat; at each contact, map
where the force acts (from the moment about the plate's centre) to a
corrective motion by a fixed rule: away from the side that touches, a yaw
step when it touches near a corner; lift, correct, lower again. Steps halve
when a correction reverses.

The approach, lowering and corrections stay inside the skill (``stage``):
they are one rule applied up to ``max_corrections`` times, a loop, and the
baseline is kept as the thesis describes it. :class:`DirectInsert` tells a
contact by the plate not following or the floor pushing up,
:class:`DirectInsertByForce` by the push alone; the tree builder picks one.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from .base import ArmSkill, ForceOnly, MotionAndForce
from .geometry import pivot

__all__ = ["DirectInsert", "DirectInsertByForce", "correction_for"]

Z = np.array([0.0, 0.0, 1.0])


def correction_for(r_xy: np.ndarray, width_m: float, length_m: float, step_m: float, yaw_step_rad: float) -> tuple[np.ndarray, float]:
    """The rule: translation (x, y) and yaw for a contact acting at ``r_xy`` from the plate centre."""
    dx = -math.copysign(step_m, r_xy[0]) if abs(r_xy[0]) > width_m / 4 else 0.0
    dy = -math.copysign(step_m, r_xy[1]) if abs(r_xy[1]) > length_m / 4 else 0.0
    dyaw = 0.0
    if abs(r_xy[1]) > length_m / 4 and abs(r_xy[0]) > width_m / 8:
        dyaw = math.copysign(yaw_step_rad, r_xy[0] * r_xy[1])  # a corner standing out over an x rail: turn it in
    return np.array([dx, dy]), dyaw


class _Direct(ArmSkill):
    def __init__(self, name: str | None = None, max_corrections: int = 40) -> None:
        super().__init__(name or type(self).__name__)
        self.max_corrections = max_corrections

    def initialise(self) -> None:
        """Called by py_trees on the skill's first tick: to the approach height over the believed seat."""
        self.cmd = np.eye(4)
        self.cmd[2, 3] = self.params.approach_height_m
        self.command_plate(self.cmd)
        self.stage = "approach"
        self.corrections = 0
        self.step_m = 0.004
        self.yaw_step = math.radians(0.5)
        self.last = np.zeros(3)
        self.touching = 0
        self.still = 0
        self.last_P: np.ndarray | None = None
        self.phase("approaching the seat")

    def update(self) -> Status:
        """Called by py_trees on every tick the skill runs: a move's progress, one step down, or a correction."""
        assert self.receptacle is not None
        p = self.params
        P = self.plate_pose()
        if self.stage in ("approach", "lift"):
            # a move stopped short (by a rail top) ends like one that arrived: the contact rules take over
            moved = self.last_P is None or float(np.max(np.abs(P - self.last_P))) > 1e-7
            self.still = 0 if moved else self.still + 1
            self.last_P = P
            if (self.arm is not None and self.arm.at_goal()) or self.still >= 5:
                self.stage = "lower"
                self._last_step = None
                self.touching = 0
            return Status.RUNNING
        F = self.force_B()
        # contact: the floor or a rail pushing up, or the plate no longer following the step down
        self.touching = self.touching + 1 if (self.followed(P, axis=2) is False or F[2] > p.touch_force_n) else 0
        if self.touching < 3:
            if P[2, 3] < -p.max_descent_m:
                return self.fail("lost_contact", "lowered past the floor without touching")
            self.step(P, np.array([0.0, 0.0, -p.approach_speed_m_s * self.dt]))
            return Status.RUNNING
        if abs(P[2, 3]) < 0.001:
            self.phase("down on the believed floor")
            self.hold()
            return Status.SUCCESS
        return self._correct(F, P)

    def _correct(self, F: np.ndarray, P: np.ndarray) -> Status:
        assert self.receptacle is not None
        self.corrections += 1
        if self.corrections > self.max_corrections:
            return self.fail("hung", f"still on the rails after {self.max_corrections} corrections")
        M = self.moment_B_about(P[:3, 3])
        r = np.array([-M[1], M[0]]) / max(F[2], 1.0)  # where the contact acts, from the plate's centre
        plate = self.receptacle.plate
        dxy, dyaw = correction_for(r, plate.width_m, plate.length_m, self.step_m, self.yaw_step)
        move = np.array([dxy[0], dxy[1], dyaw])
        if np.any(move * self.last < 0):
            self.step_m, self.yaw_step = self.step_m / 2, self.yaw_step / 2
        self.last = move
        cmd = P.copy()
        cmd[2, 3] += 0.003
        cmd[:3, 3] += np.array([dxy[0], dxy[1], 0.0])
        self.cmd = pivot(cmd, cmd[:3, 3], Z, dyaw)
        self.command_plate(self.cmd)
        self.stage = "lift"
        self.still = 0
        self.last_P = None
        self.phase(f"correction {self.corrections}: dx {dxy[0] * 1e3:+.1f} mm, dy {dxy[1] * 1e3:+.1f} mm, "
                   f"dyaw {math.degrees(dyaw):+.2f} deg")
        return Status.RUNNING


class DirectInsert(MotionAndForce, _Direct):
    """Lower the level plate onto the believed seat; a contact is the plate not following or the floor pushing
    up; correct by the rule and lower again."""


class DirectInsertByForce(ForceOnly, _Direct):
    """Lower the level plate onto the believed seat; a contact is the floor (or a rail top) pushing up; correct by
    the rule and lower again."""
