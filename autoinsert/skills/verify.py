"""VerifySeated: confirm the plate is in with controlled probing motions, not with one force reading.

A force from the plate's centre, normal to the floor, also appears when the
plate sits flat on top of the rails. Seated means the plate is down at the
floor the corner touches found, and it can move by about the clearance, no
more, towards the +x and +y rails before they stop it.
"""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ArmSkill
from .slide_to_rail import BLOCKED_TICKS

__all__ = ["VerifySeated"]

HEIGHT_MARGIN_M = 0.0005  # beyond the tolerance the landing used (params.floor_tol_m)


class VerifySeated(ArmSkill):
    def __init__(self, name: str = "VerifySeated") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        self.home = self.plate_pose()
        self.probes = [0, 1]  # +x then +y
        self.stage = "height"
        self.blocked = 0
        self.pushed = 0
        self._last_step = None
        self.phase("checking the height")

    def update(self) -> Status:
        assert self.receptacle is not None
        p = self.params
        P = self.plate_pose()
        if self.stage == "height":
            corners = self.receptacle.plate.lower_face_corners() @ P[:3, :3].T + P[:3, 3]
            z = float(np.max(np.abs(corners[:, 2])))
            if z > p.floor_tol_m + HEIGHT_MARGIN_M:
                return self.fail("hung", f"a corner rests {z * 1e3:.1f} mm from the floor the plate found")
            self.stage = "probe"
            self.phase(f"probing towards +{'xy'[self.probes[0]]}")
            return Status.RUNNING
        if self.stage == "probe":
            axis = self.probes[0]
            f = self.followed(P, axis=axis)
            self.blocked = self.blocked + 1 if f is False else 0
            moved = P[axis, 3] - self.home[axis, 3]
            limit = self.receptacle.clearance_m + p.probe_m
            self.pushed = self.pushed + 1 if self.pushback_n(axis, -1.0) > p.rail_force_n else 0
            if self.blocked >= BLOCKED_TICKS or self.pushed >= p.pushed_ticks:
                if moved > limit:
                    return self.fail("hung", "the rail is further than the clearance: the plate is not inside")
                self.probes.pop(0)
                self.hold()
                self.command_plate(self.home)
                self.stage = "return"
                return Status.RUNNING
            if moved > limit:
                return self.fail("hung", f"no rail within {limit * 1e3:.1f} mm towards +{'xy'[axis]}")
            d = self.press((2,))
            d[axis] = p.probe_speed_m_s * self.dt
            self.step(P, d)
            return Status.RUNNING
        # return to where the probe began
        if self.arm is not None and self.arm.at_goal():
            if not self.probes:
                self.phase("verified: down on the floor, inside both rails")
                return Status.SUCCESS
            self.stage = "probe"
            self.blocked = self.pushed = 0
            self._last_step = None
            self.phase(f"probing towards +{'xy'[self.probes[0]]}")
        return Status.RUNNING
