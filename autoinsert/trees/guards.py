"""Guards as tree structure: force limit, sensor sanity, workspace, simulated-time timeouts, retries, back-off.

These are what a reviewer sees in the tree's picture: every skill runs under
them, and none of them is hidden inside a skill.

They are py_trees' own decorators (``EternalGuard``, ``Timeout``, ``Retry``)
with a cheaper ``tick()`` (:mod:`.ticking`): every tick of a kinematic trial
passes through six or seven of them. The nodes, their names, kinds and
parameters are py_trees' (the pictures and the BT.CPP export see the same tree).
"""

from __future__ import annotations

import functools
from typing import Any, Iterator

import numpy as np
import py_trees
from py_trees.common import Access, Status

from ..skills.base import ArmSkill
from ..skills.context import KEYS, NAMESPACE
from .ticking import decorator_tick

__all__ = ["SimTimeout", "EternalGuard", "Retry", "force_guard", "sensor_guard", "workspace_guard", "BackOff", "BACKING_OFF"]


def _key(k: str) -> str:
    return f"{NAMESPACE}/{k}"


# The guards' conditions and the timeouts' clocks read the blackboard's storage directly (their keys are
# registered with them, so they show as their reads): they run on every tick, and the client's checks parse
# the key's name each time.
_STORAGE = py_trees.blackboard.Blackboard.storage
_FORCE_KEY, _SENSOR_KEY, _WORKSPACE_KEY, _T_KEY = (_key(k) for k in (KEYS.FORCE_N, KEYS.SENSOR_OK, KEYS.WORKSPACE_OK,
                                                                    KEYS.T_S))


class EternalGuard(py_trees.decorators.EternalGuard):
    """Run the child only while the condition holds, checked before every tick (py_trees' EternalGuard, with the
    cheaper tick)."""

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """py_trees' ``EternalGuard.tick()``: the condition first; false, the child is stopped and the guard fails;
        true, the decorator's tick (:func:`.ticking.decorator_tick`, written out here: the guards sit at the top of
        the tree, where every node's yield passes through them)."""
        debug = py_trees.logging.level < py_trees.logging.Level.INFO
        if debug:
            self.logger.debug(f"{self.__class__.__name__}.tick()")
        result = self.condition()
        if isinstance(result, Status):
            result = result != Status.FAILURE
        elif not isinstance(result, bool):
            error_message = f"conditional check must return 'bool' or 'common.Status' [{type(result)}]"
            self.logger.error(f"The {error_message}")
            raise RuntimeError(error_message)
        if not result:
            self.stop(Status.FAILURE)
            yield self
            return
        if debug:
            self.logger.debug(f"{self.__class__.__name__}.tick()")
        if self.status != Status.RUNNING:
            self.initialise()
        yield from self.decorated.tick()
        new_status = self.update()  # the child's status: always a valid one
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self


class Retry(py_trees.decorators.Retry):
    """Run the child again after a failure, up to ``num_failures`` attempts (py_trees' Retry, its tick by
    :func:`.ticking.decorator_tick`)."""

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """py_trees' ``Decorator.tick()``."""
        return decorator_tick(self)


class SimTimeout(py_trees.decorators.Timeout):
    """py_trees' Timeout on the robot's own clock (simulated time in simulation), not the wall clock."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, duration: float) -> None:
        super().__init__(name=name, child=child, duration=duration)
        self.clock = self.attach_blackboard_client(name=f"{name} clock", namespace=NAMESPACE)
        self.clock.register_key(key=KEYS.T_S, access=Access.READ)
        self.clock.register_key(key=KEYS.FAILURE, access=Access.WRITE)

    def initialise(self) -> None:
        """Called by py_trees on the tick the timeout starts (before its child's first tick): the deadline on
        the robot's clock."""
        self.finish_time = float(_STORAGE[_T_KEY]) + self.duration
        self.feedback_message = ""

    def update(self) -> Status:
        """Called by py_trees on every tick, after its child was ticked: past the deadline with the child still
        running, the child is stopped and the timeout fails (``timeout``); else the child's status."""
        now = float(_STORAGE[_T_KEY])
        if self.decorated.status == Status.RUNNING and now > self.finish_time:
            self.feedback_message = f"timed out after {self.duration:g} s"
            self.decorated.stop(Status.INVALID)
            self.clock.set(KEYS.FAILURE, "timeout")
            return Status.FAILURE
        return self.decorated.status

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """py_trees' ``Decorator.tick()``."""
        return decorator_tick(self)


def _force_below(limit_n: float, blackboard: Any) -> bool:
    return float(_STORAGE[_FORCE_KEY]) < limit_n


def force_guard(child: py_trees.behaviour.Behaviour, limit_n: float) -> py_trees.decorators.EternalGuard:
    """Run ``child`` only while the averaged contact force stays below ``limit_n``."""
    return EternalGuard(
        name=f"Force < {limit_n:g} N",
        child=child,
        condition=functools.partial(_force_below, limit_n),
        blackboard_keys=[_key(KEYS.FORCE_N)],
    )


def _sensor_ok(blackboard: Any) -> bool:
    return bool(_STORAGE[_SENSOR_KEY])


def sensor_guard(child: py_trees.behaviour.Behaviour) -> py_trees.decorators.EternalGuard:
    """Run ``child`` only while the wrist readings are sane (finite, changing, within range)."""
    return EternalGuard(
        name="Sensors sane", child=child, condition=_sensor_ok, blackboard_keys=[_key(KEYS.SENSOR_OK)]
    )


def _in_workspace(blackboard: Any) -> bool:
    return bool(_STORAGE[_WORKSPACE_KEY])


def workspace_guard(child: py_trees.behaviour.Behaviour) -> py_trees.decorators.EternalGuard:
    """Run ``child`` only while every commanded pose is inside the workspace and the joint limits."""
    return EternalGuard(
        name="Within workspace and joint limits", child=child, condition=_in_workspace,
        blackboard_keys=[_key(KEYS.WORKSPACE_OK)],
    )


#: The phase :class:`BackOff` reports (as ``"<its name>: backing off"``): the runner tells a backed-off run by it.
BACKING_OFF = "backing off"


class BackOff(ArmSkill):
    """Lift the plate straight up by ``lift_m`` (believed vertical), then report the failure."""

    def __init__(self, lift_m: float = 0.02, name: str = "BackOff") -> None:
        super().__init__(name)
        self.lift_m = lift_m
        self.bb.register_key(key=KEYS.FORCE_N, access=Access.READ)
        self.bb.register_key(key=KEYS.SENSOR_OK, access=Access.READ)

    def initialise(self) -> None:
        """Called by py_trees on the tick the back-off starts (the placement failed): name what tripped (a guard
        leaves no word of its own), then command the lift."""
        if self.bb.get(KEYS.FORCE_N) is not None and float(self.bb.get(KEYS.FORCE_N)) >= self.params.force_limit_n:
            self.bb.set(KEYS.FAILURE, "force_limit")
        elif self.bb.get(KEYS.SENSOR_OK) is False:
            self.bb.set(KEYS.FAILURE, "fault")
        P = self.plate_pose()
        P[:3, 3] += np.array([0.0, 0.0, self.lift_m])
        self.target = P
        self.ticks = 0
        self.phase(BACKING_OFF)
        try:
            self.command_plate(P)
        except ValueError:
            if self.arm is not None:
                self.arm.hold()

    def update(self) -> Status:
        """Called by py_trees on every tick the back-off runs: success once the arm is up (or after 500 ticks)."""
        self.ticks += 1
        if (self.arm is not None and self.arm.at_goal()) or self.ticks > 500:
            return Status.SUCCESS
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        """Called by py_trees when the back-off stops running (done, or interrupted): the arm holds."""
        if self.arm is not None and new_status is not Status.RUNNING:
            self.arm.hold()
