"""PitchCornerContact: tilt the plate by a known angle and lower its low corner onto the receptacle floor."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ArmSkill
from .context import lowest_corner, rotation_about

__all__ = ["PitchCornerContact", "tilted_plate_pose"]


def tilted_plate_pose(corner_B: np.ndarray, roll_rad: float, pitch_rad: float, corner_P: np.ndarray) -> np.ndarray:
    """Plate pose (believed frame) tilted so that its (-x, -y) corner is lowest and sits at ``corner_B``.

    Roll raises the +y end, pitch raises the +x side.
    """
    R = rotation_about(np.array([1.0, 0, 0]), roll_rad) @ rotation_about(np.array([0, 1.0, 0]), -pitch_rad)
    P = np.eye(4)
    P[:3, :3] = R
    P[:3, 3] = corner_B - R @ corner_P
    return P


class PitchCornerContact(ArmSkill):
    """Pitch the plate, then move along the expected floor normal until the intended corner touches.

    Success leaves the corner resting lightly on the floor and the believed
    floor height corrected. A touch far above the floor (a rail top) backs off,
    moves the corner further in and tries again; no touch within the maximum
    descent fails with ``lost_contact``.
    """

    def __init__(self, name: str = "PitchCornerContact") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        self.attempt = 0
        self._start_attempt()

    def _start_attempt(self) -> None:
        assert self.receptacle is not None
        p = self.params
        self.corner_P = lowest_corner(self.receptacle)
        inset = p.corner_inset_m + 0.010 * self.attempt
        target = self.corner_P + np.array([inset, inset, p.approach_height_m])
        self.approach = tilted_plate_pose(target, np.radians(p.roll_deg), np.radians(p.pitch_deg), self.corner_P)
        self.cmd = self.approach.copy()
        self.command_plate(self.cmd)
        self.stage = "approach"
        self.settle = 0
        self.descended = 0.0
        self.phase(f"approach, attempt {self.attempt + 1}")

    def update(self) -> Status:
        p = self.params
        if self.stage == "approach":
            if self.arm is not None and self.arm.at_goal():
                self.settle += 1
            if self.settle >= 20:
                self.stage = "descend"
                self.phase("descending onto the floor")
            return Status.RUNNING
        F = self.force_B()
        if self.stage == "descend":
            if F[2] > p.touch_force_n:
                return self._touched()
            step = p.approach_speed_m_s * 0.01
            self.descended += step
            if self.descended > p.max_descent_m + p.approach_height_m:
                return self._retry("no contact within the maximum descent", "lost_contact")
            self.cmd[2, 3] -= step
            self.command_plate(self.cmd)
            return Status.RUNNING
        if self.stage == "backoff":
            if self.arm is not None and self.arm.at_goal():
                self._start_attempt()
            return Status.RUNNING
        return Status.RUNNING

    def _touched(self) -> Status:
        assert self.receptacle is not None
        P = self.plate_pose()
        corner_z = float((P[:3, :3] @ self.corner_P + P[:3, 3])[2])
        if abs(corner_z) > self.receptacle.rail_m / 2:
            return self._retry(f"touched {corner_z * 1e3:.1f} mm above the believed floor (a rail top?)", "hung")
        B = self.belief.copy()
        B[:3, 3] += B[:3, :3] @ np.array([0.0, 0.0, corner_z])
        self.set_belief(B)
        self.phase(f"corner on the floor ({corner_z * 1e3:+.1f} mm from belief)")
        if self.arm is not None:
            self.arm.hold()
        return Status.SUCCESS

    def _retry(self, why: str, mode: str) -> Status:
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail(mode, why)
        P = self.plate_pose()
        P[:3, 3] += np.array([0.0, 0.0, 0.015])
        self.command_plate(P)
        self.stage = "backoff"
        self.phase(f"backing off: {why}")
        return Status.RUNNING
