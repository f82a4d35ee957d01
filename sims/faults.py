"""The fault injectors of the simulated worlds (the vocabulary is :mod:`autoinsert.faults`).

:class:`FaultyRobot` injects a fault under the robot interface (the pybullet
testbed, and the emulator's world), :class:`FaultyKinematic` over the
kinematic simulator. Each keeps a :class:`FaultProbe`: the true contact force,
tool position and hydraulics after the injection, for judging how the run
ended (never shown to the controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autoinsert.faults import FaultError, FaultSpec, kinds_for
from autoinsert.robot.arm import ArmSample
from autoinsert.robot.interface import DAC_LIMIT_V, RobotState, ValveCommand
from autoinsert.robot.monitors import ADC_FULL_SCALE_V

__all__ = ["FaultProbe", "FaultyRobot", "FaultyKinematic", "WRIST_RATED_WRENCH"]

#: The kinematic simulator's wrist sensor at full scale (N, Nm) [Fx Fy Fz Mx My Mz]: the testbed sensor's
#: ten-volt combinations (sims/sensors.py), where a saturated channel sticks.
WRIST_RATED_WRENCH = (1000.0, 1000.0, 1500.0, 100.0, 100.0, 80.0)


@dataclass
class FaultProbe:
    """The truth after the injection: per tick the true contact force, tool position and hydraulics."""

    spec: FaultSpec
    injected_tick: int | None = None
    stopped_tick: int | None = None  # the first tick the supply was cut after the injection (the emulator's)
    ticks: list[int] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    tool_xyz: list[tuple[float, float, float]] = field(default_factory=list)
    hydraulics_on: list[bool] = field(default_factory=list)

    def record(self, tick: int, force_n: float, tool_xyz: np.ndarray, hydraulics_on: bool) -> None:
        self.ticks.append(int(tick))
        self.force_n.append(float(force_n))
        self.tool_xyz.append(tuple(float(v) for v in tool_xyz[:3]))  # type: ignore[arg-type]
        self.hydraulics_on.append(bool(hydraulics_on))

    def peak_force_after_n(self) -> float:
        return max(self.force_n, default=0.0)

    def motion_after_m(self, tick: int) -> float:
        """True tool path length over the ticks after ``tick``."""
        pts = [p for t, p in zip(self.ticks, self.tool_xyz) if t >= tick]
        return float(sum(math.dist(a, b) for a, b in zip(pts, pts[1:])))

    def speeds_after_m_s(self, tick: int, period_s: float) -> list[float]:
        """True tool speed [m/s] of each tick from ``tick`` on (the path of that tick over its period)."""
        pts = [p for t, p in zip(self.ticks, self.tool_xyz) if t >= tick - 1]
        return [math.dist(a, b) / period_s for a, b in zip(pts, pts[1:])]

    def final(self) -> tuple[float, bool] | None:
        """The last recorded true force and hydraulics state (None: nothing recorded)."""
        return (self.force_n[-1], self.hydraulics_on[-1]) if self.ticks else None

    def detection_tick(self, faults: tuple[str, ...], arm_tick: int | None) -> int | None:
        """The arm's own tick: it counts on this clock (the simulator is under the robot interface)."""
        return arm_tick


class FaultyRobot:
    """A robot interface (the pybullet testbed) with one fault injected from ``spec.tick`` on.

    Everything but ``read``, ``write`` and the lifecycle calls goes to the
    wrapped testbed (its simulator-only operations, for the emulator).
    """

    def __init__(self, robot: Any, spec: FaultSpec, *, timing: bool = True) -> None:
        self._robot = robot
        self.timing = timing  # apply an overrun here (False: the emulator's server delays the link instead)
        self.spec = spec
        self.probe = FaultProbe(spec)
        self._frozen: RobotState | None = None
        self._count_rad = 2.0 * math.pi / robot.model.resolver_counts_per_rev
        self._n = 0  # reads so far
        self._last_tick = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    # the lifecycle and the hydraulics are the robot's own
    def configure(self) -> None:
        self._robot.configure()

    def activate(self) -> None:
        self._robot.activate()

    def deactivate(self) -> None:
        self._robot.deactivate()

    def shutdown(self) -> None:
        self._robot.shutdown()

    def error(self, reason: str) -> None:
        self._robot.error(reason)

    def set_hydraulics(self, on: bool) -> None:
        self._robot.set_hydraulics(on)

    @property
    def lifecycle(self) -> Any:
        return self._robot.lifecycle

    @property
    def period_s(self) -> float:
        return float(self._robot.period_s)

    @property
    def active(self) -> bool:
        return self._n >= self.spec.tick

    def note_stopped(self) -> None:
        """The world cut the supply now (the emulator calls it): the first time after the injection is kept."""
        if self.active and self.probe.stopped_tick is None:
            self.probe.stopped_tick = self._last_tick

    def write(self, command: ValveCommand) -> None:
        if self.active and self.spec.kind == "valve_stuck":
            v = list(command.dac_v)
            v[int(self.spec.param("joint")) - 1] = self.spec.param("fraction") * DAC_LIMIT_V
            command = ValveCommand(tuple(v))  # type: ignore[arg-type]
        self._robot.write(command)

    def read(self) -> RobotState:
        self._n += 1
        if self._n == self.spec.tick:
            if self.spec.kind == "pressure_loss":
                self._robot.set_supply_fraction(self.spec.param("fraction"))
            if self.spec.kind == "overrun" and self.timing:
                for _ in range(int(self.spec.param("periods")) - 1):
                    self._robot.read()  # the world runs on with the latched command
        state = self._robot.read()
        self._last_tick = state.tick
        if not self.active:
            return state
        if self.probe.injected_tick is None:
            self.probe.injected_tick = state.tick  # the first tick the fault shows in
        state = self._corrupt(state)
        self._record(state)
        return state

    def _record(self, state: RobotState) -> None:
        truth = self._robot.truth()
        self.probe.record(state.tick, float(np.linalg.norm(truth.contact_wrench_tool[:3])), truth.tool_pose[:3, 3],
                          state.hydraulics_on)

    def _corrupt(self, s: RobotState) -> RobotState:
        k = self.spec.kind
        if self._frozen is None:
            self._frozen = s
        f = self._frozen
        q, base, bridges = s.q_rad.copy(), s.base_wrench, s.wrist_bridges_v.copy()
        if k == "wrist_dropout":
            bridges = f.wrist_bridges_v.copy()
        elif k == "wrist_stuck":
            ch = int(self.spec.param("channel")) - 1
            bridges[ch] = f.wrist_bridges_v[ch]
        elif k == "wrist_saturation":
            bridges[int(self.spec.param("channel")) - 1] = ADC_FULL_SCALE_V
        elif k == "wrist_bias":
            bias = np.zeros(6)
            bias[int(self.spec.param("channel")) - 1] = self.spec.param("size_n")
            bridges = bridges + self._robot.wrist_bridge_map() @ bias
        elif k == "resolver_freeze":
            j = int(self.spec.param("joint")) - 1
            q[j] = f.q_rad[j]
        elif k == "resolver_jump":
            q[int(self.spec.param("joint")) - 1] += self.spec.param("counts") * self._count_rad
        elif k == "base_dropout":
            base = f.base_wrench.copy()
        return RobotState(s.t_s, s.tick, q, base, bridges, s.hydraulics_on, s.faults)


class FaultyKinematic:
    """The kinematic simulator (a Cartesian arm) with one wrist fault or overrun injected from ``spec.tick`` on."""

    def __init__(self, sim: Any, spec: FaultSpec) -> None:
        if spec.kind not in kinds_for("kinematic"):
            raise FaultError(f"the kinematic backend cannot take {spec.kind!r}; it takes: "
                             f"{', '.join(kinds_for('kinematic'))}")
        self._sim = sim
        self.spec = spec
        self.probe = FaultProbe(spec)
        self.period_s = sim.period_s
        self._frozen: ArmSample | None = None
        self._n = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sim, name)

    def start(self) -> ArmSample:
        return self._sim.start()

    def command(self, target: np.ndarray) -> None:
        self._sim.command(target)

    def hold(self) -> None:
        self._sim.hold()

    def comply(self, compliance: Any) -> None:
        self._sim.comply(compliance)

    def at_goal(self) -> bool:
        return bool(self._sim.at_goal())

    def stop(self, reason: str) -> None:
        self._sim.stop(reason)

    def tick(self) -> ArmSample:
        self._n += 1
        if self._n == self.spec.tick and self.spec.kind == "overrun":
            for _ in range(int(self.spec.param("periods")) - 1):
                self._sim.tick()
        s = self._sim.tick()
        if self._n < self.spec.tick:
            return s
        if self.probe.injected_tick is None:
            self.probe.injected_tick = s.tick
        true_force = float(np.linalg.norm(self._sim._contact_wrench(self._sim.contacts)[:3]))
        self.probe.record(s.tick, true_force, s.tool_pose[:3, 3], True)
        return self._corrupt(s)

    def _corrupt(self, s: ArmSample) -> ArmSample:
        k = self.spec.kind
        if self._frozen is None:
            self._frozen = s
        w = s.wrench_tool.copy()
        if k == "wrist_dropout":
            w = self._frozen.wrench_tool.copy()
        elif k == "wrist_stuck":
            ch = int(self.spec.param("channel")) - 1
            w[ch] = self._frozen.wrench_tool[ch]
        elif k == "wrist_saturation":
            ch = int(self.spec.param("channel")) - 1
            w[ch] = WRIST_RATED_WRENCH[ch]
        elif k == "wrist_bias":
            w[int(self.spec.param("channel")) - 1] += self.spec.param("size_n")
        else:
            return s
        return ArmSample(s.t_s, s.tick, s.tool_pose, w, s.wrench_std, s.faults, s.refused)
