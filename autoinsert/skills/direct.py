"""DirectInsert: the thesis' first, rule-based algorithm, kept as the baseline.

Lower the level plate straight onto the believed seat; at each contact, map
where the force acts (from the moment about the plate's centre) to a
corrective motion by a fixed rule: away from the side that touches, a yaw
step when it touches near a corner; lift, correct, lower again. Steps halve
when a correction reverses.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from .base import ArmSkill
from .context import pivot
from .slide_to_rail import TICK_S

__all__ = ["DirectInsert", "correction_for"]

Z = np.array([0.0, 0.0, 1.0])


def correction_for(r_xy: np.ndarray, width_m: float, length_m: float, step_m: float, yaw_step_rad: float) -> tuple[np.ndarray, float]:
    """The rule: translation (x, y) and yaw for a contact acting at ``r_xy`` from the plate centre."""
    dx = -math.copysign(step_m, r_xy[0]) if abs(r_xy[0]) > width_m / 4 else 0.0
    dy = -math.copysign(step_m, r_xy[1]) if abs(r_xy[1]) > length_m / 4 else 0.0
    dyaw = 0.0
    if abs(r_xy[1]) > length_m / 4 and abs(r_xy[0]) > width_m / 8:
        dyaw = -math.copysign(yaw_step_rad, r_xy[0] * r_xy[1])
    return np.array([dx, dy]), dyaw


class DirectInsert(ArmSkill):
    def __init__(self, name: str = "DirectInsert", max_corrections: int = 40) -> None:
        super().__init__(name)
        self.max_corrections = max_corrections

    def initialise(self) -> None:
        self.cmd = np.eye(4)
        self.cmd[2, 3] = self.params.approach_height_m
        self.command_plate(self.cmd)
        self.stage = "approach"
        self.corrections = 0
        self.step_m = 0.004
        self.yaw_step = math.radians(0.5)
        self.last = np.zeros(3)
        self.phase("approaching the seat")

    def update(self) -> Status:
        assert self.receptacle is not None
        p = self.params
        if self.stage in ("approach", "lift"):
            if self.arm is not None and self.arm.at_goal():
                self.stage = "lower"
            return Status.RUNNING
        F = self.force_B()
        P = self.plate_pose()
        if F[2] <= p.touch_force_n:
            if P[2, 3] < -p.max_descent_m:
                return self.fail("lost_contact", "lowered past the floor without touching")
            self.cmd[2, 3] -= p.approach_speed_m_s * TICK_S
            self.command_plate(self.cmd)
            return Status.RUNNING
        if abs(P[2, 3]) < 0.001:
            self.phase("down on the believed floor")
            if self.arm is not None:
                self.arm.hold()
            return Status.SUCCESS
        return self._correct(F, P)

    def _correct(self, F: np.ndarray, P: np.ndarray) -> Status:
        assert self.receptacle is not None
        self.corrections += 1
        if self.corrections > self.max_corrections:
            return self.fail("hung", f"still on the rails after {self.max_corrections} corrections")
        M = self.moment_B_about(P[:3, 3])
        r = np.array([-M[1] / F[2], M[0] / F[2]])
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
        self.phase(f"correction {self.corrections}: dx {dxy[0] * 1e3:+.1f} mm, dy {dxy[1] * 1e3:+.1f} mm, "
                   f"dyaw {math.degrees(dyaw):+.2f} deg")
        return Status.RUNNING
