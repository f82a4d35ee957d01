"""RotateIntoPlace, as tree structure: lift off the rails, level over the seat, lower in, settle into the corner.

The earlier phases have the receptacle located in every degree of freedom
by contact. Rotating the tilted plate down about its corner while it is in
the rails would sweep its far bottom edge about 25.4^2 / (2 * 381) = 0.85 mm
past its seated footprint, nearly the whole 1 mm clearance; so the phase is
a ``Sequence`` (``RotateIntoPlace``, built by
:func:`autoinsert.trees.phases.rotate_into_place`) of these steps:

1. :class:`LiftOffRails`: straight up ``LIFT_FIRST_M``, so that the faces
   leaning over the rails' edges come away from them;
2. :class:`LevelOverSeat`: up and level at once, square in the located
   frame, to ``lift_clearance_m`` above the rail tops over the seat;
3. :class:`LowerIntoOpening`: lower until the floor (or a rail's edge) stops
   the plate; hung on an edge, lift, move ``seat_step_m`` away from the side
   that touched and lower again, up to ``max_attempts`` (then ``hung``);
4. :class:`SettleAgainstRail` -x, then -y: slide on the floor into the
   rails' corner, to be sure they are where the belief says (not met within
   the clearance: ``lost_contact``).

A free-space move blocked for ``STALL_TICKS`` fails ``jammed``. The steps
hand over as the stage machine they replace did (:class:`~.base.PhaseStep`):
the step that starts in the tick another one succeeded issues its command
and decides on the next sample. The hung landing's retry stays inside
:class:`LowerIntoOpening`: as a ``Retry`` over levelling and lowering, the
lift back over the seat would start a tick later than it always has (a retry
restarts its child on the next tick), which changes the trials' outcomes.

Each step whose decisions depend on how contact is sensed comes in two
classes; the tree builder picks them (:data:`autoinsert.skills.SENSING_VARIANTS`).
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from .base import ForceOnly, MotionAndForce, PhaseStep
from .geometry import lowest_z
from .slide_to_rail import BLOCKED_TICKS

__all__ = ["LiftOffRails", "LiftOffRailsByForce", "LevelOverSeat", "LowerIntoOpening", "LowerIntoOpeningByForce",
           "SettleAgainstRail", "SettleAgainstRailByForce", "STALL_TICKS", "LIFT_FIRST_M"]

STALL_TICKS = 50  # a free-space move that has not progressed for this long is blocked
LIFT_FIRST_M = 0.008


class _SeatingStep(PhaseStep):
    """What the steps share: free-space moves that fail ``jammed`` when blocked, and the seat pose."""

    def _start_move(self, target: np.ndarray) -> None:
        self.stall = 0
        self.last_P: np.ndarray | None = None
        self.target = target
        self.command_plate(target)

    def _blocked(self, P: np.ndarray) -> bool:
        """The move has not progressed for more than ``STALL_TICKS`` (the plate now at ``P``)."""
        moved = self.last_P is None or np.max(np.abs(P - self.last_P)) > 1e-7
        self.stall = 0 if moved else self.stall + 1
        self.last_P = P
        return self.stall > STALL_TICKS

    def _moving(self, P: np.ndarray) -> Status | None:
        """One tick of a free-space move: None once the arm is at its goal, else RUNNING (or ``jammed``)."""
        assert self.arm is not None
        if self.arm.at_goal():
            return None
        if self._blocked(P):
            return self.fail("jammed", "a free-space move was blocked")
        return Status.RUNNING

    def _seat(self, offset: np.ndarray, height_m: float) -> np.ndarray:
        """The level, square plate pose (believed frame) over the seat, moved by ``offset`` (x, y), ``height_m`` up."""
        T = np.eye(4)
        T[:2, 3] = offset
        T[2, 3] = height_m
        return T


class _Lift(_SeatingStep):
    def __init__(self, name: str | None = None) -> None:
        super().__init__(name or type(self).__name__)

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: command the plate straight up from where it is."""
        super().initialise()
        assert self.receptacle is not None
        up = self.motion_base()
        up[2, 3] += LIFT_FIRST_M  # straight up first: the faces leaning over the rails' edges come away from them
        self._start_move(up)
        self.phase("lifting off the rails' edges")

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: success once the arm is up."""
        if self.taking_over():
            return Status.RUNNING
        P = self.plate_pose()
        return self._moving(P) or Status.SUCCESS


class LiftOffRails(MotionAndForce, _Lift):
    """Lift the plate straight up ``LIFT_FIRST_M`` from where it is measured to be: off the rails' edges."""


class LiftOffRailsByForce(ForceOnly, _Lift):
    """Lift the plate straight up ``LIFT_FIRST_M`` from where it was last commanded: off the rails' edges."""


class LevelOverSeat(_SeatingStep):
    """Up and level at once, square in the located frame, to just above the rail tops over the seat."""

    def __init__(self, name: str = "LevelOverSeat") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: command the level pose over the seat."""
        super().initialise()
        assert self.receptacle is not None
        self._start_move(self._seat(np.zeros(2), self.receptacle.rail_m + self.params.lift_clearance_m))
        self.phase("turning level and square over the seat")

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: success once the arm is there."""
        if self.taking_over():
            return Status.RUNNING
        P = self.plate_pose()
        return self._moving(P) or Status.SUCCESS


class _Lower(_SeatingStep):
    """Lower the level plate into the opening until something stops it; on the floor, succeed."""

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name or type(self).__name__)

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: the first attempt, straight down from over the seat."""
        super().initialise()
        self.attempt = 0
        self.offset = np.zeros(2)
        self._lowering()

    def _lowering(self) -> None:
        self.stage = "lower"
        self.armed = False
        self._last_step = None
        self.phase("lowering into the opening")

    def _landed_now(self, P: np.ndarray, Fz: float) -> bool:
        """Has the descent met something (the plate at ``P``, the averaged vertical force ``Fz``)?"""
        raise NotImplementedError

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: one step down, or a landing, or the move back over
        the seat after a hung one."""
        if self.taking_over():
            return Status.RUNNING
        assert self.arm is not None and self.receptacle is not None
        P = self.plate_pose()
        Fz = self.force_B()[2]
        if self.stage == "move":  # back over the seat, moved away from the edge it hung on
            status = self._moving(P)
            if status is None and self._off_the_edge(Fz):
                self._lowering()
                return Status.RUNNING
            return status or Status.RUNNING
        if self._landed_now(P, Fz):
            return self._landed(P)
        z = lowest_z(P, self.receptacle)
        if z < -0.005:
            return self.fail("lost_contact", "lowered past the floor without touching it")
        self.step(P, np.array([0.0, 0.0, -self._descent_speed(z) * self.dt]))
        return Status.RUNNING

    def _descent_speed(self, z: float) -> float:
        """The lowering's speed with the lowest point ``z`` above the floor: free until 3 mm above it (nothing to
        meet before the floor)."""
        return self.params.approach_speed_m_s if z < 0.003 else self.params.free_speed_m_s

    def _off_the_edge(self, Fz: float) -> bool:
        """May the next descent start, the move back over the seat done (``Fz``: the averaged vertical push)?"""
        return True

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
            return Status.SUCCESS
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail("hung", f"stopped {z * 1e3:.1f} mm above the floor: on a rail's edge")
        r = self._where_pushed(P)
        away = np.zeros(2)
        k = int(np.argmax(np.abs(r) / np.array([self.receptacle.plate.width_m, self.receptacle.plate.length_m])))
        away[k] = -math.copysign(self.params.seat_step_m, r[k])
        self.offset = self.offset + away
        self.stage = "move"
        self._start_move(self._seat(self.offset, self.receptacle.rail_m + self.params.lift_clearance_m))
        self.phase(f"hung {z * 1e3:.1f} mm up: lifting, moving {away * 1e3} mm, attempt {self.attempt + 1}")
        return Status.RUNNING


class LowerIntoOpening(MotionAndForce, _Lower):
    """Lower the level plate into the opening until it stops following or the floor pushes up; hung on a rail's
    edge (stopped above the floor), lift, step away from it and lower again."""

    def _landed_now(self, P: np.ndarray, Fz: float) -> bool:
        return self.followed(P, axis=2) is False or Fz > 1.0 * self.params.touch_force_n


class LowerIntoOpeningByForce(ForceOnly, _Lower):
    """Lower the level plate into the opening until the floor pushes up; hung on a rail's edge, lift, step away
    from it and lower again.

    A landing at the touch force counts once the push of the last one has died
    away (the hydraulic arm lets go slowly: a fresh descent would "land" on the
    old push at once); a push three times as hard counts at any time.
    """

    def _landed_now(self, P: np.ndarray, Fz: float) -> bool:
        p = self.params
        self.armed = self.armed or Fz < 0.5 * p.touch_force_n
        return bool(Fz > (1.0 if self.armed else 3.0) * p.touch_force_n)

    def _descent_speed(self, z: float) -> float:
        """Slow from 3 mm above the rail tops: the believed plate may be a rail's edge away from the opening, and
        a landing at the free speed overshoots the arm's lag into a push of a hundred newtons."""
        assert self.receptacle is not None
        near = z < self.receptacle.rail_m + 0.003
        return self.params.approach_speed_m_s if near else self.params.free_speed_m_s

    def _off_the_edge(self, Fz: float) -> bool:
        """Only once the push on the edge has died: the set-point's move up ends long before the hydraulic arm
        lets go, and a descent that starts on the old push "lands" at once."""
        return bool(Fz < 0.5 * self.params.touch_force_n)


class _Settle(_SeatingStep):
    """Slide along ``-axis`` on the floor until the rail there stops the plate (axis 0: x, 1: y, believed)."""

    def __init__(self, axis: int, name: str | None = None) -> None:
        super().__init__(name or f"{type(self).__name__} -{'xy'[axis]}")
        self.axis = axis

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: the slide starts where the plate is."""
        super().initialise()
        self.blocked = 0
        self.pushed = 0
        self.start = self.plate_pose()
        self._last_step = None
        self.phase("on the floor: settling into the rails' corner" if self.axis == 0 else
                   "settling against the -y rail")

    def _rail_met(self, P: np.ndarray) -> bool:
        raise NotImplementedError

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: one slide step, or the rail met (success)."""
        if self.taking_over():
            return Status.RUNNING
        assert self.receptacle is not None
        p = self.params
        P = self.plate_pose()
        axis = self.axis
        if self._rail_met(P):
            self.hold()
            if axis == 1:
                self.phase("in place: on the floor, in the rails' corner")
            return Status.SUCCESS
        if abs(P[axis, 3] - self.start[axis, 3]) > self.receptacle.clearance_m + 0.002:
            return self.fail("lost_contact", f"the -{'xy'[axis]} rail is not where the plate found it")
        d = self.press((2, 0) if axis == 1 else (2,))
        d[axis] = -p.slide_speed_m_s * self.dt * 0.2
        self.step(P, d)
        return Status.RUNNING


class SettleAgainstRail(MotionAndForce, _Settle):
    """Slide on the floor along ``-axis`` until the rail stops the plate following (the -y slide keeps the -x
    rail touched)."""

    def _rail_met(self, P: np.ndarray) -> bool:
        self.blocked = self.blocked + 1 if self.followed(P, axis=self.axis) is False else 0
        return self.blocked >= BLOCKED_TICKS


class SettleAgainstRailByForce(ForceOnly, _Settle):
    """Slide on the floor along ``-axis`` until the rail pushes back harder than ``rail_force_n`` (beyond the
    floor's friction) for ``pushed_ticks``."""

    def _rail_met(self, P: np.ndarray) -> bool:
        self.pushed = self.pushed + 1 if self.pushback_n(self.axis) > self.params.rail_force_n else 0
        return self.pushed >= self.params.pushed_ticks
