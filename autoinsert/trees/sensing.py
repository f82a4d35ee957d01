"""The sensing tick handler: turns each arm sample into what the skills read from the blackboard.

It runs before every tree tick (observation lives here, not in the behaviours):
the wrench is averaged over the decision window, the force magnitude and its
peak are kept for the force guard, and the readings are checked for sanity
(finite, in range, not frozen).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import py_trees
from py_trees.common import Access

from ..robot.arm import ArmSample
from ..skills.context import KEYS, NAMESPACE, InsertionParams

__all__ = ["Sensing"]

FROZEN_TICKS = 50
MAX_PLAUSIBLE_N = 20000.0


class Sensing:
    """Blackboard writer for one insertion; ``belief`` is the receptacle pose the planner is told."""

    def __init__(self, params: InsertionParams, belief: np.ndarray, name: str = "sensing") -> None:
        self.params = params
        self.window: deque[np.ndarray] = deque(maxlen=params.average_window)
        self.bb = py_trees.blackboard.Client(name=name, namespace=NAMESPACE)
        for key in (KEYS.SAMPLE, KEYS.T_S, KEYS.WRENCH, KEYS.FORCE_N, KEYS.PEAK_FORCE_N, KEYS.SENSOR_OK,
                    KEYS.BELIEF, KEYS.WORKSPACE_OK, KEYS.FAILURE, KEYS.PHASE, KEYS.COMMAND):
            self.bb.register_key(key=key, access=Access.WRITE)
        self.bb.set(KEYS.BELIEF, np.asarray(belief, dtype=float).copy())
        self.bb.set(KEYS.WORKSPACE_OK, True)
        self.bb.set(KEYS.FAILURE, None)
        self.bb.set(KEYS.PHASE, "start")
        self.bb.set(KEYS.PEAK_FORCE_N, 0.0)
        self.bb.set(KEYS.COMMAND, None)
        self._last: np.ndarray | None = None
        self._same = 0
        self.peak_force_n = 0.0

    def ingest(self, sample: ArmSample) -> None:
        w = np.asarray(sample.wrench_tool, dtype=float)
        sane = bool(np.all(np.isfinite(w))) and float(np.linalg.norm(w[:3])) < MAX_PLAUSIBLE_N and not sample.faults
        if self._last is not None and np.array_equal(w, self._last) and np.any(sample.wrench_std > 0):
            self._same += 1
        else:
            self._same = 0
        self._last = w
        sane = sane and self._same < FROZEN_TICKS
        if np.all(np.isfinite(w)):
            self.window.append(w)
        avg = np.mean(self.window, axis=0) if self.window else np.zeros(6)
        force = float(np.linalg.norm(avg[:3]))
        self.peak_force_n = max(self.peak_force_n, force)
        self.bb.set(KEYS.SAMPLE, sample)
        self.bb.set(KEYS.T_S, sample.t_s)
        self.bb.set(KEYS.WRENCH, avg)
        self.bb.set(KEYS.FORCE_N, force)
        self.bb.set(KEYS.PEAK_FORCE_N, self.peak_force_n)
        self.bb.set(KEYS.SENSOR_OK, sane)
