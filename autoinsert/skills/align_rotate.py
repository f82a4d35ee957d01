"""Align: find the x rail's heading by contact, the receptacle's heading with it (then rotate into place).

:class:`SquareToRail` turns the plate about the vertical through the point
where its -x face touches the x rail (the corner end, thanks to the approach
yaw bias), swinging the far part of the edge towards the rail until the rail
stops the turn. The face then lies against the rail's top edge along its
length, which fixes the receptacle's heading far better than positioning can
(c/L = 1 mrad at 1 mm): the heading of the line where the tilted face meets
the rail-top plane, known exactly once the floor is known, is the rail's.
Under force-only sensing the ``SquareToRailByTouches`` phase (a sequence,
:func:`autoinsert.trees.phases.square_to_rail`) touches the rail with two
parts of the face instead (:class:`TouchRail` 1 and 2) and takes the line
through the touches (:class:`FitRailLine`).

The receptacle is then located in every degree of freedom by contact (floor
height and tilt from the corner touches, the x rail and the heading from the
squared edge, the y rail from the slide along the x rail), and the
``RotateIntoPlace`` phase (:mod:`.rotate_into_place`) turns the plate level
into place.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from .base import ForceOnly, MotionAndForce, PhaseStep, Z
from .geometry import extreme_below, extreme_point_below, face_heading, lowest_corner, pivot, points_below
from .rotate_into_place import (LevelOverSeat, LiftOffRails, LiftOffRailsByForce, LowerIntoOpening,
                                LowerIntoOpeningByForce, SettleAgainstRail, SettleAgainstRailByForce)
from .slide_to_rail import BACK_OFF_M, BLOCKED_TICKS

__all__ = ["SquareToRail", "TouchRail", "FitRailLine", "LiftOffRails", "LiftOffRailsByForce", "LevelOverSeat",
           "LowerIntoOpening", "LowerIntoOpeningByForce", "SettleAgainstRail", "SettleAgainstRailByForce"]

RELIEVE_M = 0.00005  # lift off a pressed contact before turning
FAR_CONTACT_M = 0.10  # a squared edge touches the rail this far along from the corner, at least


class SquareToRail(MotionAndForce):
    """Turn about the x-rail contact until the far part of the long edge meets the rail; the face then lies along it.

    It relieves the floor's push (a corner pressed to its limit would stop
    the smallest turn that lowers it), turns about the touching part of the
    face nearest the corner until the plate stops following the turn, and
    confirms that it is the far part of the edge on the rail (the x force
    acting well along it); a turn stopped by anything else relieves a little
    more and turns on, up to three times (then ``jammed``). These stages stay
    inside the skill: confirming can send it back to relieving, a loop, not a
    sequence, and they run within a tick or two of each other.
    """

    def __init__(self, name: str = "SquareToRail") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        """Called by py_trees on the skill's first tick: relieve the floor's push before the turn."""
        self.turned = 0.0
        self.blocked = 0
        self.pushed = 0
        self.unexpected = 0
        self._last_step = None
        self.pivot_B: np.ndarray | None = None
        self.phase("squaring the long edge against the x rail")
        # relieve the floor first: a corner pressed to its limit would stop the smallest turn that lowers it
        up = self.plate_pose()
        up[2, 3] += RELIEVE_M
        self.command_plate(up)
        self.stage = "relieve"

    def update(self) -> Status:
        """Called by py_trees on every tick the skill runs: one turn step, or a stage change, or the verdict."""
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
        assert self.receptacle is not None and self.pivot_B is not None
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


class _Touches:
    """The plan the touches share (their phase's context): where they start from, about what they turn, how far,
    and the touches found so far (believed frame)."""

    def __init__(self, home: np.ndarray, about: np.ndarray, half_span: float, turns: list[float]) -> None:
        self.home = home
        self.about = about
        self.half_span = half_span
        self.turns = turns
        self.points: list[np.ndarray] = []


_PLAN = "rail touches"


class TouchRail(ForceOnly, PhaseStep):
    """Touch the x rail with one part of the -x face: move over (backed off, turned), slide in until the rail
    pushes back for ``pushed_ticks``, back off ``BACK_OFF_M``.

    The first touch (``touch`` 0) plans both: from where the slide that found
    the rail left the set-point (home), the plate as it is (the approach's yaw
    bias turned the face's far end away from the rail, so its corner end meets
    it), then turned back ``square_turn_deg`` about the middle of the face's
    part below the rail top (its far end meets it). A turn the wrist cannot
    make (its pitch joint is near its limit over this receptacle) is tried at
    half, then a quarter. No push within the search distance: ``lost_contact``.
    """

    def __init__(self, touch: int, name: str | None = None) -> None:
        super().__init__(name or f"TouchRail {touch + 1}")
        self.touch = touch

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: (plan the touches, then) move over to where it starts."""
        super().initialise()
        if self.touch == 0 or _PLAN not in self.context.values:
            self._plan()
        self.plan: _Touches = self.context.values[_PLAN]
        self._go_to_touch()
        self.phase(f"touching the x rail ({self.touch + 1} of {len(self.plan.turns)})")

    def _plan(self) -> None:
        assert self.receptacle is not None
        home = self.motion_base()  # backed off the rail by the slide that found it
        span = extreme_point_below(home, self.receptacle, 1, 1.0, self.receptacle.rail_m)  # -x face's far end
        corner = home[:3, :3] @ lowest_corner(self.receptacle) + home[:3, 3]
        far_y = float(span[0, 1]) if span is not None else corner[1] + 0.2
        about = np.array([corner[0], (corner[1] + far_y) / 2, corner[2]])
        turns = [0.0, math.radians(self.params.square_turn_deg)]  # the approach's yaw bias puts the corner end first
        self.context.values[_PLAN] = _Touches(home, about, abs(far_y - corner[1]) / 2, turns)

    def _touch_pose(self, turn: float) -> np.ndarray:
        T = pivot(self.plan.home, self.plan.about, Z, turn)
        T[0, 3] += abs(turn) * self.plan.half_span  # the end the turn brings nearer the rail stays as far as before
        return T

    def _go_to_touch(self) -> None:
        """Move (backed off the rail, turned for this touch) to where the touch starts."""
        turns = self.plan.turns
        k = self.touch
        for scale in (1.0, 0.5, 0.25):
            if self.try_command_plate(self._touch_pose(turns[k] * scale)):
                turns[k] *= scale
                break
        else:
            self.command_plate(self._touch_pose(turns[k]))  # refused again: the workspace guard fails the tree
        self.stage, self.pushed, self.travel = "over", 0, 0.0

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: wait for a move, one slide step, or the push felt."""
        if self.taking_over():
            return Status.RUNNING
        assert self.receptacle is not None and self.arm is not None
        p = self.params
        P = self.plate_pose()
        if self.stage in ("over", "away"):
            if not self.arm.at_goal():
                return Status.RUNNING
            if self.stage == "away":
                return Status.SUCCESS
            self.stage = "touch"
            return Status.RUNNING
        self.pushed = self.pushed + 1 if self.pushback_n(0) > p.rail_force_n else 0
        if self.pushed >= p.pushed_ticks:
            touch = self._face_point(P, far=self.plan.turns[self.touch] > 0)
            if touch is None:
                return self.fail("lost_contact", "no part of the plate is below the rail top to touch it with")
            self.plan.points.append(touch)
            away = self.motion_base()
            away[0, 3] += BACK_OFF_M
            self.command_plate(away)
            self.stage = "away"
            return Status.RUNNING
        self.travel += p.slide_speed_m_s * self.dt
        if self.travel > BACK_OFF_M + p.square_search_m + self._extra_m():
            return self.fail("lost_contact", f"the x rail was not met at touch {self.touch + 1} along it")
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
        return 2.0 * math.radians(self.params.square_turn_deg) * self.plan.half_span + 0.02


class FitRailLine(PhaseStep):
    """The rail is the line through the touches: turn and shift the belief onto it, then go back home.

    Two different parts of the plate, whose believed positions carry the
    arm's orientation error at their own lever arms, give the rail's heading
    relative to the plate as the arm believes it: the heading the plate has
    to be turned to. Home (where the touches started) is kept where it is in
    the base frame.
    """

    def __init__(self, name: str = "FitRailLine") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: fit the line, move the belief onto it, command home."""
        super().initialise()
        assert self.receptacle is not None
        plan: _Touches = self.context.values[_PLAN]
        q = np.array(plan.points)
        slope = np.polyfit(q[:, 1], q[:, 0], 1)[0]  # x along the rail as a function of y
        psi = math.atan(-slope)  # positive: the rail's +y end towards -x
        c = q.mean(axis=0)
        B = self.belief @ pivot(np.eye(4), c, Z, psi)
        shift = np.zeros(3)
        shift[0] = c[0] + self.receptacle.opening_m[0] / 2  # the touches' centre lies on the rail face
        B = B.copy()
        B[:3, 3] += B[:3, :3] @ shift
        home_base = self.belief @ plan.home  # the home pose, kept where it is in the base frame
        self.set_belief(B)
        plan.home = np.linalg.inv(B) @ home_base
        self.command_plate(plan.home)
        self.phase(f"x rail located by touches {np.linalg.norm(q[1] - q[0]) * 1e3:.0f} mm apart: heading "
                   f"{math.degrees(psi):+.3f} deg from belief")

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: success once the arm is back home."""
        if self.taking_over():
            return Status.RUNNING
        assert self.arm is not None
        return Status.SUCCESS if self.arm.at_goal() else Status.RUNNING
