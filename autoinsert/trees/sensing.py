"""The sensing tick handler: turns each arm sample into what the skills read from the blackboard.

It runs before every tree tick (observation lives here, not in the behaviours):
the wrench is averaged over the decision window, the force magnitude and its
peak are kept for the force guard, and the readings are checked for sanity
(finite, in range, not frozen). Given the receptacle, it also puts a
:class:`ContactView` of the tick on the blackboard: the perception's contact
estimate (point, face, candidates, multi-contact verdict) for the averaged
wrench and the believed plate pose, computed when a skill first asks for it
that tick (in contact it costs 10-40 ms, several control periods: skills ask
at their decision points, not every tick).
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np
import py_trees
from py_trees.common import Access

from ..robot.arm import ArmSample
from ..skills.context import KEYS, NAMESPACE, InsertionParams

if TYPE_CHECKING:
    from ..perception.records import ContactEstimate

__all__ = ["Sensing", "ContactView"]

FROZEN_TICKS = 50
MAX_PLAUSIBLE_N = 20000.0


class ContactView:
    """The contact estimate of one tick, computed on the first :meth:`estimate` call and kept."""

    __slots__ = ("_estimator", "_wrench", "_std", "_n", "_tool", "_belief", "_plate_in_tool", "_result")

    def __init__(self, estimator: object, wrench_tool: np.ndarray, std: np.ndarray, n: int, tool_pose: np.ndarray,
                 belief: np.ndarray, plate_in_tool: np.ndarray) -> None:
        self._estimator, self._wrench, self._std, self._n = estimator, wrench_tool, std, n
        self._tool, self._belief, self._plate_in_tool = tool_pose, belief, plate_in_tool
        self._result: object = None

    def computed(self) -> "ContactEstimate | None":
        """The estimate if a skill asked for it this tick, else None (observers must not pay for it)."""
        return self._result  # type: ignore[return-value]

    def estimate(self) -> "ContactEstimate":
        """The :class:`autoinsert.perception.records.ContactEstimate` of the averaged wrench (tool frame)."""
        if self._result is None:
            from ..perception.wrist import WristReading

            cov = np.diag(np.maximum(self._std, 1e-9) ** 2 / self._n)
            reading = WristReading(np.asarray(self._wrench, float), cov, self._n)
            plate_in_R = np.linalg.solve(self._belief, self._tool) @ self._plate_in_tool  # believed
            self._result = self._estimator.estimate(reading, plate_in_R)  # type: ignore[attr-defined]
        return self._result  # type: ignore[return-value]


class Sensing:
    """Blackboard writer for one insertion; ``belief`` is the receptacle pose the planner is told.

    With ``receptacle`` (the nominal geometry the planner knows), each tick also
    carries a :class:`ContactView` under ``KEYS.CONTACT``.
    """

    def __init__(self, params: InsertionParams, belief: np.ndarray, name: str = "sensing",
                 receptacle: object = None) -> None:
        self.params = params
        self.window: deque[list[float]] = deque(maxlen=params.average_window)  # the readings, as lists of six
        self.bb = py_trees.blackboard.Client(name=name, namespace=NAMESPACE)
        for key in (KEYS.SAMPLE, KEYS.T_S, KEYS.WRENCH, KEYS.FORCE_N, KEYS.PEAK_FORCE_N, KEYS.SENSOR_OK,
                    KEYS.BELIEF, KEYS.WORKSPACE_OK, KEYS.FAILURE, KEYS.PHASE, KEYS.COMMAND, KEYS.CONTACT):
            self.bb.register_key(key=key, access=Access.WRITE)
        self.bb.set(KEYS.CONTACT, None)
        self._estimator: object = None
        if receptacle is not None:
            from ..perception.contact import ContactEstimator

            plate = receptacle.plate  # type: ignore[attr-defined]
            # the wrench arrives in tool axes about the tool origin: the tool frame is the estimator's "sensor"
            self._estimator = ContactEstimator(plate.boxes_in_plate(), plate.plate_in_tool(),
                                               receptacle.boxes_in_receptacle())  # type: ignore[attr-defined]
            self._plate_in_tool = plate.plate_in_tool()
            self._contact_slot = py_trees.blackboard.Blackboard.absolute_name(NAMESPACE, KEYS.CONTACT)
            self._belief_slot = py_trees.blackboard.Blackboard.absolute_name(NAMESPACE, KEYS.BELIEF)
        self.bb.set(KEYS.BELIEF, np.asarray(belief, dtype=float).copy())
        self.bb.set(KEYS.WORKSPACE_OK, True)
        self.bb.set(KEYS.FAILURE, None)
        self.bb.set(KEYS.PHASE, "start")
        self.bb.set(KEYS.PEAK_FORCE_N, 0.0)
        self.bb.set(KEYS.COMMAND, None)
        self._last: list[float] | None = None
        self._sum = [0.0] * 6  # the window's running sum, channel by channel
        self._n_added = 0
        self._same = 0
        self.peak_force_n = 0.0
        # the storage slots of the keys written every tick (this client has no remappings: its keys are its own)
        self._slots = tuple(py_trees.blackboard.Blackboard.absolute_name(NAMESPACE, k)
                            for k in (KEYS.SAMPLE, KEYS.T_S, KEYS.WRENCH, KEYS.FORCE_N, KEYS.PEAK_FORCE_N,
                                      KEYS.SENSOR_OK))
        assert all(self.bb.remappings[k] == k and k in self.bb.write for k in self._slots)

    def ingest(self, sample: ArmSample) -> None:
        """Take this tick's sample: the averaged wrench [N, Nm], its force [N] and peak, the sanity verdict, the
        contact view. The window's running sum and the average are plain floats, channel by channel the same
        operations numpy did on the arrays (the same IEEE results)."""
        values = np.asarray(sample.wrench_tool, dtype=float).tolist()
        finite = all(map(math.isfinite, values))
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
                self._sum = [a - b for a, b in zip(self._sum, self.window[0])]
            self.window.append(values)
            self._sum = [a + b for a, b in zip(self._sum, values)]
            self._n_added += 1
            if self._n_added % 1000 == 0:
                self._sum = np.sum(self.window, axis=0).tolist()  # row after row, as numpy sums axis 0
        n = len(self.window)
        mean = [a / n for a in self._sum] if n else [0.0] * 6
        ax, ay, az = mean[0], mean[1], mean[2]
        force = math.sqrt((ax * ax + ay * ay) + az * az)  # numpy's dot of three, in order
        avg = np.array(mean)
        if force > self.peak_force_n:
            self.peak_force_n = force
        values = (sample, sample.t_s, avg, force, self.peak_force_n, sane)
        if self._estimator is not None:
            storage = py_trees.blackboard.Blackboard.storage
            storage[self._contact_slot] = ContactView(self._estimator, avg, sample.wrench_std, max(len(self.window), 1),
                                                      sample.tool_pose, storage[self._belief_slot], self._plate_in_tool)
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
        if sample.refused and self.bb.get(KEYS.WORKSPACE_OK):
            # the arm stopped short of its goal on the way there (a joint limit): the workspace guard's business
            self.bb.set(KEYS.WORKSPACE_OK, False)
            self.bb.set(KEYS.FAILURE, "unreachable")
            self.bb.set(KEYS.PHASE, sample.refused)
