"""Base Sensor Control (BSC): joint torque control from the base force/torque sensor.

Thesis section 3.2 (Morel 1996; Iagnemma 1997). The wrench the arm exerts on
its base is the sum of gravity, motion and payload wrenches (eq. 3-5); joint
friction is internal to the arm and never reaches the base sensor. For slow,
fine motion the dynamic wrenches are neglected and the gravity wrench is taken
as its value at the start of the motion, so the torque carried by joint ``i``
is the base moment about that joint's origin projected on its axis (eq. 3-7)::

    tau_i = -a_i . (M_b - o_i x F_b)

with ``o_i`` and ``a_i`` the origin and unit axis of joint ``i`` in base
axes (nominal kinematics at the resolver angles) and ``[F_b, M_b]`` the base
wrench about the base origin.

The controller (thesis Figure 15) is a cascade, one loop per joint:

- outer position loop: PI on the resolver error, producing the desired
  change of joint torque ``dtau_des = Kp e + Ki int(e)`` [Nm];
- inner torque loop: PI on the torque error ``dtau_des - dtau_hat`` producing
  the servovalve voltage, where ``dtau_hat`` is the eq. 3-7 estimate from the
  (low-pass filtered) base wrench minus the wrench measured at :meth:`reset`.

While a joint is stuck in its stiction the base sensor sees no change, so the
torque error stays and the inner integrator drives the valve through the
stiction until the joint moves: the torque loop regulates the torque that
reaches the links, whatever the friction, and the arm settles where the
position error is nulled rather than wherever the friction happened to catch
it. Once a joint reads the count nearest its target its integrators hold
(``BSCGains.hold_band_rad``), so the valve is not walked back through the
stiction into a stick-slip hunt. The method is model-free: it uses only the
nominal kinematics (joint axes and origins), the base wrench and the
resolver angles; no friction, mass or actuator model.

What the testbed shows (``benchmarks/repeatability.py``): the cascade brings
the joints to their target counts, at the resolver limit, where the legacy PI
is left several counts away in its stiction. In the simulator the estimate
itself contributes little to that: the valve-driven actuator is close to a
velocity source (its pressure-flow damping dwarfs the link inertia, a time
constant of about 10 ms), so the torque a joint transmits, all the base
sensor can see, changes only with gravity and brief accelerations, and the
benchmark's ``--ablation`` (the same cascade with ``estimate_weight`` zero)
scatters about as little. The improvement comes from the loop: a stiff,
integrating drive of the valve through the stiction plus the in-position
hold. The simulator has no oil compliance or structural resonance, which on
the real arm bound a position loop's gain, so a stiffly retuned plain PI
would do about as well here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from .interface import DAC_LIMIT_V, RobotState, ValveCommand
from .kinematics import Kinematics
from .model import ModelError, NominalModel

__all__ = [
    "BSCGains",
    "BaseSensorControl",
    "joint_torques_from_base_wrench",
    "joint_axes_and_origins",
]


def joint_torques_from_base_wrench(wrench: np.ndarray, origins_m: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Joint torques [Nm] carried by each joint, from the base wrench (thesis eq. 3-7).

    ``wrench`` = [Fx Fy Fz Mx My Mz] (N, Nm) that the arm exerts on its base,
    base axes, moments about the base origin; ``origins_m`` (n x 3, m) and
    ``axes`` (n x 3, unit) the joint origins and axes in base axes. Returns
    ``tau_i = -a_i . (M - o_i x F)``: the torque the joint transmits to the
    links outboard of it, in the sign of the holding torque (the actuator
    torque that balances the loads, as pinocchio's gravity torque).
    """
    w = np.asarray(wrench, dtype=float)
    if w.shape != (6,):
        raise ValueError(f"wrench: expected 6 components [F; M], got shape {w.shape}")
    o = np.atleast_2d(np.asarray(origins_m, dtype=float))
    a = np.atleast_2d(np.asarray(axes, dtype=float))
    if o.shape != a.shape or o.shape[1] != 3:
        raise ValueError(f"origins_m and axes: expected matching n x 3 arrays, got {o.shape} and {a.shape}")
    f = w[:3]
    o_x_f = np.column_stack((o[:, 1] * f[2] - o[:, 2] * f[1], o[:, 2] * f[0] - o[:, 0] * f[2], o[:, 0] * f[1] - o[:, 1] * f[0]))
    moment_at_o = w[3:] - o_x_f  # the moment about o_i: M - o_i x F
    return -np.sum(a * moment_at_o, axis=1)


def _joint_torques(w: np.ndarray, o: np.ndarray, a: np.ndarray) -> np.ndarray:
    """:func:`joint_torques_from_base_wrench` without the argument checks (the controller's per-tick path)."""
    f0, f1, f2 = float(w[0]), float(w[1]), float(w[2])
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    mx = w[3] - (oy * f2 - oz * f1)
    my = w[4] - (oz * f0 - ox * f2)
    mz = w[5] - (ox * f1 - oy * f0)
    return -(a[:, 0] * mx + a[:, 1] * my + a[:, 2] * mz)


def joint_axes_and_origins(kin: Kinematics, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins [m] and unit axes of the six joints in base axes at ``q_rad`` (nominal pinocchio FK).

    The origin of joint ``i`` is the translation of its placement ``oMi``, its
    axis the model's joint axis (in the joint frame) rotated into base axes.
    """
    q = np.asarray(q_rad, dtype=float)
    m, d = kin.pin_model, kin.data
    pin.forwardKinematics(m, d, q)
    n = m.njoints - 1
    origins = np.empty((n, 3))
    rotations = np.empty((n, 3, 3))
    oMi = d.oMi
    for i in range(n):
        placement = oMi[i + 1]
        origins[i] = placement.translation
        rotations[i] = placement.rotation
    axes = np.einsum("nij,nj->ni", rotations, _local_axes(kin))
    return origins, axes


def _local_axes(kin: Kinematics) -> np.ndarray:
    """Unit joint axes in their own joint frames (from the model the URDF was built from)."""
    cached = getattr(kin, "_bsc_local_axes", None)
    if cached is None:
        a = np.array([j.axis for j in kin.model.joints], dtype=float)
        cached = a / np.linalg.norm(a, axis=1, keepdims=True)
        kin._bsc_local_axes = cached  # type: ignore[attr-defined]
    return cached


def _six(name: str, value: tuple[float, ...], *, positive: bool = False) -> None:
    if len(value) != 6:
        raise ModelError(f"BSCGains.{name}: expected 6 values, one per joint, got {value!r}")
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (positive and v == 0):
            bound = "> 0" if positive else ">= 0"
            raise ModelError(f"BSCGains.{name}[{i}] (joint {i + 1}): expected a finite number {bound}, got {v!r}")


@dataclass(frozen=True)
class BSCGains:
    """Per-joint gains of the BSC cascade (units in the names).

    Outer position loop (resolver error ``e`` [rad] to desired torque change [Nm]):
    ``kp_nm_per_rad``, ``ki_nm_per_rad_s``, the integral clamped at
    ``outer_integral_limit_nm`` [Nm].

    Inner torque loop (torque error [Nm] to valve volts): ``kt_v_per_nm``
    proportional, ``kti_v_per_nm_s`` integral, the integrator (which ends up
    holding the valve where the joint carries its load) clamped at
    ``inner_integral_limit_v`` [V].

    ``hold_band_rad``: while a joint's resolver error is inside it, both its
    integrators hold (in position: the joint reads the count nearest its
    target, so there is nothing left to resolve and integrating would only
    walk the valve through the stiction into a stick-slip hunt).
    ``wrench_filter_s``: time constant [s] of a first-order low-pass filter on
    the base wrench (0: none).

    The defaults were designed per joint from the nominal ratings alone, with
    ``T`` = 0.415 x rated torque per volt (stall torque per volt: the valve is
    assumed to reach the rated torque at about a quarter opening) and
    ``c`` = 0.104 x slew rate per volt (no-load speed per volt, from the 8.3e-4
    A/V servo amplifier over the 8 mA valve rating): inner ``kt = 0.5 / T`` and
    ``kti = 3 kt`` per second; outer ``kp = (w_c / c) T / 0.5`` for a
    position-loop crossover ``w_c`` of 20 rad/s on joints 1-3 and 30 rad/s on the
    wrist, ``ki = kp`` per second; the outer clamps allow half the rated torque.

    ``estimate_weight`` (0..1 per joint) scales the base-sensor estimate in the
    torque error; 0 runs that joint's cascade on the position error alone.
    Joint 6 defaults to 0: its torque (68 Nm rated, the plate's centre of mass
    on its axis) cannot be resolved from the base, whose eq. 3-7 estimate for
    it is dominated by the weight of the inboard links as soon as joint 5
    moves (about 12 Nm per degree: the constant-gravity assumption of fine
    motion fails first there).
    """

    kp_nm_per_rad: tuple[float, ...] = (3.1e5, 4.2e5, 1.0e5, 3.2e4, 3.2e4, 2.6e3)
    ki_nm_per_rad_s: tuple[float, ...] = (3.1e5, 4.2e5, 1.0e5, 3.2e4, 3.2e4, 2.6e3)
    kt_v_per_nm: tuple[float, ...] = (5.5e-4, 4.2e-4, 1.0e-3, 2.2e-3, 2.2e-3, 1.8e-2)
    kti_v_per_nm_s: tuple[float, ...] = (1.65e-3, 1.25e-3, 3.0e-3, 6.5e-3, 6.5e-3, 5.3e-2)
    outer_integral_limit_nm: tuple[float, ...] = (1100.0, 1450.0, 600.0, 280.0, 280.0, 34.0)
    estimate_weight: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 0.0)
    inner_integral_limit_v: float = 8.0
    hold_band_rad: float = 0.6 * 2.0 * math.pi / 4096
    wrench_filter_s: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                _six(f.name, v)
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ModelError(f"BSCGains.{f.name}: expected a finite number >= 0, got {v!r}")
        for i, w in enumerate(self.estimate_weight):
            if w > 1.0:
                raise ModelError(f"BSCGains.estimate_weight[{i}] (joint {i + 1}): expected 0..1, got {w!r}")
        if self.inner_integral_limit_v > DAC_LIMIT_V:
            raise ModelError(f"BSCGains.inner_integral_limit_v: expected 0..{DAC_LIMIT_V:g} V, got {self.inner_integral_limit_v!r}")


class BaseSensorControl:
    """BSC joint controller (a :class:`~autoinsert.robot.joint_control.JointController`).

    ``model`` (or a ready ``kinematics``): the controller's nominal model,
    used only for the joint axes and origins (any payload is irrelevant);
    the default model when neither is given. Call
    :meth:`reset` with the current state before the first :meth:`step`.
    """

    def __init__(
        self,
        gains: BSCGains | None = None,
        *,
        model: NominalModel | None = None,
        kinematics: Kinematics | None = None,
        period_s: float = 0.01,
    ) -> None:
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ModelError(f"BaseSensorControl.period_s: expected a positive period [s], got {period_s!r}")
        self.gains = gains or BSCGains()
        self.kin = kinematics or Kinematics(model)
        self.period_s = period_s
        g = self.gains
        self._kp = np.asarray(g.kp_nm_per_rad)
        self._ki = np.asarray(g.ki_nm_per_rad_s)
        self._kt = np.asarray(g.kt_v_per_nm)
        self._kti = np.asarray(g.kti_v_per_nm_s)
        self._outer_lim = np.asarray(g.outer_integral_limit_nm)
        self._w_est = np.asarray(g.estimate_weight)
        self._alpha = 1.0 if g.wrench_filter_s <= 0 else 1.0 - math.exp(-period_s / g.wrench_filter_s)
        self._ref_wrench: np.ndarray | None = None
        self._last_v = np.zeros(6)
        self.torque_estimate_nm = np.zeros(6)  # last dtau_hat, for logging
        self.torque_desired_nm = np.zeros(6)  # last dtau_des, for logging

    def reset(self, state: RobotState) -> None:
        """Start a motion from ``state``: its base wrench becomes the gravity reference.

        The outer integral is forgotten; the inner integrator starts from the
        voltage last commanded (zero for a new controller) so that a reset
        while the arm is held does not drop it (bumpless transfer).
        """
        w = np.asarray(state.base_wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"BaseSensorControl.reset: base wrench must be 6 finite numbers, got {w!r}")
        self._ref_wrench = w.copy()
        self._wrench_f = w.copy()
        self._outer_i = np.zeros(6)
        self._inner_i = np.clip(self._last_v, -self.gains.inner_integral_limit_v, self.gains.inner_integral_limit_v)

    def torque_change(self, q_rad: np.ndarray, wrench: np.ndarray) -> np.ndarray:
        """Estimated change of joint torques [Nm] since :meth:`reset` (eq. 3-7 on ``wrench - W_ref``)."""
        if self._ref_wrench is None:
            raise RuntimeError("BaseSensorControl: call reset(state) before using the controller")
        origins, axes = joint_axes_and_origins(self.kin, q_rad)
        return _joint_torques(np.asarray(wrench, dtype=float) - self._ref_wrench, origins, axes)

    def step(self, state: RobotState, q_des_rad: np.ndarray) -> ValveCommand:
        """Valve voltages for this tick from the resolver error and the base-sensor torque estimate."""
        if self._ref_wrench is None:
            raise RuntimeError("BaseSensorControl: call reset(state) before step()")
        q = np.asarray(state.q_rad, dtype=float)
        q_des = np.asarray(q_des_rad, dtype=float)
        if q_des.shape != (6,) or not np.all(np.isfinite(q_des)):
            raise ValueError(f"BaseSensorControl.step: q_des_rad must be 6 finite angles, got {q_des_rad!r}")
        dt = self.period_s
        self._wrench_f = self._wrench_f + self._alpha * (np.asarray(state.base_wrench, dtype=float) - self._wrench_f)
        dtau_hat = self.torque_change(q, self._wrench_f)
        e = q_des - q
        run = np.abs(e) >= self.gains.hold_band_rad
        # np.minimum(np.maximum(...)) is np.clip, without its per-call overhead
        self._outer_i = np.where(run, np.minimum(np.maximum(self._outer_i + self._ki * e * dt, -self._outer_lim), self._outer_lim),
                                 self._outer_i)
        dtau_des = self._kp * e + self._outer_i
        err = dtau_des - self._w_est * dtau_hat
        lim = self.gains.inner_integral_limit_v
        self._inner_i = np.where(run, np.minimum(np.maximum(self._inner_i + self._kti * err * dt, -lim), lim), self._inner_i)
        v = np.minimum(np.maximum(self._inner_i + self._kt * err, -DAC_LIMIT_V), DAC_LIMIT_V)
        self._last_v = v
        self.torque_estimate_nm = dtau_hat
        self.torque_desired_nm = dtau_des
        return ValveCommand.clipped(v)
