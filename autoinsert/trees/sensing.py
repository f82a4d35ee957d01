"""The sensing tick handler: turns each arm sample into what the skills read from the blackboard.

It runs before every tree tick (observation lives here, not in the behaviours):
the wrench is averaged over the decision window, the force magnitude and its
peak are kept for the force guard, and the readings are checked for sanity
(finite, in range, not frozen).
"""

from __future__ import annotations

import math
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
        self._sum = np.zeros(6)
        self._n_added = 0
        self._same = 0
        self.peak_force_n = 0.0

    def ingest(self, sample: ArmSample) -> None:
        w = np.asarray(sample.wrench_tool, dtype=float)
        finite = bool(np.isfinite(w).all())
        sane = finite and float(w[:3] @ w[:3]) < MAX_PLAUSIBLE_N * MAX_PLAUSIBLE_N and not sample.faults
        if self._last is not None and np.array_equal(w, self._last) and bool((sample.wrench_std > 0).any()):
            self._same += 1
        else:
            self._same = 0
        self._last = w
        sane = sane and self._same < FROZEN_TICKS
        if finite:  # a running sum over the decision window (re-summed now and then against drift)
            if len(self.window) == self.window.maxlen:
                self._sum -= self.window[0]
            self.window.append(w)
            self._sum += w
            self._n_added += 1
            if self._n_added % 1000 == 0:
                self._sum = np.sum(self.window, axis=0)
        avg = self._sum / len(self.window) if self.window else np.zeros(6)
        force = math.sqrt(float(avg[:3] @ avg[:3]))
        if force > self.peak_force_n:
            self.peak_force_n = force
        bb = self.bb  # attribute writes: the client's access checks, without its name parsing
        setattr(bb, KEYS.SAMPLE, sample)
        setattr(bb, KEYS.T_S, sample.t_s)
        setattr(bb, KEYS.WRENCH, avg)
        setattr(bb, KEYS.FORCE_N, force)
        setattr(bb, KEYS.PEAK_FORCE_N, self.peak_force_n)
        setattr(bb, KEYS.SENSOR_OK, sane)
