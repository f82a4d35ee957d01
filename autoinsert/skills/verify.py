"""VerifySeated: confirm the plate is in with controlled probing motions, not with one force reading.

A force from the plate's centre, normal to the floor, also appears when the
plate sits flat on top of the rails. Seated means the plate is down at the
floor the corner found, and it can move by about the clearance, no more,
towards the +x and +y rails before they push back.
"""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ArmSkill
from .slide_to_rail import TICK_S

__all__ = ["VerifySeated"]


class VerifySeated(ArmSkill):
    def __init__(self, name: str = "VerifySeated") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        self.home = self.plate_pose()
        self.cmd = self.home.copy()
        self.probes = [0, 1]  # +x then +y
        self.stage = "height"
        self.phase("checking the height")

    def update(self) -> Status:
        assert self.receptacle is not None
        p = self.params
        if self.stage == "height":
            P = self.plate_pose()
            corners = self.receptacle.plate.lower_face_corners() @ P[:3, :3].T + P[:3, 3]
            z = float(np.max(np.abs(corners[:, 2])))
            if z > 0.0015:
                return self.fail("hung", f"a corner rests {z * 1e3:.1f} mm from the floor the plate found")
            self.stage = "probe"
            self._start_probe()
            return Status.RUNNING
        if self.stage == "probe":
            axis = self.probes[0]
            F = self.force_B()
            P = self.plate_pose()
            moved = P[axis, 3] - self.home[axis, 3]
            blocked = self.cmd[axis, 3] - P[axis, 3] > 0.0003  # the plate no longer follows the probe
            clearance = self.receptacle.clearance_m
            if -F[axis] > p.rail_force_n or blocked:
                if moved > clearance + p.probe_m:
                    return self.fail("hung", "the rail is further than the clearance: the plate is not inside")
                return self._next_probe()
            if moved > clearance + p.probe_m:
                return self.fail("hung", f"no rail within {(clearance + p.probe_m) * 1e3:.1f} mm towards +{'xy'[axis]}")
            self.cmd[axis, 3] += p.slide_speed_m_s * TICK_S * 0.2
            self.command_plate(self.cmd)
            return Status.RUNNING
        if self.stage == "return":
            if self.arm is not None and self.arm.at_goal():
                if not self.probes:
                    self.phase("verified: down on the floor, inside both rails")
                    return Status.SUCCESS
                self.stage = "probe"
                self._start_probe()
            return Status.RUNNING
        return Status.RUNNING

    def _start_probe(self) -> None:
        self.cmd = self.home.copy()
        self.phase(f"probing towards +{'xy'[self.probes[0]]}")

    def _next_probe(self) -> Status:
        self.probes.pop(0)
        self.cmd = self.home.copy()
        self.command_plate(self.cmd)
        self.stage = "return"
        return Status.RUNNING
