"""A minimal Cartesian arm for tree tests: goes where it is told at once and reads a scripted wrench."""

from __future__ import annotations

from typing import Callable

import numpy as np

from autoinsert.fixture import SeatCheck
from autoinsert.robot.arm import ArmSample

STD = np.array([4.5, 3.7, 5.9, 0.26, 0.33, 0.16])


class StaticArm:
    period_s = 0.01

    def __init__(self, start: np.ndarray, wrench: Callable[[int], np.ndarray]) -> None:
        self.pose = np.asarray(start, float).copy()
        self.goal = self.pose.copy()
        self.wrench = wrench
        self.ticks = 0
        self.commands: list[np.ndarray] = []
        self.history: list[np.ndarray] = []

    def start(self) -> ArmSample:
        return self._sample()

    def command(self, target: np.ndarray) -> None:
        self.goal = np.asarray(target, float).copy()
        self.commands.append(self.goal.copy())

    def hold(self) -> None:
        self.goal = self.pose.copy()

    def stop(self, reason: str) -> None:
        self.hold()

    def at_goal(self) -> bool:
        return bool(np.allclose(self.pose, self.goal))

    def tick(self) -> ArmSample:
        self.pose = self.goal.copy()
        self.history.append(self.pose.copy())
        self.ticks += 1
        return self._sample()

    def _sample(self) -> ArmSample:
        return ArmSample(self.ticks * self.period_s, self.ticks, self.pose.copy(), np.asarray(self.wrench(self.ticks), float),
                         STD.copy())


def not_seated() -> SeatCheck:
    return SeatCheck(False, 0.06, 0.0, 0.0, "a corner is 60 mm above the floor")
