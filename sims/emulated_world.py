"""The ``emulator`` backend: an insertion through the VME link, to a register-level emulator of its own.

The controller side is the hardware run's, unchanged (:func:`autoinsert.robot.vme.world.open_world`: the
:class:`~autoinsert.robot.vme.backend.VmeRobot` on the link, the same :class:`~autoinsert.robot.sensed_arm.SensedArm`,
monitors and tree); behind the link an in-process :class:`~sims.vme_emulator.VmeEmulator` serves the pybullet
testbed, with the testbed's own calibrations (``sims.testbed_arm``; an emulator link accepts them). So campaigns
(``autoinsert trials --robot vme``, i.e. ``--sim emulator``) exercise the link, its faults and its timing.

Link pacing: lock-step (``rt=0``: the emulated world waits for the controller, so this machine's load cannot make a
tick late) except for the faults whose effect is time (:data:`TIMED_KINDS`), which run on the real-time loop with a
link timeout of four periods: a late reply makes the controller miss its deadline, a lost link times out.

A fault is detected, for its record, at the emulated world's tick its hydraulic supply was first cut after the
injection (the controller's stop as the arm feels it): :class:`EmulatorFaultProbe`.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import replace
from typing import Iterator

from autoinsert.backends import World
from autoinsert.faults import FaultSpec
from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.interface import RobotInterface
from autoinsert.robot.vme import world as vme_world
from sims.faults import FaultProbe
from sims.testbed_arm import default_gec, default_wrist_calibration
from sims.vme_emulator import EmulatorConfig, EmulatorServer, running_emulator

__all__ = ["open_world", "EmulatorFaultProbe", "TIMED_KINDS", "REAL_TIME_LINK", "LOCKSTEP_LINK"]

#: Fault kinds whose effect is time: run on the real-time loop.
TIMED_KINDS = ("link_loss", "late_reply", "overrun")
#: Link options for them (a timeout of four 10 ms periods, no FIFO scheduling) and for the rest.
REAL_TIME_LINK = "?timeout_ms=40&fifo=0"
LOCKSTEP_LINK = "?rt=0"
#: How long to wait for the emulator's server to note the controller's stop (it sees it from its own thread).
STOP_NOTED_WITHIN_S = 2.0


class EmulatorFaultProbe:
    """The emulator's fault truth (:class:`sims.faults.FaultProbe`, kept by its world), read after the run.

    ``robot``: the controller's side of the link, shut down (it leaves the link, as the run's end does) when it
    has seen a fault the world has not felt yet: a lost link cannot carry the stop, and the lock-step world
    waits for the controller, so it feels the stop when the controller goes.
    """

    def __init__(self, server: EmulatorServer, robot: RobotInterface) -> None:
        self._server = server
        self._robot = robot

    @property
    def _probe(self) -> FaultProbe:
        return self._server.emulator.testbed.probe  # type: ignore[attr-defined, no-any-return]

    @property
    def injected_tick(self) -> int | None:
        return self._probe.injected_tick

    @property
    def force_n(self) -> list[float]:
        return self._probe.force_n

    def motion_after_m(self, tick: int) -> float:
        return self._probe.motion_after_m(tick)

    def speeds_after_m_s(self, tick: int, period_s: float) -> list[float]:
        return self._probe.speeds_after_m_s(tick, period_s)

    def final(self) -> tuple[float, bool] | None:
        return self._probe.final()

    def detection_tick(self, faults: tuple[str, ...], arm_tick: int | None) -> int | None:
        """The world's tick the controller's detection took effect (its supply cut after the injection), None if
        the controller saw no fault; the arm's own tick counts on the other side of the link."""
        if not faults:
            return None
        if not self._stop_noted(0.2):
            self._robot.shutdown()
            self._stop_noted(STOP_NOTED_WITHIN_S)
        return self._probe.stopped_tick

    def _stop_noted(self, within_s: float) -> bool:
        t_end = time.perf_counter() + within_s
        while self._probe.stopped_tick is None and time.perf_counter() < t_end:
            time.sleep(0.01)
        return self._probe.stopped_tick is not None


@contextmanager
def open_world(receptacle: ReceptacleGeometry, *, seed: int = 0, fault: FaultSpec | None = None,
               controller: str = "bsc+gec") -> Iterator[World]:
    """The arm through the VME link to an emulator of its own holding the true ``receptacle``; the emulator's
    truth judges the result. ``fault``: one for the emulator to inject (:mod:`autoinsert.faults`)."""
    timed = fault is not None and fault.kind in TIMED_KINDS
    with running_emulator(EmulatorConfig()) as server:
        link = server.url + (REAL_TIME_LINK if timed else LOCKSTEP_LINK)
        with vme_world.open_world(receptacle, seed=seed, link=link, wrist=default_wrist_calibration(),
                                  gec=default_gec(), controller=controller, fault=fault) as world:
            robot = world.arm.robot  # type: ignore[attr-defined]
            yield replace(world, probe=None if fault is None else EmulatorFaultProbe(server, robot))
