"""Align and rotate: square the long edge against the x rail, then rotate the plate level into place.

:class:`SquareToRail` turns the plate about the vertical through the point
where its -x face touches the x rail (the corner end, thanks to the approach
yaw bias), swinging the far part of the edge towards the rail until the rail
stops the turn. The face then lies against the rail's top edge along its
length, which fixes the receptacle's heading far better than positioning can
(c/L = 1 mrad at 1 mm): the heading of the line where the tilted face meets
the rail-top plane, known exactly once the floor is known, is the rail's.

:class:`RotateIntoPlace` then has the receptacle located in every degree of
freedom by contact (floor height and tilt from the corner touches, the x rail
and the heading from the squared edge, the y rail from the slide along the x
rail). Rotating the tilted plate down about its corner while it is in the
rails would sweep its far bottom edge about 25.4^2 / (2 * 381) = 0.85 mm past
its seated footprint, nearly the whole 1 mm clearance; so it lifts the plate
just clear of the rail tops, turns it level and square in the located frame,
lowers it into the opening and, once on the floor, slides it into the rails'
corner to be sure they are where the belief says.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from .base import ArmSkill, Z
from .context import extreme_below, extreme_point_below, face_heading, lowest_z, pivot
from .slide_to_rail import BLOCKED_TICKS

__all__ = ["SquareToRail", "RotateIntoPlace"]

STALL_TICKS = 50  # a free-space move that has not progressed for this long is blocked
LIFT_FIRST_M = 0.008
RELIEVE_M = 0.00005  # lift off a pressed contact before turning
FAR_CONTACT_M = 0.10  # a squared edge touches the rail this far along from the corner, at least


class SquareToRail(ArmSkill):
    """Turn about the x-rail contact until the far part of the long edge meets the rail; take the rail's heading."""

    def __init__(self, name: str = "SquareToRail") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        self.turned = 0.0
        self.blocked = 0
        self.unexpected = 0
        self._last_step = None
        self.pivot_B: np.ndarray | None = None
        # relieve the floor first: a corner pressed to its limit would stop the smallest turn that lowers it
        up = self.plate_pose()
        up[2, 3] += RELIEVE_M
        self.command_plate(up)
        self.stage = "relieve"
        self.phase("squaring the long edge against the x rail")

    def update(self) -> Status:
        assert self.receptacle is not None and self.arm is not None
        p = self.params
        P = self.plate_pose()
        if self.stage == "relieve":
            if not self.arm.at_goal():
                return Status.RUNNING
            touch = extreme_point_below(P, self.receptacle, 0, -1.0, self.receptacle.rail_m)
            if touch is None:
                return self.fail("lost_contact", "no part of the plate is below the rail top to square against")
            self.pivot_B = touch[np.argmin(touch[:, 1])].copy()  # the touching part nearest the corner
            self.stage = "turn"
        if self.stage == "confirm":
            return self._confirm(P)
        self.blocked = self.blocked + 1 if self.followed(P) is False else 0
        if self.blocked >= BLOCKED_TICKS:
            self.hold()
            self.stage, self.wait = "confirm", 0
            return Status.RUNNING
        if self.turned > math.radians(p.max_square_deg):
            return self.fail("jammed", f"the long edge did not square against the rail within {p.max_square_deg:g} deg")
        rate = math.radians(p.rotate_speed_deg_s) * self.dt
        self.turned += rate
        self.step(P, np.zeros(3), turn_rad=rate, about=self.pivot_B)
        return Status.RUNNING

    def _confirm(self, P: np.ndarray) -> Status:
        """The turn stopped: is it the far part of the edge on the rail (the x force acting well along it)?"""
        assert self.pivot_B is not None
        self.wait += 1
        if self.wait < self.params.average_window:
            return Status.RUNNING  # a full window of readings taken at rest
        F = self.force_B()
        along = -self.moment_B_about(self.pivot_B)[2] / F[0] if F[0] > 0.5 * self.params.touch_force_n else 0.0
        if along > FAR_CONTACT_M:
            return self._squared(P)
        self.unexpected += 1
        if self.unexpected > 3:
            return self.fail("jammed", "the turn keeps stopping without the far part of the edge on the rail")
        up = P.copy()
        up[2, 3] += RELIEVE_M  # something else stopped it: lift off a little more and go on turning
        self.command_plate(up)
        self.stage, self.blocked = "relieve", 0
        self.phase(f"turn stopped short (x force acting {along * 1e3:.0f} mm along the edge): relieving, turning on")
        return Status.RUNNING

    def _squared(self, P: np.ndarray) -> Status:
        assert self.receptacle is not None
        self.hold()
        psi = face_heading(P[:3, :3], "-x")  # the face lies along the rail: that is the rail's heading
        B = self.belief @ pivot(np.eye(4), self.pivot_B, Z, psi)
        self.set_belief(B)
        P = self.plate_pose()
        shift = np.zeros(3)
        shift[0] = extreme_below(P, self.receptacle, 0, -1.0, self.receptacle.rail_m) + self.receptacle.opening_m[0] / 2
        B = B.copy()
        B[:3, 3] += B[:3, :3] @ shift
        self.set_belief(B)
        self.phase(f"edge square to the rail: heading {math.degrees(psi):+.3f} deg from belief, "
                   f"turned {math.degrees(self.turned):.2f} deg")
        return Status.SUCCESS


class RotateIntoPlace(ArmSkill):
    """Lift just clear of the rails, turn level and square over the seat, lower in, settle into the rails' corner.

    Recovery: a descent stopped above the floor (on a rail's edge) lifts again,
    moves 0.3 mm away from the side that touched and tries again, up to
    ``max_attempts`` (then ``hung``); the rails not met within the clearance
    while settling fails with ``lost_contact``.
    """

    def __init__(self, name: str = "RotateIntoPlace") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        assert self.receptacle is not None
        self.attempt = 0
        self.offset = np.zeros(2)
        P = self.plate_pose()
        up = P.copy()
        up[2, 3] += LIFT_FIRST_M  # straight up first: the faces leaning over the rails' edges come away from them
        self._move(up, "level")
        self.phase("lifting off the rails' edges")

    def _seat(self, height_m: float) -> np.ndarray:
        T = np.eye(4)
        T[:2, 3] = self.offset
        T[2, 3] = height_m
        return T

    def _move(self, target: np.ndarray, then: str) -> None:
        self.stage = "move"
        self.after = then
        self.target = target
        self.stall = 0
        self.last_P = None
        self.command_plate(target)

    def update(self) -> Status:
        assert self.arm is not None and self.receptacle is not None
        p = self.params
        P = self.plate_pose()
        if self.stage == "move":
            if self.arm.at_goal():
                return self._arrived()
            moved = self.last_P is None or np.max(np.abs(P - self.last_P)) > 1e-7
            self.stall = 0 if moved else self.stall + 1
            self.last_P = P
            if self.stall > STALL_TICKS:
                return self.fail("jammed", "a free-space move was blocked")
            return Status.RUNNING
        if self.stage == "lower":
            if self.followed(P, axis=2) is False or self.force_B()[2] > p.touch_force_n:
                return self._landed(P)
            z = lowest_z(P, self.receptacle)
            if z < -0.005:
                return self.fail("lost_contact", "lowered past the floor without touching it")
            speed = p.approach_speed_m_s if z < 0.003 else p.free_speed_m_s  # nothing to meet before the floor
            self.step(P, np.array([0.0, 0.0, -speed * self.dt]))
            return Status.RUNNING
        # settle: slide along -x, then -y, on the floor until the rail stops the plate
        axis = 0 if self.stage == "settle_x" else 1
        f = self.followed(P, axis=axis)
        self.blocked = self.blocked + 1 if f is False else 0
        if self.blocked >= BLOCKED_TICKS:
            self.hold()
            if axis == 0:
                self.stage, self.blocked, self.start = "settle_y", 0, P.copy()
                return Status.RUNNING
            self.phase("in place: on the floor, in the rails' corner")
            return Status.SUCCESS
        if abs(P[axis, 3] - self.start[axis, 3]) > self.receptacle.clearance_m + 0.002:
            return self.fail("lost_contact", f"the -{'xy'[axis]} rail is not where the plate found it")
        d = self.press((2, 0) if axis == 1 else (2,))
        d[axis] = -p.slide_speed_m_s * self.dt * 0.2
        self.step(P, d)
        return Status.RUNNING

    def _arrived(self) -> Status:
        assert self.receptacle is not None
        if self.after == "level":  # up and level at once, to just above the rail tops over the seat
            self._move(self._seat(self.receptacle.rail_m + self.params.lift_clearance_m), "lower")
            self.phase("turning level and square over the seat")
        else:
            self.stage = "lower"
            self._last_step = None
            self.phase("lowering into the opening")
        return Status.RUNNING

    def _landed(self, P: np.ndarray) -> Status:
        assert self.receptacle is not None
        self.hold()
        z = lowest_z(P, self.receptacle)
        if z < 0.001:
            self.stage, self.blocked, self.start = "settle_x", 0, P.copy()
            self._last_step = None
            self.phase("on the floor: settling into the rails' corner")
            return Status.RUNNING
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail("hung", f"stopped {z * 1e3:.1f} mm above the floor: on a rail's edge")
        F = self.force_B()
        M = self.moment_B_about(P[:3, 3])
        r = np.array([-M[1], M[0]]) / max(F[2], 1.0)  # where the rail edge pushes, from the plate centre
        away = np.zeros(2)
        k = int(np.argmax(np.abs(r) / np.array([self.receptacle.plate.width_m, self.receptacle.plate.length_m])))
        away[k] = -math.copysign(0.0003, r[k])
        self.offset = self.offset + away
        self._move(self._seat(self.receptacle.rail_m + self.params.lift_clearance_m), "lower")
        self.phase(f"hung {z * 1e3:.1f} mm up: lifting, moving {away * 1e3} mm, attempt {self.attempt + 1}")
        return Status.RUNNING
