"""SlideToRail: keep the low corner in light contact and slide it across the floor until a rail stops it."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ArmSkill
from .context import extreme_below

__all__ = ["SlideToRail", "regulate"]

TICK_S = 0.01
MAX_CORRECTION_M = 0.0002  # per tick, along a force-regulated axis


def regulate(force_n: float, target_n: float, gain_m_per_ns: float = 1e-3) -> float:
    """Set-point correction [m] this tick that brings a contact force towards ``target_n``.

    Positive when the force is too large (move away from the surface). Clipped
    so that a noisy reading never jerks the strong arm.
    """
    return float(np.clip(gain_m_per_ns * (force_n - target_n) * TICK_S, -MAX_CORRECTION_M, MAX_CORRECTION_M))


class SlideToRail(ArmSkill):
    """Slide along ``-axis`` (axis 0: x, 1: y of the believed frame) until the rail there pushes back.

    Light contact is kept with the floor and, with ``keep_axes``, with rails
    already found (a corner sliding along the x rail keeps pressing it). On
    success the believed receptacle is shifted so that the rail face is where
    the tilted plate's outermost part below the rail top now is.
    """

    def __init__(self, axis: int, keep_axes: tuple[int, ...] = (), name: str | None = None) -> None:
        super().__init__(name or f"SlideToRail{'xy'[axis].upper()}")
        self.axis = axis
        self.keep_axes = keep_axes

    def initialise(self) -> None:
        self.cmd = self.plate_pose()
        self.start = self.cmd[:3, 3].copy()
        self.pushed = 0
        self.attempt = 0
        self.phase(f"sliding towards the -{'xy'[self.axis]} rail")

    def update(self) -> Status:
        p = self.params
        F = self.force_B()
        if F[self.axis] > p.rail_force_n:
            self.pushed += 1
            if self.pushed >= 5:
                return self._found()
        else:
            self.pushed = 0
        travelled = abs(self.cmd[self.axis, 3] - self.start[self.axis])
        if travelled > p.max_slide_m:
            return self._retry()
        step = np.zeros(3)
        if self.pushed == 0:
            step[self.axis] = -p.slide_speed_m_s * TICK_S
        step[2] = regulate(F[2], p.light_force_n)
        for k in self.keep_axes:
            step[k] = regulate(F[k], p.light_force_n)
        self.cmd[:3, 3] += step
        self.command_plate(self.cmd)
        return Status.RUNNING

    def _found(self) -> Status:
        assert self.receptacle is not None
        P = self.plate_pose()
        extent = extreme_below(P, self.receptacle, self.axis, -1.0, self.receptacle.rail_m)
        face = -self.receptacle.opening_m[self.axis] / 2
        shift = np.zeros(3)
        shift[self.axis] = extent - face
        B = self.belief.copy()
        B[:3, 3] += B[:3, :3] @ shift
        self.set_belief(B)
        self.phase(f"rail found ({shift[self.axis] * 1e3:+.1f} mm from belief)")
        return Status.SUCCESS

    def _retry(self) -> Status:
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail("lost_contact", f"no rail within {self.params.max_slide_m * 1e3:.0f} mm")
        self.cmd[:3, 3] = self.start.copy()  # back to where the slide began, and go again
        self.command_plate(self.cmd)
        return Status.RUNNING
