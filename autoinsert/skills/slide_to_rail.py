"""SlideToRail: keep the low corner on the floor and slide it across until a rail stops it."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ArmSkill
from .context import extreme_below, lowest_z

__all__ = ["SlideToRail", "BLOCKED_TICKS"]

BLOCKED_TICKS = 2  # ticks the plate must fail to follow before a rail counts as found
BACK_OFF_M = 0.002  # force-only sensing: back off a found rail by this (more than a resolver count at the plate)


class SlideToRail(ArmSkill):
    """Slide along ``-axis`` (axis 0: x, 1: y of the believed frame) until the rail there stops the plate.

    Where the floor (and, with ``keep_axes``, a rail already found: a corner
    sliding along the x rail) is not felt pushing back, the plate creeps into
    it, so it follows them. Under force-only sensing (the hydraulic arm) the
    corner instead slides ``slide_hover_m`` above the floor the corner touches
    found, clear of it and of the rails already found: a stiff, lagging,
    resolver-quantized arm pressing a surface while it slides sticks and slips
    in bursts of a hundred newtons that look like a rail. The rail is found
    when the plate stops following the slide, or when the rail pushes back
    harder than ``rail_force_n`` beyond the floor's friction for
    ``pushed_ticks``. On success the believed receptacle is shifted so that
    the rail face is where the tilted plate's outermost part below the rail
    top now is (and under force-only sensing the set-point backs off it). No
    rail within ``max_slide_m``: back to where the slide began and try again
    with a longer slide, then fail with ``lost_contact``.
    """

    def __init__(self, axis: int, keep_axes: tuple[int, ...] = (), name: str | None = None) -> None:
        super().__init__(name or f"SlideToRail{'xy'[axis].upper()}")
        self.axis = axis
        self.keep_axes = keep_axes

    def initialise(self) -> None:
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
        if not self.senses_motion:
            self._hover()
        self.phase(f"sliding towards the -{'xy'[self.axis]} rail")

    def _hover(self) -> None:
        """Raise (or lower) the commanded plate so that its lowest point is ``slide_hover_m`` above the floor."""
        assert self.receptacle is not None
        cmd = self.motion_base()
        cmd[2, 3] += self.params.slide_hover_m - lowest_z(cmd, self.receptacle)
        self.command_plate(cmd)
        self.start = cmd.copy()
        self.returning = True  # wait for the set-point to get there

    def update(self) -> Status:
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
        d = self.press((2, *self.keep_axes)) if self.senses_motion else self.clear_floor()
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
        if not self.senses_motion:  # the set-point ran on into the rail: take the push back
            away = self.motion_base()
            away[self.axis, 3] += BACK_OFF_M
            self.command_plate(away)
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
