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
        self._last: list[float] | None = None
        self._sum = np.zeros(6)
        self._n_added = 0
        self._same = 0
        self.peak_force_n = 0.0
        # the storage slots of the keys written every tick (this client has no remappings: its keys are its own)
        self._slots = tuple(py_trees.blackboard.Blackboard.absolute_name(NAMESPACE, k)
                            for k in (KEYS.SAMPLE, KEYS.T_S, KEYS.WRENCH, KEYS.FORCE_N, KEYS.PEAK_FORCE_N,
                                      KEYS.SENSOR_OK))
        assert all(self.bb.remappings[k] == k and k in self.bb.write for k in self._slots)

    def ingest(self, sample: ArmSample) -> None:
        w = np.asarray(sample.wrench_tool, dtype=float)
        values = w.tolist()
        finite = all(math.isfinite(v) for v in values)
        fx, fy, fz = values[:3]
        sane = finite and (fx * fx + fy * fy) + fz * fz < MAX_PLAUSIBLE_N * MAX_PLAUSIBLE_N and not sample.faults
        if values == self._last and bool((sample.wrench_std > 0).any()):  # list equality: np.array_equal's
            self._same += 1
        else:
            self._same = 0
        self._last = values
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
        values = (sample, sample.t_s, avg, force, self.peak_force_n, sane)
        storage = py_trees.blackboard.Blackboard.storage
        if py_trees.blackboard.Blackboard.activity_stream is None:
            # what the client's attribute writes end in, without their per-write access checks (done once above)
            for slot, value in zip(self._slots, values):
                storage[slot] = value
        else:  # someone records blackboard activity: write through the client so that it is logged
            bb = self.bb
            for key, value in zip((KEYS.SAMPLE, KEYS.T_S, KEYS.WRENCH, KEYS.FORCE_N, KEYS.PEAK_FORCE_N,
                                   KEYS.SENSOR_OK), values):
                setattr(bb, key, value)
