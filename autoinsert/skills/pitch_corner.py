"""PitchCornerContact(ByForce): tilt the plate by a known amount, lower a low corner onto the floor, find the floor.

The plate is rolled (its +y end up) and pitched (its +x side up) so that its
(-x, -y) lower corner is the lowest point and every other part stays above the
rails' tops whatever the receptacle's tilt; it is also turned by a known yaw
so that the far end of its long edge points away from the x rail (the corner,
not the far end, then meets that rail first). The corner is lowered, well
inside the believed rails, along the believed floor normal until it touches.
Each touch is found fast, then pressed on at ``touch_speed_m_s`` until the
plate stops following: pressed to the same depth every time, its height is
known to a few micrometres. It
then touches the floor twice more, ``floor_probe_m`` along x and along y:
three corner heights give the floor's height and tilt, which the later phases
need (the heading of a tilted face against a rail depends on it). The belief
is re-based on that floor.

Under force-only sensing (the hydraulic arm) the three touches are made with
three *different* corners, (+x, -y), (-x, +y) and last the (-x, -y) one the
later phases start from, each tilted to be lowest: the arm's own orientation
error at the plate (a few degrees that GEC, a position correction, leaves)
then shows in the three believed corner heights, and the floor they give is
the floor relative to the plate as the arm believes it, which is what
levelling the plate needs.

Recovery (memory across attempts): no touch within the maximum descent, or a
touch far outside the believed floor's range (a rail top), or an implausible
tilt, backs off to the approach height, moves the corner further in and tries
again; after ``max_attempts`` it fails (``lost_contact`` or ``hung``).

:class:`PitchCornerContact` is the one-corner procedure (motion and force
sensed), :class:`PitchCornerContactByForce` the three-corner one (force
only); the tree builder picks one. The touches, their moves and the back-off
stay inside the skill (``stage``): a retry backs off from wherever the
attempt failed (any touch, or the fit of the three), waits to be up, and
starts the next attempt further in. As tree structure (a ``Retry`` over a
sequence of touches) the failed touch would stop the arm as it fails and the
restarted sequence would stop it again on the next tick, holds the skill
never made, which changes the trials' outcomes (on the kinematic simulator
a hold moves its set-point to where the plate is).
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from .base import ArmSkill, ForceOnly, MotionAndForce
from .geometry import floor_frame, lowest_corner, tilted_plate_pose

__all__ = ["PitchCornerContact", "PitchCornerContactByForce", "tilted_plate_pose"]

TOUCH_WINDOW_M = 0.022  # the floor at the corner is within this of the belief (z, roll and pitch misalignment)
MAX_FLOOR_TILT_RAD = math.radians(3.0)
LIFT_M = 0.001  # between floor touches of one corner


class _CornerTouches(ArmSkill):
    """Pitch the plate, lower a corner onto the floor, touch the floor at three points, re-base the belief."""

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name or type(self).__name__)

    def initialise(self) -> None:
        """Called by py_trees on the skill's first tick: the first attempt's approach."""
        assert self.receptacle is not None
        self.corner_P = lowest_corner(self.receptacle)
        self.attempt = 0
        self._start_attempt()

    # -- plan ------------------------------------------------------------------------------
    def _corners(self) -> list[tuple[float, float]]:
        """The (x, y) signs of the corner each touch lands, in order (the last is the one the later phases use)."""
        raise NotImplementedError

    def _approach_pose(self, signs: tuple[float, float], z_offset_m: float = 0.0) -> np.ndarray:
        """The tilted pose with corner ``signs`` lowest, ``approach_height_m`` (plus ``z_offset_m``) above the
        believed floor, inset from the believed rails on its sides; it also becomes :attr:`corner_P`."""
        assert self.receptacle is not None
        p = self.params
        sx, sy = signs
        plate = self.receptacle.plate
        self.corner_P = np.array([sx * plate.width_m / 2, sy * plate.length_m / 2, 0.0])
        more = 0.010 * self.attempt
        target = self.corner_P + np.array([-sx * (p.corner_inset_m + more), -sy * (p.corner_inset_y_m + more),
                                           p.approach_height_m + z_offset_m])
        yaw = -math.radians(p.yaw_bias_deg) if signs == (-1.0, -1.0) else 0.0
        return tilted_plate_pose(target, -sy * math.radians(p.roll_deg), -sx * math.radians(p.pitch_deg),
                                 self.corner_P, yaw)

    def _start_attempt(self) -> None:
        p = self.params
        self.approach = self._approach_pose(self._corners()[0])
        self.touches: list[np.ndarray] = []
        self.touched_corners: list[np.ndarray] = []  # which corner of the plate (plate frame) made each touch
        self.descended = 0.0
        self.max_descent = p.approach_height_m + p.max_descent_m
        self._go([self.approach], "descend")
        self.phase(f"approach, attempt {self.attempt + 1}")

    def _go(self, waypoints: list[np.ndarray], then: str) -> None:
        """Move through ``waypoints`` (free-space moves at the arm's own speed), then start stage ``then``."""
        self.waypoints = list(waypoints)
        self.after = then
        self.stage = "move"
        self.command_plate(self.waypoints.pop(0))

    def _corner(self, P: np.ndarray) -> np.ndarray:
        return P[:3, :3] @ self.corner_P + P[:3, 3]

    # -- tick ------------------------------------------------------------------------------
    def update(self) -> Status:
        """Called by py_trees on every tick the skill runs: a move's progress, one descent step, or a touch."""
        assert self.arm is not None
        if self.stage == "move":
            if self.arm.at_goal():
                if self.waypoints:
                    self.command_plate(self.waypoints.pop(0))
                else:
                    self.stage = self.after
                    self.descended = 0.0
                    self.descent_ticks = 0
                    if self.stage == "descend":
                        self.phase(f"descending onto the floor (touch {len(self.touches) + 1} of 3)")
            return Status.RUNNING
        if self.stage == "retry":
            return self._start_retry()
        P = self.plate_pose()
        fine = self.stage == "fine"
        self.descent_ticks += 1
        # a touch is the plate no longer following the step down, or (descending fast, once the averaged force
        # holds only readings taken since the last move) the floor pushing up; the slow press waits for the
        # plate to stop (the average still remembers the first contact)
        fresh = self.descent_ticks > self.params.average_window
        if self.followed(P, axis=2) is False or (not fine and fresh and self.force_B()[2] > self.params.touch_force_n):
            return self._touched(P) if fine else self._retouch(P)
        p = self.params
        if fine:
            speed = p.touch_speed_m_s
        elif self._corner(P)[2] > (self.touches[0][2] if self.touches else 0.0) + p.search_margin_z_m:
            speed = p.free_speed_m_s  # the floor cannot be this high: no contact to seek yet
        else:
            speed = p.approach_speed_m_s
        step = speed * self.dt
        self.descended += step
        if self.descended > (0.001 if fine else self.max_descent):
            return self._retry("no contact within the maximum descent", "lost_contact")
        self.step(P, np.array([0.0, 0.0, -step]))
        return Status.RUNNING

    def _retouch(self, P: np.ndarray) -> Status:
        """First contact, found fast (see the two classes)."""
        raise NotImplementedError

    def _next_touch(self, corner: np.ndarray) -> None:
        """After a touch at ``corner`` (fewer than three so far): move on to where the next one starts."""
        raise NotImplementedError

    def _touched(self, P: np.ndarray) -> Status:
        self.hold()
        corner = self._corner(P)
        self.touches.append(corner)
        self.touched_corners.append(self.corner_P.copy())
        if len(self.touches) < 3:
            self._next_touch(corner)
            return Status.RUNNING
        T = floor_frame(self._floor_points())
        tilt = math.acos(min(1.0, T[2, 2]))
        if tilt > MAX_FLOOR_TILT_RAD:
            return self._retry(f"the floor seems tilted {math.degrees(tilt):.1f} deg: not the floor", "hung")
        self.set_belief(self.belief @ T)
        self.phase(f"floor found: {self.touches[0][2] * 1e3:+.1f} mm from belief, tilted {math.degrees(tilt):.2f} deg")
        return Status.SUCCESS

    def _floor_points(self) -> np.ndarray:
        """The three floor points the plane is fitted through (see the two classes)."""
        raise NotImplementedError

    def _retry(self, why: str, mode: str) -> Status:
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail(mode, why)
        self.phase(f"backing off: {why}")
        P = self.motion_base()
        up = P.copy()
        up[2, 3] = max(up[2, 3], P[2, 3] + 0.015)
        self.command_plate(up)
        self.waypoints = []
        self.after = "retry"
        self.stage = "move"
        return Status.RUNNING

    def _start_retry(self) -> Status:
        self._start_attempt()
        return Status.RUNNING


class PitchCornerContact(MotionAndForce, _CornerTouches):
    """Pitch the plate, lower its (-x, -y) corner onto the floor, touch the floor there and ``floor_probe_m``
    along x and along y, re-base the belief on the plane through the three touches.

    Each touch is found fast (the plate stops following, or the floor pushes
    up), then pressed on at ``touch_speed_m_s`` until the plate stops
    following: pressed to the same depth every time, its height is known to a
    few micrometres. Between touches the corner lifts ``LIFT_M`` and moves over.
    """

    def _corners(self) -> list[tuple[float, float]]:
        return [(-1.0, -1.0)] * 3

    def _retouch(self, P: np.ndarray) -> Status:
        """First contact, found fast: go on pressing slowly until the plate stops, for a repeatable height."""
        corner = self._corner(P)
        if not self.touches and abs(corner[2]) > TOUCH_WINDOW_M:
            self.hold()
            return self._retry(f"touched {corner[2] * 1e3:+.1f} mm from the believed floor (a rail top?)", "hung")
        self.stage = "fine"
        self.descended = 0.0
        self._last_step = None
        return Status.RUNNING

    def _next_touch(self, corner: np.ndarray) -> None:
        d = self.params.floor_probe_m
        nxt = self.touches[0] + (np.array([d, 0.0, 0.0]) if len(self.touches) == 1 else np.array([0.0, d, 0.0]))
        up = self.motion_base()
        up[2, 3] += LIFT_M
        over = up.copy()
        over[:2, 3] += nxt[:2] - corner[:2]
        self.max_descent = LIFT_M + 0.010  # the floor's tilt cannot put the next touch further down
        self._go([up, over], "descend")

    def _floor_points(self) -> np.ndarray:
        """The three touches themselves."""
        return np.array(self.touches)


class PitchCornerContactByForce(ForceOnly, _CornerTouches):
    """Touch the floor with three corners, (+x, -y), (-x, +y) and last (-x, -y), each tilted to be lowest, and
    re-base the belief on the floor relative to the plate as the arm believes it.

    The arm's own orientation error at the plate (a few degrees that GEC, a
    position correction, leaves) shows in the three believed corner heights,
    and the floor they give is the floor relative to the plate as the arm
    believes it, which is what levelling the plate needs. A touch is where the
    push was felt (a lagging arm cannot press on to a repeatable depth); each
    must be within ``TOUCH_WINDOW_M`` of the believed floor.
    """

    def _corners(self) -> list[tuple[float, float]]:
        return [(1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]

    def _retouch(self, P: np.ndarray) -> Status:
        """Contact: the touch is where the push was felt (unless far from the believed floor: a rail top)."""
        corner = self._corner(P)
        if abs(corner[2]) > TOUCH_WINDOW_M:
            self.hold()
            return self._retry(f"touched {corner[2] * 1e3:+.1f} mm from the believed floor (a rail top?)", "hung")
        return self._touched(P)

    def _next_touch(self, corner: np.ndarray) -> None:
        up = self.motion_base()
        up[2, 3] += self.params.approach_height_m
        nxt = self._approach_pose(self._corners()[len(self.touches)], self.touches[0][2])
        self.max_descent = self.params.approach_height_m + TOUCH_WINDOW_M
        self._go([up, nxt], "descend")

    def _floor_points(self) -> np.ndarray:
        """The believed heights placed at the corners' own plate coordinates (about their common offset).

        Each height then reads the floor *plus* the arm's orientation error at
        that corner's lever, and a plane over the plate's own coordinates is
        the tilt at which the plate, as the arm believes it, stands level (to
        first order, exactly when the three touches were made with the plate
        at the same place; the insets differ by a few centimetres, which with
        a 1 degree floor costs a fraction of a millimetre).
        """
        q = np.array(self.touches)
        c = np.array(self.touched_corners)
        offset = np.mean(q[:, :2] - c[:, :2], axis=0)
        return np.column_stack([c[:, :2] + offset, q[:, 2]])
