"""The pybullet testbed: the Titan II with hydraulic joints, the gripped plate and the receptacle.

:class:`PybulletTestbed` implements :class:`autoinsert.robot.interface.RobotInterface`:
``read()`` advances the physics by one 10 ms control period (``substeps``
pybullet steps with the latched servovalve command) and returns what the
sensors give. Truth (the arm's real angles, the plate's pose, contact forces)
is available through :meth:`PybulletTestbed.truth` for evaluation and tests,
never through the robot interface.

Physics settings (documented in docs/testbed.md): 1 ms time step, 10 sub-steps
per control tick, 100 solver iterations, contact ERP 0.2, friction 0.2 on the
plate and the receptacle, box primitives only. The arm's links carry no
collision shapes: only the plate (with its tubes and handle) touches the fixture.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
import pinocchio as pin
import pybullet as pb

from autoinsert.fixture import PlateGeometry, ReceptacleGeometry
from autoinsert.robot.interface import Lifecycle, LifecycleMachine, RobotState, ValveCommand
from autoinsert.robot.kinematics import Kinematics, check_joint_vector
from autoinsert.robot.model import ModelError, NominalModel, default_model
from autoinsert.robot.monitors import ADC_FULL_SCALE_V
from autoinsert.robot.urdf import DEFLECTION_JOINTS, PAYLOAD_LINK, PYBULLET_FRAME_MASS_KG, Box, PayloadBody, urdf_from_model

from .hydraulics import SERVOVALVE_MAX_A, FrictionParams, HydraulicParams, default_friction
from .sensors import BaseSensorNoise, WristBridgeModel, quantize_resolver
from .structure import StructureParams, lumped_stiffness, modal_damping, payload_load
from .true_arm import ArmErrors, resolver_reading, true_model

__all__ = [
    "PhysicsParams",
    "TestbedConfig",
    "SimTruth",
    "PybulletTestbed",
    "payload_for",
    "contact_forces_on_a",
    "static_boxes",
    "TESTBED_PAYLOADS",
]

TESTBED_PAYLOADS = ("plate", "empty", "heavy")
#: the lumped structure's stiffness and damping are worked out again once a joint has turned this far [rad]
STRUCTURE_REFRESH_RAD = 1e-3


@dataclass(frozen=True)
class PhysicsParams:
    """pybullet settings; see the module docstring for why these values."""

    time_step_s: float = 0.001
    solver_iterations: int = 100
    contact_erp: float = 0.2
    friction: float = 0.2

    def __post_init__(self) -> None:
        if not (0 < self.time_step_s <= 0.005):
            raise ModelError(f"PhysicsParams.time_step_s: expected (0, 0.005] s, got {self.time_step_s!r}")
        if not (isinstance(self.solver_iterations, int) and self.solver_iterations > 0):
            raise ModelError(f"PhysicsParams.solver_iterations: expected a positive integer, got {self.solver_iterations!r}")
        if not (0 < self.contact_erp <= 1):
            raise ModelError(f"PhysicsParams.contact_erp: expected (0, 1], got {self.contact_erp!r}")


def payload_for(name: str | PayloadBody, model: NominalModel) -> PayloadBody | None:
    """The testbed's true payload body for a payload name (or a body given directly).

    ``plate`` is the box model of the replica plate; other names of the model
    become a point-like body of the nominal mass with a small inertia.
    """
    if isinstance(name, PayloadBody):
        return name
    if name == "plate":
        return PlateGeometry().payload_body()
    spec = model.payload(name)  # raises with the list of known payloads
    if spec.mass_kg == 0:
        return None
    inertia = np.eye(3) * spec.mass_kg * 0.01
    return PayloadBody(spec.name, spec.mass_kg, spec.com_in_tool_m, tuple(map(tuple, inertia.tolist())))  # type: ignore[arg-type]


@dataclass(frozen=True)
class TestbedConfig:
    """Everything that defines one testbed; validated on construction."""

    __test__ = False  # not a pytest test class

    model: NominalModel = field(default_factory=default_model)
    payload: str | PayloadBody = "plate"
    receptacle: ReceptacleGeometry | None = field(default_factory=ReceptacleGeometry)
    q0_rad: tuple[float, ...] | None = None
    errors: ArmErrors = field(default_factory=ArmErrors.testbed_default)
    hydraulics: HydraulicParams = field(default_factory=HydraulicParams)
    friction: FrictionParams | None = None
    # the arm's structural compliance, lumped at the grip (sims/structure.py); None: rigid links
    structure: StructureParams | None = None
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    base_noise: BaseSensorNoise = field(default_factory=BaseSensorNoise)
    wrist_seed: int = 7
    seed: int = 0
    noise: bool = True
    # Hidden wrist-sensor errors (bias fx..tz [N, Nm], rotation vector of the sensor in its own axes [rad]).
    wrist_errors: tuple[tuple[float, ...], tuple[float, float, float]] | None = None

    def __post_init__(self) -> None:
        payload_for(self.payload, self.model)  # unknown payload names fail here, with the list
        if self.q0_rad is not None:
            try:
                check_joint_vector(self.model, np.asarray(self.q0_rad, dtype=float))
            except ValueError as exc:
                raise ModelError(f"TestbedConfig.q0_rad: {exc}") from None
        if self.structure is not None and any(c <= 0 for c in self.errors.joint_compliance_rad_per_nm[1:4]):
            raise ModelError(
                "TestbedConfig.structure: the lumped structure's stiffness comes from the pitch joints' compliance, "
                f"but errors.joint_compliance_rad_per_nm is {self.errors.joint_compliance_rad_per_nm!r} (joints 2-4 "
                "must be > 0)"
            )
        period = self.model.period_s / self.physics.time_step_s
        if abs(period - round(period)) > 1e-6:
            raise ModelError(
                f"PhysicsParams.time_step_s: {self.physics.time_step_s!r} s does not divide the control period {self.model.period_s!r} s"
            )


@dataclass(frozen=True)
class SimTruth:
    """Ground truth for evaluation (never given to the controller)."""

    t_s: float
    q_rad: np.ndarray
    qdot_rad_s: np.ndarray
    joint_torque_nm: np.ndarray
    tool_pose: np.ndarray  # 4x4 in base
    plate_pose_in_receptacle: np.ndarray | None
    contact_wrench_tool: np.ndarray  # [F; M] on the payload, base axes, about the tool origin
    contact_points: tuple[tuple[np.ndarray, np.ndarray, float], ...]  # (point in base, force on plate, normal force)
    wrist_wrench: np.ndarray  # true sensor-frame wrench, before noise and bridges


class PybulletTestbed(LifecycleMachine):
    """The simulated Titan II behind the robot interface."""

    def __init__(self, config: TestbedConfig | None = None) -> None:
        super().__init__()
        self.config = config or TestbedConfig()
        self.model = self.config.model
        self.period_s = self.model.period_s
        self._client: int | None = None
        self._cmd = np.zeros(6)
        self._hydraulics_on = True
        self._tick = 0
        self._substeps = int(round(self.period_s / self.config.physics.time_step_s))
        self._zeros = [0.0] * 6

    # ---------------------------------------------------------------- lifecycle
    def _on_configure(self) -> None:
        cfg = self.config
        self._true = true_model(self.model, cfg.errors)
        self._payload = payload_for(cfg.payload, self.model)
        self._truth_kin = Kinematics(self._true, self._payload)
        self._arm_kin = Kinematics(self._true, None)  # the links alone, for a payload on the compliant structure
        self._rng = np.random.default_rng(cfg.seed) if cfg.noise else None
        self._wrist = WristBridgeModel.make(self.model.wrist_noise.mean, self.model.wrist_noise.stddev, cfg.wrist_seed)
        self._friction = cfg.friction or default_friction(self.model)
        self._tmax = np.array([j.max_torque_nm for j in self.model.joints])
        self._wmax = np.array([j.max_speed_rad_s for j in self.model.joints])
        self._gain = np.asarray(cfg.hydraulics.pressure_gain)
        self._stiction = np.asarray(self._friction.stiction_nm)
        self._coulomb = np.asarray(self._friction.coulomb_nm)
        self._viscous = np.asarray(self._friction.viscous_nms)
        # Per-joint constants of the sub-step loop as plain floats: the hydraulics of sims/hydraulics.py
        # (valve_opening, actuator_torque) evaluated joint by joint, the same operations in the same order.
        hyd = cfg.hydraulics
        self._valve_scale = hyd.servovalve_amp_per_volt / SERVOVALVE_MAX_A
        lag = hyd.spool_lag_s
        self._alpha = None if lag <= 0 else min(1.0, cfg.physics.time_step_s / lag)
        self._joint_consts = list(zip(
            (self._gain * self._tmax / self._wmax).tolist(),  # B = gain tau_max / omega_max
            self._wmax.tolist(), self._tmax.tolist(), self._viscous.tolist(),
            self._stiction.tolist(), self._coulomb.tolist(),
        ))
        self._joint_consts_nominal = list(self._joint_consts)
        self._stick_speed = float(self._friction.stick_speed_rad_s)
        if self._client is not None:
            pb.disconnect(self._client)
        self._client = pb.connect(pb.DIRECT)
        self._build_world()
        q0 = np.asarray(cfg.q0_rad if cfg.q0_rad is not None else self.ready_pose(), dtype=float)
        self._reset_arm(q0)
        self._cmd = np.zeros(6)
        self._spool = [0.0] * 6
        self._hold_sent: list[float] | None = None  # the friction forces last given to the velocity motors
        self._hydraulics_on = True
        self._tick = 0
        self._t = 0.0
        self._prev_v = np.zeros(6)
        self._lock_q: list[float] | None = None
        self._external: tuple[list[float], np.ndarray | None] | None = None
        self._sense()

    def _on_activate(self) -> None:
        self._cmd = np.zeros(6)

    def _on_deactivate(self) -> None:
        self._cmd = np.zeros(6)

    def _on_shutdown(self) -> None:
        if self._client is not None:
            pb.disconnect(self._client)
            self._client = None

    def _on_error(self, reason: str) -> None:
        self._cmd = np.zeros(6)
        self._hydraulics_on = False

    # ---------------------------------------------------------------- world
    def _build_world(self) -> None:
        c = self._client
        phys = self.config.physics
        pb.setGravity(*self.model.gravity_m_s2, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=phys.time_step_s,
            numSolverIterations=phys.solver_iterations,
            numSubSteps=0,
            contactERP=phys.contact_erp,
            physicsClientId=c,
        )
        compliant = self.config.structure is not None and self._payload is not None and self._payload.mass_kg > 0
        text = urdf_from_model(self._true, self._payload, frame_mass_kg=PYBULLET_FRAME_MASS_KG,
                               compliant_payload=compliant)
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="titan2_")
        try:
            with os.fdopen(fd, "w") as fh:
                fh.write(text)
            self._arm = pb.loadURDF(
                path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
            )
        finally:
            os.unlink(path)
        names = {pb.getJointInfo(self._arm, j, physicsClientId=c)[12].decode(): j for j in range(pb.getNumJoints(self._arm, physicsClientId=c))}
        self._joints = [names[j.name] for j in self.model.joints]
        self._payload_inertia: np.ndarray | None = None
        self._structure_q: np.ndarray | None = None
        self._deflect = [names[f"{n}_link"] for n in DEFLECTION_JOINTS] if compliant else []  # by child link
        if self._deflect:  # passive: pybullet's default velocity motors off, the structure drives them
            pb.setJointMotorControlArray(self._arm, self._deflect, pb.VELOCITY_CONTROL, forces=[0.0] * len(self._deflect),
                                         physicsClientId=c)
        self._link = names
        for j in range(-1, pb.getNumJoints(self._arm, physicsClientId=c)):
            pb.changeDynamics(self._arm, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=c)
        # Bullet combines the two bodies' coefficients by product: sqrt on each gives mu.
        mu_each = math.sqrt(phys.friction)
        if PAYLOAD_LINK in names:
            pb.changeDynamics(self._arm, names[PAYLOAD_LINK], lateralFriction=mu_each, physicsClientId=c)
        self._fixture = None
        rec = self.config.receptacle
        if rec is not None:
            self._fixture = static_boxes(c, rec.boxes_in_receptacle(), rec.pose_in_base())
            pb.changeDynamics(self._fixture, -1, lateralFriction=mu_each, physicsClientId=c)
        self._payload_link = names.get(PAYLOAD_LINK)
        self._tool_fid = self._truth_kin.frame_id("tool")
        self._sensor_fid = self._truth_kin.frame_id("wrist_sensor")
        # external forces for the RNEA: zero on every joint but the sixth, which is set each tick
        self._fext = [pin.Force.Zero() for _ in range(self._truth_kin.pin_model.njoints)]
        if self._payload is not None:
            self._payload_com = np.asarray(self._payload.com_m)
            self._payload_weight = np.asarray(self.model.gravity_m_s2) * self._payload.mass_kg
        # the hidden resolver errors as arrays, for true_arm.resolver_reading (converted once, not every tick)
        err = self.config.errors
        self._errors_arrays = SimpleNamespace(
            joint_offset_rad=np.asarray(err.joint_offset_rad),
            joint_compliance_rad_per_nm=np.asarray(err.joint_compliance_rad_per_nm),
            cyclic_error_rad=np.asarray(err.cyclic_error_rad),
        )
        # the fixed frames truth() reports the plate in (computed once, the same values as each time)
        self._rec_inv = np.linalg.inv(rec.pose_in_base()) if rec is not None else None
        self._plate_in_tool = rec.plate.plate_in_tool() if rec is not None else None

    def _reset_arm(self, q: np.ndarray) -> None:
        self._hold_sent = None  # give the friction motors their forces again at the next powered step
        for j, qi in zip(self._joints, q):
            pb.resetJointState(self._arm, j, float(qi), 0.0, physicsClientId=self._client)
        for j in self._deflect:  # the structure unloaded but for the payload's weight, which it carries undeflected
            pb.resetJointState(self._arm, j, 0.0, 0.0, physicsClientId=self._client)

    def ready_pose(self) -> np.ndarray:
        """Joint angles (true arm) that hold the plate 60 mm above its seated pose, or a folded pose."""
        from autoinsert.robot.ik import IKError, solve_ik

        rec = self.config.receptacle
        seed = np.array([0.0, -0.6, 2.0, -1.35, 0.0, 0.0])
        if rec is None:
            return seed
        T = rec.pose_in_base() @ _translation(np.array(rec.plate.tool_origin_in_plate()) + [0, 0, 0.06])
        try:
            return solve_ik(self._truth_kin, T, seed).q_rad
        except IKError:
            return seed

    # ---------------------------------------------------------------- interface
    def read(self) -> RobotState:
        """Advance one control period with the latched command and return the sensed state."""
        self._require(Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.ERROR, what="read()")
        powered = self._lifecycle is Lifecycle.ACTIVE and self._hydraulics_on
        dt = self.config.physics.time_step_s
        if powered:  # the latched command's valve current, as an opening in [-1, 1]
            k = self._valve_scale
            self._valve_target = [min(max(v * k, -1.0), 1.0) for v in self._cmd.tolist()]
        for _ in range(self._substeps):
            self._substep(powered, dt)
        self._tick += 1
        self._t = self._tick * self.period_s
        return self._sense()

    def write(self, command: ValveCommand) -> None:
        """Latch servovalve voltages for the next period (only while active)."""
        if not isinstance(command, ValveCommand):
            raise TypeError(f"write() takes a ValveCommand, got {type(command).__name__}")
        self._require(Lifecycle.ACTIVE, what="write()")
        self._cmd = np.asarray(command.dac_v, dtype=float)

    def set_hydraulics(self, on: bool) -> None:
        """Switch the hydraulic supply solenoid; off drops the valves and locks the joints."""
        self._require(Lifecycle.INACTIVE, Lifecycle.ACTIVE, what="set_hydraulics()")
        self._hydraulics_on = bool(on)

    def set_supply_fraction(self, fraction: float) -> None:
        """Simulator-only: the hydraulic supply at ``fraction`` of its pressure from now on (a fault; 1 is
        nominal). The relief-limited stall torque scales with the pressure, the valves' flow (the speed at an
        opening) with its square root, so the pressure-flow damping B with the square root too."""
        if not (0.0 <= fraction <= 1.0):
            raise ValueError(f"set_supply_fraction: expected a fraction in [0, 1], got {fraction!r}")
        f, r = float(fraction), math.sqrt(float(fraction))
        self._joint_consts = [(b * r, wmax * r, tmax * f, visc, stiction, coulomb)
                              for b, wmax, tmax, visc, stiction, coulomb in self._joint_consts_nominal]

    def push_payload(self, force_world_n: np.ndarray | None, point_world_m: np.ndarray | None = None) -> None:
        """Simulator-only: an external force [N, base axes] on the payload at ``point_world_m`` (default its
        origin) in every physics step from now on, until called with None (for measuring the arm's stiffness)."""
        if force_world_n is None:
            self._external = None
            return
        if self._payload_link is None:
            raise ValueError("push_payload: this testbed has no payload")
        f = np.asarray(force_world_n, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"push_payload: expected a finite 3-vector force, got {force_world_n!r}")
        point = None if point_world_m is None else np.asarray(point_world_m, dtype=float)
        self._external = (f.tolist(), point)

    def wrist_bridge_map(self) -> np.ndarray:
        """Simulator-only: the hidden 8x6 map from sensor-frame wrench to bridge volts (for injecting faults)."""
        return np.asarray(self._wrist._bridge_map)

    # ---------------------------------------------------------------- physics
    def _substep(self, powered: bool, dt: float) -> None:
        c, arm, js = self._client, self._arm, self._joints
        states = pb.getJointStates(arm, js, physicsClientId=c)
        if powered:
            self._lock_q = None
            # the spool lags the valve current (hydraulics.valve_opening), the actuator makes B (w_max s - qdot)
            # clipped at the rating minus the viscous drag (hydraulics.actuator_torque), friction holds
            alpha, stick = self._alpha, self._stick_speed
            spool, tau, hold = [], [], []
            for s, t, st, (b, wmax, tmax, visc, stiction, coulomb) in zip(
                self._spool, self._valve_target, states, self._joint_consts
            ):
                if alpha is not None:
                    s = s + alpha * (t - s)
                else:
                    s = t
                vj = st[1]
                spool.append(s)
                tau.append(min(max(b * (wmax * s - vj), -tmax), tmax) - visc * vj)
                hold.append(stiction if abs(vj) < stick else coulomb)
            self._spool = spool
            if hold != self._hold_sent:  # the friction motors keep their settings from step to step
                pb.setJointMotorControlArray(
                    arm, js, pb.VELOCITY_CONTROL, targetVelocities=self._zeros, forces=hold, physicsClientId=c
                )
                self._hold_sent = hold
            pb.setJointMotorControlArray(arm, js, pb.TORQUE_CONTROL, forces=tau, physicsClientId=c)
        else:
            # Valves centred, supply off: the pilot-operated check valves lock the joints where they are.
            self._spool = [0.0] * 6
            self._hold_sent = None  # the position lock replaces the friction motors
            if self._lock_q is None:
                self._lock_q = [st[0] for st in states]
            pb.setJointMotorControlArray(
                arm, js, pb.POSITION_CONTROL, targetPositions=self._lock_q, targetVelocities=self._zeros,
                forces=self._tmax.tolist(), physicsClientId=c,
            )
        if self._deflect:
            self._drive_structure()
        if self._external is not None:
            force, point = self._external
            if point is None:
                point = pb.getLinkState(arm, self._payload_link, physicsClientId=c)[4]
            pb.applyExternalForce(arm, self._payload_link, force, list(point), pb.WORLD_FRAME, physicsClientId=c)
        self._prev_v = [st[1] for st in states]
        pb.stepSimulation(physicsClientId=c)

    def _drive_structure(self) -> None:
        """The lumped structure's spring and damping on the deflection joints: structure.deflection_torques in
        plain floats (three joints a physics step: numpy's per-call cost would be most of it)."""
        c, arm = self._client, self._arm
        states = pb.getJointStates(arm, self._deflect, physicsClientId=c)
        x = [st[0] for st in states] + [st[1] for st in states]
        tau = [-load - sum(g * xj for g, xj in zip(row, x)) for load, row in zip(self._static_load_l, self._gains_l)]
        pb.setJointMotorControlArray(arm, self._deflect, pb.TORQUE_CONTROL, forces=tau, physicsClientId=c)

    def _contacts(self) -> tuple[np.ndarray, tuple[tuple[np.ndarray, np.ndarray, float], ...]]:
        """Contact forces on the payload: points (base frame) and forces acting on the plate."""
        if self._fixture is None or self._payload_link is None:
            return np.zeros(6), ()
        pts = pb.getContactPoints(self._arm, self._fixture, self._payload_link, -1, physicsClientId=self._client)
        return np.zeros(6), tuple(contact_forces_on_a(pts, self._arm, self._fixture))

    def _sense(self) -> RobotState:
        c = self._client
        states = pb.getJointStates(self._arm, self._joints, physicsClientId=c)
        q = np.array([s[0] for s in states])
        v = np.array([s[1] for s in states])
        a = (v - self._prev_v) / self.config.physics.time_step_s
        kin = self._truth_kin
        _, contacts = self._contacts()
        # External wrench on joint 6 (which carries the payload), in its local frame.
        kin.update(q)
        o_m6 = kin.data.oMi[6]
        # the sum of Force(f, p x f) over the contacts, added in the same order in floats (as Eigen does)
        fx = fy = fz = mx = my = mz = 0.0
        for point, force, _ in contacts:
            (px, py, pz), (gx, gy, gz) = point.tolist(), force.tolist()
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            mx, my, mz = mx + (py * gz - pz * gy), my + (pz * gx - px * gz), mz + (px * gy - py * gx)
        f_world = pin.Force(np.array((fx, fy, fz)), np.array((mx, my, mz)))
        if self._external is not None:  # a push on the payload loads the arm as a contact does
            push_n, at = self._external
            at_m = np.asarray(pb.getLinkState(self._arm, self._payload_link, physicsClientId=c)[4]) if at is None else at
            f_world = f_world + pin.Force(np.asarray(push_n), _cross(at_m, np.asarray(push_n)))
        if self._deflect:
            tau, base, load = self._compliant_loads(q, v, a, f_world)
        else:
            fext = self._fext
            fext[6] = o_m6.actInv(f_world)
            tau = pin.rnea(kin.pin_model, kin.data, q, v, a, fext)
            # Base sensor: the wrench the arm exerts on its base = -(wrench base -> link 1), at the base origin.
            w_b = -kin.data.oMi[1].act(kin.data.f[1])
            base = np.concatenate([w_b.linear, w_b.angular])
            load = tau
        wrist = self._wrist_wrench(q, f_world)
        sensed = wrist
        if self.config.wrist_errors is not None:
            bias, rotvec = self.config.wrist_errors
            R = pin.exp3(np.asarray(rotvec, dtype=float))
            sensed = np.concatenate([R.T @ wrist[:3], R.T @ wrist[3:]]) + np.asarray(bias, dtype=float)
        reading = resolver_reading(q, load, self._errors_arrays)
        q_meas = quantize_resolver(reading, self.model.resolver_counts_per_rev)
        rng = self._rng
        self._last_truth = (q, v, tau, f_world, contacts, wrist)
        return RobotState(
            t_s=self._t if hasattr(self, "_t") else 0.0,
            tick=self._tick,
            q_rad=q_meas,
            base_wrench=base + self.config.base_noise.sample(rng),
            wrist_bridges_v=np.clip(self._wrist.bridges(sensed, rng), -ADC_FULL_SCALE_V, ADC_FULL_SCALE_V),  # the ADC's range
            hydraulics_on=self._hydraulics_on,
        )

    def _compliant_loads(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         f_contact_world: pin.Force) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint torques, base wrench and the resolvers' load torques with the payload on the structure's spring.

        The arm carries the payload's weight and the contact through the spring; the payload's own inertia
        reaches the arm filtered by it and is left out (quasi-static, as the wrist sensor's model). A contact
        bends the structure (the deflection joints), not the joints the resolvers read, so the resolvers' elastic
        term sees the weight alone. ``self._truth_kin`` is updated at ``q``.
        """
        arm = self._arm_kin
        o_m6 = self._truth_kin.data.oMi[6]
        com = self._truth_kin.data.oMf[self._tool_fid].act(self._payload_com)
        weight = pin.Force(self._payload_weight, _cross(com, self._payload_weight))
        self._update_structure(q)
        fext = self._fext
        fext[6] = o_m6.actInv(weight)
        load = pin.rnea(arm.pin_model, arm.data, q, v, a, fext).copy()
        fext[6] = o_m6.actInv(weight + f_contact_world)
        tau = pin.rnea(arm.pin_model, arm.data, q, v, a, fext)
        w_b = -arm.data.oMi[1].act(arm.data.f[1])
        return tau, np.concatenate([w_b.linear, w_b.angular]), load

    def _update_structure(self, q: np.ndarray) -> None:
        """The structure's static load at the arm's pose, every tick, and its stiffness and damping once the
        arm has turned a joint by :data:`STRUCTURE_REFRESH_RAD` since they were worked out (they change with
        the pose as slowly as the Jacobian; ``self._truth_kin`` updated at ``q``)."""
        kin = self._truth_kin
        structure = self.config.structure
        assert structure is not None and self._payload is not None
        if self._structure_q is None or float(np.max(np.abs(q - self._structure_q))) > STRUCTURE_REFRESH_RAD:
            J = pin.computeFrameJacobian(kin.pin_model, kin.data, q, self._tool_fid, pin.LOCAL)
            self._stiffness = lumped_stiffness(J, self._errors_arrays.joint_compliance_rad_per_nm)
            if self._payload_inertia is None:  # the payload's spatial inertia at the tool origin, tool axes
                p = self._payload
                self._payload_inertia = pin.Inertia(p.mass_kg, np.asarray(p.com_m), np.asarray(p.inertia_kgm2)).matrix()
            self._damping = modal_damping(self._stiffness, self._payload_inertia, structure.damping_ratio)
            self._gains_l = np.hstack([self._stiffness, self._damping]).tolist()  # rows [K | D] for (q, v)
            self._structure_q = q.copy()
        self._static_load_l = payload_load(kin.data.oMf[self._tool_fid].rotation, self._payload_com,
                                           self._payload_weight).tolist()

    def _wrist_wrench(self, q: np.ndarray, f_contact_world: pin.Force) -> np.ndarray:
        """True wrench the payload exerts on the wrist sensor, sensor axes, about its origin (quasi-static)."""
        kin = self._truth_kin
        o_ms = kin.data.oMf[self._sensor_fid]
        f = f_contact_world
        if self._payload is not None:
            o_mt = kin.data.oMf[self._tool_fid]
            com = o_mt.act(self._payload_com)
            grav = self._payload_weight
            f = f + pin.Force(grav, _cross(com, grav))
        w = o_ms.actInv(f)
        return np.concatenate([w.linear, w.angular])

    # ---------------------------------------------------------------- truth
    def place(self, q_true_rad: np.ndarray) -> RobotState:
        """Teleport the (inactive) arm to true joint angles, at rest; for building measurement sets.

        A simulator-only operation (the theodolite experiment poses the arm and
        waits): returns what the sensors read there.
        """
        self._require(Lifecycle.INACTIVE, what="place()")
        q = check_joint_vector(self._true, np.asarray(q_true_rad, dtype=float))
        self._reset_arm(q)
        self._lock_q = None
        self._prev_v = np.zeros(6)
        return self._sense()

    def truth(self) -> SimTruth:
        """Ground truth at the current tick, for evaluation and tests only."""
        self._require(Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.ERROR, what="truth()")
        q, v, tau, f_world, contacts, wrist = self._last_truth
        kin = self._truth_kin
        kin.update(q)
        o_mt = kin.data.oMf[self._tool_fid]
        tool = o_mt.homogeneous.copy()
        plate_pose = None
        rec = self.config.receptacle
        if rec is not None and self._payload is not None and self._payload.name == "plate":
            plate_pose = self._rec_inv @ self._payload_pose(tool) @ self._plate_in_tool
        w_tool = pin.SE3(np.eye(3), o_mt.translation).actInv(f_world)
        return SimTruth(
            t_s=self._t,
            q_rad=q.copy(),
            qdot_rad_s=v.copy(),
            joint_torque_nm=np.asarray(tau).copy(),
            tool_pose=tool,
            plate_pose_in_receptacle=plate_pose,
            contact_wrench_tool=np.concatenate([w_tool.linear, w_tool.angular]),
            contact_points=contacts,
            wrist_wrench=wrist.copy(),
        )

    def _payload_pose(self, tool: np.ndarray) -> np.ndarray:
        """The payload frame in the base: the tool's, deflected by the structure if it is compliant."""
        if not self._deflect:
            return tool
        pos, orn = pb.getLinkState(self._arm, self._payload_link, physicsClientId=self._client)[4:6]
        T = np.eye(4)
        T[:3, :3] = np.reshape(pb.getMatrixFromQuaternion(orn), (3, 3))
        T[:3, 3] = pos
        return T

    def __enter__(self) -> "PybulletTestbed":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()

    def __del__(self) -> None:
        if getattr(self, "_client", None) is not None:
            try:
                pb.disconnect(self._client)
            except Exception:  # interpreter shutdown
                pass


def contact_forces_on_a(points: Any, body_a: int, body_b: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(point on A, force on A, normal force) for each pybullet contact point of ``getContactPoints(A, B)``.

    pybullet flips the normal with the query order but reports the friction
    vectors as the force on the body created first, whatever the order
    (checked in tests/sims/test_contacts.py), hence the sign.
    """
    friction_sign = 1.0 if body_a < body_b else -1.0
    out = []
    for p in points:  # in floats, the same operations as (d1 f1 + d2 f2) and n fn + sign friction on 3-vectors
        (n0, n1, n2), fn = p[7], p[9]
        (a0, a1, a2), f1, (b0, b1, b2), f2 = p[11], p[10], p[13], p[12]
        force = np.array((n0 * fn + friction_sign * (a0 * f1 + b0 * f2),
                          n1 * fn + friction_sign * (a1 * f1 + b1 * f2),
                          n2 * fn + friction_sign * (a2 * f1 + b2 * f2)))
        out.append((np.asarray(p[5]), force, float(fn)))
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs tens of microseconds on 3-vectors, once a tick matters)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _translation(xyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


def static_boxes(client: int, boxes: tuple[Box, ...], pose: np.ndarray) -> int:
    """One static multibody made of box primitives, placed at ``pose`` (4x4) in the world."""
    quats = [pb.getQuaternionFromEuler(b.rpy_rad) for b in boxes]
    shape = pb.createCollisionShapeArray(
        shapeTypes=[pb.GEOM_BOX] * len(boxes),
        halfExtents=[[s / 2 for s in b.size_m] for b in boxes],
        collisionFramePositions=[list(b.xyz_m) for b in boxes],
        collisionFrameOrientations=quats,
        physicsClientId=client,
    )
    rot = pin.Quaternion(pose[:3, :3])
    return pb.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=shape,
        basePosition=pose[:3, 3].tolist(),
        baseOrientation=[rot.x, rot.y, rot.z, rot.w],
        physicsClientId=client,
    )

