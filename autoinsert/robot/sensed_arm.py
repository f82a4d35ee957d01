"""The Cartesian seam over any robot interface: the position layer plus the calibrated wrist sensor.

:class:`SensedArm` is what the skills command on the pybullet testbed, the
VME emulator and the real Titan II alike: it uses only ``robot.read()`` and
``robot.write()`` through the :class:`~autoinsert.robot.cartesian.PositionLayer`
(resolvers, base sensor, servovalves) and turns the eight wrist bridge volts
into the contact wrench with the calibrations it is given:

- a :class:`~autoinsert.perception.wrist.WristCalibration` (hung-mass fit and
  the identified payload) from ``autoinsert calibrate wrist``;
- a :class:`~autoinsert.robot.gec.GECModel` from ``autoinsert calibrate gec``.

Both are passed in explicitly: where they were identified (the testbed, the
emulator or the arm) is the caller's concern, recorded in each file's
provenance. The wrist reading is zeroed against free-space readings taken at
:meth:`SensedArm.start`, before any contact.

Every tick the fault monitors (:mod:`autoinsert.robot.monitors`) check the
bridges, the base sensor, the resolvers against the valve commands, the
clock, and the wrist's contact force against the base sensor's force. On the
first fault they see, or one the robot reports, the arm stops at once: the
robot goes to its error state (valves to zero, hydraulics off) and from then
on each tick only reads; every sample carries the faults.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..fixture import PlateGeometry
from ..perception.wrist import GravityCompensator, WristCalibration, tool_in_sensor
from .arm import ArmSample
from .cartesian import PositionLayer
from .compliance import Admittance, Compliance
from .gec import GECModel
from .interface import RobotInterface, RobotState
from .model import ModelError, NominalModel, default_model
from .monitors import ADC_FULL_SCALE_V, ChannelMonitor, ForceAgreementMonitor, FrozenEncoderMonitor, JointMonitor

__all__ = ["SensedArm", "REFERENCE_READINGS"]

REFERENCE_READINGS = 50  # free-space wrist readings averaged into the zero at start()


class SensedArm:
    """:class:`autoinsert.robot.arm.CartesianArm` over a :class:`~autoinsert.robot.interface.RobotInterface`.

    ``controller``: the position layer's joint controller (``bsc+gec``, the
    default, needs ``gec``; ``bsc`` and ``pi`` ignore it). ``model``: the
    controller's nominal model (the default one when None).
    """

    def __init__(self, robot: RobotInterface, calibration: WristCalibration, gec: GECModel | None,
                 controller: str = "bsc+gec", model: NominalModel | None = None) -> None:
        if calibration.payload is None:
            raise ModelError("SensedArm: the wrist calibration carries no identified payload; calibrate the wrist "
                             "with the plate in the jaws (autoinsert calibrate wrist without --no-payload)")
        if controller == "bsc+gec" and gec is None:
            raise ModelError("SensedArm: controller 'bsc+gec' needs a GEC calibration")
        self.robot = robot
        self.layer = PositionLayer(robot, controller, gec=gec, payload="plate", model=model)
        self.period_s = robot.period_s
        self.calibration = calibration
        self.compensator = GravityCompensator.for_model(calibration.payload)
        self._tool_in_sensor = tool_in_sensor()
        self._std = np.sqrt(np.diag(calibration.noise_model().covariance(1)))
        self.admittance = Admittance(PlateGeometry().plate_in_tool())
        self._last: ArmSample | None = None
        nominal = model or default_model()
        self._joints = JointMonitor(nominal, robot.period_s)
        self._encoders = FrozenEncoderMonitor(nominal, nominal.resolver_step_rad, robot.period_s)
        self._step_rad = nominal.resolver_step_rad
        self._bridges = ChannelMonitor("wrist", ADC_FULL_SCALE_V)
        self._base = ChannelMonitor("base", None)
        self._agreement = ForceAgreementMonitor()
        self.faults: tuple[str, ...] = ()  # what stopped the arm (empty while it runs)

    def start(self) -> ArmSample:
        """Read the sensors, hold the current pose, and zero the wrist sensor on free-space readings."""
        state = self._watch(self.layer.start())
        bridges = []
        for _ in range(REFERENCE_READINGS):
            state = self._step()
            bridges.append(state.wrist_bridges_v)
        self.compensator.set_reference(self.calibration.read(np.array(bridges)), state.q_rad)
        self._last = self._sample(state)
        return self._last

    def command(self, target: np.ndarray) -> None:
        self.layer.command(target)

    def comply(self, compliance: Compliance | None) -> None:
        """Yield to contact as ``compliance`` says from the next tick (None: stiff); the arm stays where the
        previous mode's offset had put it."""
        self.layer.absorb_displacement()
        self.admittance.set(compliance)

    def hold(self) -> None:
        self.layer.hold()

    def at_goal(self) -> bool:
        return self.layer.at_goal()

    def tick(self) -> ArmSample:
        if self._last is not None and self.admittance.compliance is not None:
            self.layer.displacement = self.admittance.step(self._last.wrench_tool, self.period_s)
            if self.admittance.switched:  # a push reached its band, or left it: go on from where the arm is
                self.layer.recentre()
                self.admittance.rebase()
        state = self._step()
        self._last = self._cross_check(state, self._sample(state))
        return self._last

    def _cross_check(self, state: RobotState, sample: ArmSample) -> ArmSample:
        """The wrist's contact force (base axes) against the base sensor's force
        (:class:`~autoinsert.robot.monitors.ForceAgreementMonitor`); on a disagreement stop the arm, and the
        sample carries the fault."""
        if self.faults or not state.hydraulics_on:
            return sample
        seen = self._agreement.update(state.base_wrench[:3], sample.tool_pose[:3, :3] @ sample.wrench_tool[:3])
        if not seen:
            return sample
        self.stop("; ".join(seen))
        self.faults = seen
        return replace(sample, faults=seen)

    def _frozen_resolver(self, state: RobotState, volts: np.ndarray | None) -> tuple[str, ...]:
        """A valve driving a joint past everything that may hold it while its count does not move (the base
        sensor says what the joint carries): :class:`~autoinsert.robot.monitors.FrozenEncoderMonitor`."""
        if volts is None or not state.hydraulics_on:
            self._encoders.armed = False
            return ()
        counts = np.round(np.asarray(state.q_rad) / self._step_rad).astype(np.int64)
        j = self._encoders.update(counts, state.q_rad, state.base_wrench, volts)
        return () if j is None else (f"resolver_frozen j{j + 1}",)

    def stop(self, reason: str) -> None:
        """Stop at once: the robot's error state (valves to zero, hydraulics off); ticks only read after it."""
        if not self.faults:
            self.faults = (reason,)
            self.robot.error(reason)

    def _step(self) -> RobotState:
        """One period: the position layer's tick, or once stopped by a fault only a read."""
        if self.faults:
            self.layer.state = self.robot.read()
            return self.layer.state
        return self._watch(self.layer.tick())

    def _watch(self, state: RobotState) -> RobotState:
        """Run the monitors on ``state``; on a fault stop the arm (the robot's error state: hydraulics off)."""
        u = self.layer.last_command
        volts = None if u is None else np.asarray(u.dac_v)
        seen = (*state.faults, *self._joints.update(state.t_s, state.q_rad, volts),
                *self._bridges.update(state.wrist_bridges_v), *self._base.update(state.base_wrench),
                *self._frozen_resolver(state, volts))
        if seen and not self.faults:
            self.stop("; ".join(seen))
            self.faults = tuple(seen)
        return state

    def _sample(self, state: RobotState) -> ArmSample:
        reading = self.calibration.read(state.wrist_bridges_v[None, :])
        contact = self.compensator.contact_wrench(reading, state.q_rad).wrench
        R, p = self._tool_in_sensor[:3, :3], self._tool_in_sensor[:3, 3]
        F = R.T @ contact[:3]
        M = R.T @ (contact[3:] - np.cross(p, contact[:3]))  # about the tool origin, tool axes
        return ArmSample(state.t_s, state.tick, self.layer.tool_pose(), np.concatenate([F, M]), self._std,
                         self.faults or tuple(state.faults), self.layer.refusal)
