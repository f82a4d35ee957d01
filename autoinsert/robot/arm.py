"""The Cartesian-arm seam the skills command: the position layer with its wrist sensor, or the kinematic sim.

Each :meth:`CartesianArm.tick` is one 10 ms control period and returns an
:class:`ArmSample`: where the arm believes its tool is and the contact wrench
the wrist sensor measured (zeroed and gravity-compensated, one reading, with
its per-reading noise). Nothing above this seam knows which backend it has.

The implementations: :class:`autoinsert.robot.sensed_arm.SensedArm` (the
position layer and the calibrated wrist sensor over any robot interface: the
pybullet testbed, the VME emulator or the real arm) and the kinematic
simulator's ``KinematicSim``. :class:`TargetError` is part of the contract:
``command`` raises it for a pose the arm cannot reach, before any motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .compliance import Compliance

__all__ = ["ArmSample", "CartesianArm", "TargetError"]


class TargetError(ValueError):
    """A commanded pose is outside the workspace or the joint limits; refused before any motion."""


@dataclass(frozen=True)
class ArmSample:
    """One tick as the skills see it.

    - ``tool_pose``: the arm's estimate of the tool pose (4x4, base frame).
    - ``wrench_tool``: contact wrench on the plate [Fx Fy Fz Mx My Mz] (N, Nm) in tool
      axes about the tool origin, one reading (not averaged).
    - ``wrench_std``: per-reading standard deviation of each channel (same units).
    - ``faults``: hardware faults the arm reports this tick.
    - ``refused``: why the arm stopped short of its goal on the way to it (a pose out of reach: the
      straight line to an accepted goal crossed a joint limit), or "".
    """

    t_s: float
    tick: int
    tool_pose: np.ndarray
    wrench_tool: np.ndarray
    wrench_std: np.ndarray
    faults: tuple[str, ...] = field(default_factory=tuple)
    refused: str = ""


@runtime_checkable
class CartesianArm(Protocol):
    @property
    def period_s(self) -> float: ...

    def start(self) -> ArmSample:
        """Begin: read the sensors, hold the current pose."""
        ...

    def command(self, target: np.ndarray) -> None:
        """Set the goal tool pose (4x4, base frame); refused (TargetError) if out of reach."""
        ...

    def hold(self) -> None:
        """Stop where the set-point is now."""
        ...

    def comply(self, compliance: "Compliance | None") -> None:
        """From the next tick, yield to contact as ``compliance`` says (None: stiff); leaving a compliant mode
        keeps the plate where contact had put it (see :mod:`autoinsert.robot.compliance`)."""
        ...

    def at_goal(self) -> bool:
        """Has the set-point reached the goal?"""
        ...

    def stop(self, reason: str) -> None:
        """Stop all motion now, for good (a fault): on a hydraulic arm valves to zero and hydraulics off; the
        arm follows no command after it (its ticks only read the sensors)."""
        ...

    def tick(self) -> ArmSample:
        """One control period."""
        ...
