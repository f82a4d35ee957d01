"""The joint-controller seam: legacy PI and Base Sensor Control are interchangeable under it.

A joint controller turns one tick's :class:`~autoinsert.robot.interface.RobotState`
and the desired resolver angles into servovalve voltages. It never blocks and
keeps its own state (integrators, the initial base wrench of BSC) until
:meth:`JointController.reset` starts a new motion from the current state.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .interface import RobotState, ValveCommand

__all__ = ["JointController"]


@runtime_checkable
class JointController(Protocol):
    def reset(self, state: RobotState) -> None:
        """Start from ``state`` (forget integrators; BSC takes the base wrench as its gravity reference)."""
        ...

    def step(self, state: RobotState, q_des_rad: np.ndarray) -> ValveCommand:
        """Voltages for this tick given the measured ``state`` and the desired resolver angles [rad]."""
        ...
