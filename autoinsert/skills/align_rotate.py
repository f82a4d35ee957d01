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
from .context import extreme_below, extreme_point_below, face_heading, lowest_corner, lowest_z, pivot, points_below
from .slide_to_rail import BACK_OFF_M, BLOCKED_TICKS

__all__ = ["SquareToRail", "RotateIntoPlace"]

STALL_TICKS = 50  # a free-space move that has not progressed for this long is blocked
LIFT_FIRST_M = 0.008
RELIEVE_M = 0.00005  # lift off a pressed contact before turning
FAR_CONTACT_M = 0.10  # a squared edge touches the rail this far along from the corner, at least


class SquareToRail(ArmSkill):
    """Find the x rail's heading by contact, and the rail with it.

    With motion sensing (the plate tracks the command): turn about the x-rail
    contact until the far part of the long edge meets the rail; the face then
    lies along the rail. Under force-only sensing (the hydraulic arm, whose
    set-points below a resolver count do not move it and whose push on a rail
    builds up with a lag, so it cannot keep a face pressed flush while it
    turns): touch the rail twice, first as the plate is (the approach's yaw
    bias turned the face's far end away from the rail, so its corner end meets
    it), then turned back ``square_turn_deg`` about the middle of the face's
    part below the rail top (its far end meets it), and take the line through
    the two touches. Two different parts of the plate, whose believed
    positions carry the arm's orientation error at their own lever arms, give
    the rail's heading relative to the plate as the arm believes it: the
    heading the plate has to be turned to.
    """

    def __init__(self, name: str = "SquareToRail") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        self.turned = 0.0
        self.blocked = 0
        self.pushed = 0
        self.unexpected = 0
        self._last_step = None
        self.pivot_B: np.ndarray | None = None
        self.phase("squaring the long edge against the x rail")
        if not self.senses_motion:
            self._start_touches()
            return
        # relieve the floor first: a corner pressed to its limit would stop the smallest turn that lowers it
        up = self.plate_pose()
        up[2, 3] += RELIEVE_M
        self.command_plate(up)
        self.stage = "relieve"

    def update(self) -> Status:
        assert self.receptacle is not None and self.arm is not None
        if not self.senses_motion:
            return self._touch_update()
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

    # -- force-only sensing: touch the rail with two parts of the face -----------------------------------------
    def _start_touches(self) -> None:
        assert self.receptacle is not None
        p = self.params
        self.home = self.motion_base()  # backed off the rail by the slide that found it
        span = extreme_point_below(self.home, self.receptacle, 1, 1.0, self.receptacle.rail_m)  # -x face's far end
        corner = self.home[:3, :3] @ lowest_corner(self.receptacle) + self.home[:3, 3]
        far_y = float(span[0, 1]) if span is not None else corner[1] + 0.2
        self.about = np.array([corner[0], (corner[1] + far_y) / 2, corner[2]])
        self.half_span = abs(far_y - corner[1]) / 2
        self.turns = [0.0, math.radians(p.square_turn_deg)]  # the approach's yaw bias puts the corner end first
        self.points: list[np.ndarray] = []
        self._go_to_touch()

    def _touch_pose(self, turn: float) -> np.ndarray:
        T = pivot(self.home, self.about, Z, turn)
        T[0, 3] += abs(turn) * self.half_span  # the end the turn brings nearer the rail stays as far as before
        return T

    def _go_to_touch(self) -> None:
        """Move (backed off the rail, turned for the next touch) to where the next touch starts; a turn the wrist
        cannot make (its pitch joint is near its limit over this receptacle) is tried at half, then a quarter."""
        k = len(self.points)
        for scale in (1.0, 0.5, 0.25):
            if self.try_command_plate(self._touch_pose(self.turns[k] * scale)):
                self.turns[k] *= scale
                break
        else:
            self.command_plate(self._touch_pose(self.turns[k]))  # refused again: the workspace guard fails the tree
        self.stage, self.pushed, self.travel = "over", 0, 0.0

    def _touch_update(self) -> Status:
        assert self.receptacle is not None and self.arm is not None
        p = self.params
        P = self.plate_pose()
        if self.stage in ("over", "away", "back"):
            if not self.arm.at_goal():
                return Status.RUNNING
            if self.stage == "back":
                return Status.SUCCESS
            if self.stage == "away":
                if len(self.points) < len(self.turns):
                    self._go_to_touch()
                    return Status.RUNNING
                return self._fitted()
            self.stage = "touch"
            return Status.RUNNING
        self.pushed = self.pushed + 1 if self.pushback_n(0) > p.rail_force_n else 0
        if self.pushed >= p.pushed_ticks:
            touch = self._face_point(P, far=self.turns[len(self.points)] > 0)
            if touch is None:
                return self.fail("lost_contact", "no part of the plate is below the rail top to touch it with")
            self.points.append(touch)
            away = self.motion_base()
            away[0, 3] += BACK_OFF_M
            self.command_plate(away)
            self.stage = "away"
            return Status.RUNNING
        self.travel += p.slide_speed_m_s * self.dt
        if self.travel > BACK_OFF_M + p.square_search_m + self._extra_m():
            return self.fail("lost_contact", f"the x rail was not met at touch {len(self.points) + 1} along it")
        d = self.clear_floor()
        d[0] = -p.slide_speed_m_s * self.dt
        self.step(P, d)
        return Status.RUNNING

    def _face_point(self, P: np.ndarray, far: bool) -> np.ndarray | None:
        """The part of the plate's -x face (below the rail top) that a turned touch meets the rail with: its
        corner end, or with ``far`` the far end (where the face rises past the rail top). Chosen by the turn,
        not by the believed pose, whose heading is off by the arm's own error."""
        assert self.receptacle is not None
        pts = points_below(P, self.receptacle, self.receptacle.rail_m)
        if pts.size == 0:
            return None
        local = (pts - P[:3, 3]) @ P[:3, :3]  # plate frame
        on_face = pts[local[:, 0] <= -self.receptacle.plate.width_m / 2 + 1e-6]
        if on_face.size == 0:
            return None
        return on_face[np.argmax(on_face[:, 1]) if far else np.argmin(on_face[:, 1])].copy()

    def _extra_m(self) -> float:
        """How much further a turned touch may have to slide than a straight one (the turn moves the face)."""
        return 2.0 * math.radians(self.params.square_turn_deg) * self.half_span + 0.02

    def _fitted(self) -> Status:
        """The rail is the line through the touches: turn and shift the belief onto it, then go back home."""
        assert self.receptacle is not None
        q = np.array(self.points)
        slope = np.polyfit(q[:, 1], q[:, 0], 1)[0]  # x along the rail as a function of y
        psi = math.atan(-slope)  # positive: the rail's +y end towards -x
        c = q.mean(axis=0)
        B = self.belief @ pivot(np.eye(4), c, Z, psi)
        shift = np.zeros(3)
        shift[0] = c[0] + self.receptacle.opening_m[0] / 2  # the touches' centre lies on the rail face
        B = B.copy()
        B[:3, 3] += B[:3, :3] @ shift
        home_base = self.belief @ self.home  # the home pose, kept where it is in the base frame
        self.set_belief(B)
        self.home = np.linalg.inv(B) @ home_base
        self.command_plate(self.home)
        self.stage = "back"
        self.phase(f"x rail located by touches {np.linalg.norm(q[1] - q[0]) * 1e3:.0f} mm apart: heading "
                   f"{math.degrees(psi):+.3f} deg from belief")
        return Status.RUNNING


class RotateIntoPlace(ArmSkill):
    """Lift just clear of the rails, turn level and square over the seat, lower in, settle into the rails' corner.

    Recovery: a descent stopped above the floor (on a rail's edge) lifts again,
    moves ``seat_step_m`` away from the side that touched and tries again, up to
    ``max_attempts`` (then ``hung``); the rails not met within the clearance
    while settling fails with ``lost_contact``.
    """

    def __init__(self, name: str = "RotateIntoPlace") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        assert self.receptacle is not None
        self.attempt = 0
        self.offset = np.zeros(2)
        self.pushed = 0
        up = self.motion_base()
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
            Fz = self.force_B()[2]
            # under force-only sensing a landing at the touch force counts once the push of the last one has died
            # away (the hydraulic arm lets go slowly: a fresh descent would "land" on the old push at once); a
            # push three times as hard counts at any time
            self.armed = self.armed or self.senses_motion or Fz < 0.5 * p.touch_force_n
            if self.followed(P, axis=2) is False or Fz > (1.0 if self.armed else 3.0) * p.touch_force_n:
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
        pushing = not self.senses_motion and self.pushback_n(axis) > p.rail_force_n
        self.pushed = self.pushed + 1 if pushing else 0
        if self.blocked >= BLOCKED_TICKS or self.pushed >= p.pushed_ticks:
            self.hold()
            if axis == 0:
                self.stage, self.blocked, self.pushed, self.start = "settle_y", 0, 0, P.copy()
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
            self.armed = False
            self._last_step = None
            self.phase("lowering into the opening")
        return Status.RUNNING

    def _where_pushed(self, P: np.ndarray) -> np.ndarray:
        """Where (x, y from the plate centre, believed axes) the rail edge the plate hangs on pushes it: the
        perception's contact point when it finds one point, else the centre of pressure of the vertical push."""
        est = self.contact_estimate()
        if est is not None and est.kind == "point" and est.point_plate_m is not None:
            return (P[:3, :3] @ np.asarray(est.point_plate_m))[:2]
        F = self.force_B()
        M = self.moment_B_about(P[:3, 3])
        return np.array([-M[1], M[0]]) / max(F[2], 1.0)

    def _landed(self, P: np.ndarray) -> Status:
        assert self.receptacle is not None
        self.hold()
        z = lowest_z(P, self.receptacle)
        if z < self.params.floor_tol_m:
            self.stage, self.blocked, self.pushed, self.start = "settle_x", 0, 0, P.copy()
            self._last_step = None
            self.phase("on the floor: settling into the rails' corner")
            return Status.RUNNING
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail("hung", f"stopped {z * 1e3:.1f} mm above the floor: on a rail's edge")
        r = self._where_pushed(P)
        away = np.zeros(2)
        k = int(np.argmax(np.abs(r) / np.array([self.receptacle.plate.width_m, self.receptacle.plate.length_m])))
        away[k] = -math.copysign(self.params.seat_step_m, r[k])
        self.offset = self.offset + away
        self._move(self._seat(self.receptacle.rail_m + self.params.lift_clearance_m), "lower")
        self.phase(f"hung {z * 1e3:.1f} mm up: lifting, moving {away * 1e3} mm, attempt {self.attempt + 1}")
        return Status.RUNNING
