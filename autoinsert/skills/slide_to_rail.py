"""Slide the low corner across until a rail stops it: :class:`SlideToRail` on the floor, :class:`SlideToRailByForce`
hovering over it."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ArmSkill, ForceOnly, MotionAndForce
from .geometry import extreme_below, lowest_z

__all__ = ["SlideToRail", "SlideToRailByForce", "BLOCKED_TICKS", "BACK_OFF_M"]

BLOCKED_TICKS = 2  # ticks the plate must fail to follow before a rail counts as found
BACK_OFF_M = 0.002  # force-only sensing: back off a found rail by this (more than a resolver count at the plate)


class _Slide(ArmSkill):
    """What both slides share: slide along ``-axis`` until the rail pushes back (or the plate stops following).

    A rail is met when the plate stops following the slide (where that can be
    told) or when the rail pushes back harder than ``rail_force_n`` beyond the
    floor's friction for ``pushed_ticks``. On success the believed receptacle
    is shifted so that the rail face is where the tilted plate's outermost
    part below the rail top now is. No rail within ``max_slide_m``: back to
    where the slide began and try again with a longer slide, then fail with
    ``lost_contact``. Going back to the start (or to the hover height) is a
    wait inside the skill (``returning``): it is the retry of one slide, not a
    stage a reviewer needs apart.
    """

    def __init__(self, axis: int, keep_axes: tuple[int, ...] = (), name: str | None = None) -> None:
        super().__init__(name or f"{type(self).__name__}{'xy'[axis].upper()}")
        self.axis = axis
        self.keep_axes = keep_axes

    def initialise(self) -> None:
        """Called by py_trees on the slide's first tick (and on each retry by a Retry decorator): where the slide
        starts, how far it may go fast."""
        assert self.receptacle is not None
        self.start = self.plate_pose()
        # how far the believed rail is: the slide is fast until the rail could be within the search margin
        gap = extreme_below(self.start, self.receptacle, self.axis, -1.0, self.receptacle.rail_m) + \
            self.receptacle.opening_m[self.axis] / 2
        margin = (self.params.search_margin_x_m, self.params.search_margin_y_m)[self.axis]
        self.free_m = gap - margin if np.isfinite(gap) else 0.0
        self.attempt = 0
        self.blocked = 0
        self.pushed = 0
        self.returning = False
        self._last_step = None
        self._begin()
        self.phase(f"sliding towards the -{'xy'[self.axis]} rail")

    def _begin(self) -> None:
        """What the slide does before its first step (nothing, on the floor)."""

    def _creep(self) -> np.ndarray:
        """The step across the slide (believed frame): how the slide keeps to the floor."""
        raise NotImplementedError

    def _met(self, P: np.ndarray) -> None:
        """After the rail was met and the belief shifted onto it."""

    def update(self) -> Status:
        """Called by py_trees on every tick the slide runs: one slide step, or the rail met (success), or a retry."""
        p = self.params
        P = self.plate_pose()
        if self.returning:
            if self.arm is not None and self.arm.at_goal():
                self.returning = False
                self._last_step = None
            return Status.RUNNING
        f = self.followed(P, axis=self.axis)
        self.blocked = self.blocked + 1 if f is False else 0
        self.pushed = self.pushed + 1 if self.pushback_n(self.axis) > p.rail_force_n else 0
        if self.blocked >= BLOCKED_TICKS or self.pushed >= p.pushed_ticks:
            return self._found(P)
        if abs(P[self.axis, 3] - self.start[self.axis, 3]) > p.max_slide_m * (1.0 + 0.5 * self.attempt):
            return self._retry()
        d = self._creep()
        far = self.attempt == 0 and abs(P[self.axis, 3] - self.start[self.axis, 3]) < self.free_m
        d[self.axis] = -(p.free_speed_m_s if far else p.slide_speed_m_s) * self.dt
        self.step(P, d)
        return Status.RUNNING

    def _found(self, P: np.ndarray) -> Status:
        assert self.receptacle is not None
        self.hold()
        extent = extreme_below(P, self.receptacle, self.axis, -1.0, self.receptacle.rail_m)
        face = -self.receptacle.opening_m[self.axis] / 2
        shift = np.zeros(3)
        shift[self.axis] = extent - face
        B = self.belief.copy()
        B[:3, 3] += B[:3, :3] @ shift
        self.set_belief(B)
        self._met(P)
        self.phase(f"rail found ({shift[self.axis] * 1e3:+.1f} mm from belief)")
        return Status.SUCCESS

    def _retry(self) -> Status:
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail("lost_contact", f"no -{'xy'[self.axis]} rail within the maximum slide")
        self.phase(f"no rail yet: back to the start, attempt {self.attempt + 1}")
        self.command_plate(self.start)
        self.returning = True
        return Status.RUNNING


class SlideToRail(MotionAndForce, _Slide):
    """Keep the low corner on the floor and slide it along ``-axis`` (0: x, 1: y, believed) until the rail stops it.

    Where the floor (and, with ``keep_axes``, a rail already found: a corner
    sliding along the x rail) is not felt pushing back, the plate creeps into
    it, so it follows them. The rail is found when the plate stops following
    the slide, or pushes back (see :class:`_Slide`).
    """

    def _creep(self) -> np.ndarray:
        return self.press((2, *self.keep_axes))


class SlideToRailByForce(ForceOnly, _Slide):
    """Slide the low corner along ``-axis`` hovering ``slide_hover_m`` over the floor until the rail pushes back.

    Under force-only sensing a stiff, lagging, resolver-quantized arm pressing
    a surface while it slides sticks and slips in bursts of a hundred newtons
    that look like a rail: so the corner slides clear of the floor the corner
    touches found (and of the rails already found), rising while the floor is
    felt pushing up, and the rail is found by its push alone. The set-point,
    run on into the rail, then backs off it by ``BACK_OFF_M``.
    """

    def _begin(self) -> None:
        """Raise (or lower) the commanded plate so that its lowest point is ``slide_hover_m`` above the floor."""
        assert self.receptacle is not None
        cmd = self.motion_base()
        cmd[2, 3] += self.params.slide_hover_m - lowest_z(cmd, self.receptacle)
        self.command_plate(cmd)
        self.start = cmd.copy()
        self.returning = True  # wait for the set-point to get there

    def _creep(self) -> np.ndarray:
        return self.clear_floor()

    def _met(self, P: np.ndarray) -> None:
        """The set-point ran on into the rail: take the push back."""
        away = self.motion_base()
        away[self.axis, 3] += BACK_OFF_M
        self.command_plate(away)
