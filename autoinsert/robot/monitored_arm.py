"""A Cartesian arm under the wrench and clock monitors, stopped at the first fault.

:class:`MonitoredArm` wraps any :class:`~autoinsert.robot.arm.CartesianArm`
(the insertion runner puts every arm under it). Each sample's contact wrench
goes through a :class:`~autoinsert.robot.monitors.ChannelMonitor` (frozen
or stuck channels: a channel at a converter's rail is stuck too) and its
clock through the overrun check; the sample's own ``faults`` (what the arm
below reports, e.g. the position layer's monitors) count as well. From the
first fault on the arm is stopped (``stop``: hydraulics off on a hydraulic
arm): it refuses no command but follows none, and every sample carries the
faults. The :class:`~autoinsert.robot.sensed_arm.SensedArm` stops itself on
what its own monitors see; this layer stops any arm on what the wrench and
the clock show.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .arm import ArmSample, CartesianArm
from .compliance import Compliance
from .monitors import ChannelMonitor, MonitorLimits

__all__ = ["MonitoredArm"]


class MonitoredArm:
    """:class:`~autoinsert.robot.arm.CartesianArm` over another, stopped at the first fault it or its monitors
    see; :attr:`faults` and :attr:`fault_tick` say which and when."""

    def __init__(self, arm: CartesianArm, limits: MonitorLimits | None = None) -> None:
        self.arm = arm
        self.limits = limits or MonitorLimits()
        # no full-scale check here: the wrench is computed, the converters' range is the bridges' (the
        # position layer checks them); a channel held at a rail is still a stuck one
        self._wrench = ChannelMonitor("wrist", None, self.limits)
        self._t_prev: float | None = None
        self.faults: tuple[str, ...] = ()
        self.fault_tick: int | None = None  # the sample tick the faults were first seen at

    def __getattr__(self, name: str) -> object:
        if name == "arm":  # not set yet (unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.arm, name)  # what the arm below offers beyond the seam (its tool_pose, for tests)

    @property
    def period_s(self) -> float:
        return self.arm.period_s

    def start(self) -> ArmSample:
        return self._watch(self.arm.start())

    def command(self, target: np.ndarray) -> None:
        if not self.faults:
            self.arm.command(target)

    def hold(self) -> None:
        self.arm.hold()

    def comply(self, compliance: Compliance | None) -> None:
        if not self.faults:
            self.arm.comply(compliance)

    def at_goal(self) -> bool:
        return bool(self.arm.at_goal())

    def stop(self, reason: str) -> None:
        if not self.faults:
            self.faults, self.fault_tick = (reason,), None
        self.arm.stop(reason)

    def tick(self) -> ArmSample:
        return self._watch(self.arm.tick())

    def _watch(self, s: ArmSample) -> ArmSample:
        seen = tuple(s.faults) + self._wrench.update(s.wrench_tool)
        if self._t_prev is not None and s.t_s - self._t_prev > self.limits.overrun_periods * self.period_s:
            seen += (f"overrun {1e3 * (s.t_s - self._t_prev):.0f} ms",)
        self._t_prev = s.t_s
        if seen and not self.faults:
            self.faults, self.fault_tick = seen, s.tick
            self.arm.stop("; ".join(seen))
        if self.faults and not s.faults:
            s = replace(s, faults=self.faults)
        return s
