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
it. The method is model-free: it uses only the nominal kinematics (joint axes
and origins), the base wrench and the resolver angles; no friction, mass or
actuator model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pinocchio as pin

from .interface import DAC_LIMIT_V, RobotState, ValveCommand
from .kinematics import Kinematics
from .model import ModelError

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
    moment_at_o = w[3:] - np.cross(o, w[:3])  # M about o_i = M - o_i x F
    return -np.einsum("ij,ij->i", a, moment_at_o)


def joint_axes_and_origins(kin: Kinematics, q_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origins [m] and unit axes of the six joints in base axes at ``q_rad`` (nominal pinocchio FK).

    The axis of joint ``i`` is the angular part of its column of the world
    Jacobian; its origin the translation of its placement ``oMi``.
    """
    q = np.asarray(q_rad, dtype=float)
    m, d = kin.pin_model, kin.data
    pin.computeJointJacobians(m, d, q)  # also runs forward kinematics
    origins = np.array([d.oMi[i].translation for i in range(1, m.njoints)])
    J = pin.getJointJacobian(m, d, m.njoints - 1, pin.ReferenceFrame.WORLD)
    axes = J[3:, : m.nv].T.copy()
    return origins, axes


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

    - ``kp_nm_per_rad``, ``ki_nm_per_rad_s``; its integral is clamped at
      ``outer_integral_limit_nm``.

    Inner torque loop (torque error [Nm] to valve volts):

    - ``kt_v_per_nm`` proportional, ``kti_v_per_nm_s`` integral; the
      integrator (which ends up holding the valve where the joint carries its
      load) is clamped at ``inner_integral_limit_v``.

    ``wrench_filter_s``: time constant [s] of the first-order low-pass filter
    on the base wrench (the sensor noise, about 1 N and 0.5 Nm per reading,
    would otherwise reach the valves through the torque gains).
    """

    kp_nm_per_rad: tuple[float, ...] = (6.0e4, 8.0e4, 3.0e4, 1.4e4, 1.4e4, 1.7e3)
    ki_nm_per_rad_s: tuple[float, ...] = (6.0e4, 8.0e4, 3.0e4, 1.4e4, 1.4e4, 1.7e3)
    kt_v_per_nm: tuple[float, ...] = (1.0e-3, 0.8e-3, 2.0e-3, 4.0e-3, 4.0e-3, 3.0e-2)
    kti_v_per_nm_s: tuple[float, ...] = (1.0e-2, 0.8e-2, 2.0e-2, 4.0e-2, 4.0e-2, 3.0e-1)
    outer_integral_limit_nm: tuple[float, ...] = (1000.0, 1500.0, 600.0, 300.0, 300.0, 40.0)
    inner_integral_limit_v: float = 8.0
    wrench_filter_s: float = 0.03

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                _six(f.name, v)
        if not (isinstance(self.inner_integral_limit_v, (int, float)) and 0 <= self.inner_integral_limit_v <= DAC_LIMIT_V):
            raise ModelError(f"BSCGains.inner_integral_limit_v: expected 0..{DAC_LIMIT_V:g} V, got {self.inner_integral_limit_v!r}")
        if not (isinstance(self.wrench_filter_s, (int, float)) and math.isfinite(self.wrench_filter_s) and self.wrench_filter_s >= 0):
            raise ModelError(f"BSCGains.wrench_filter_s: expected a finite time >= 0 s, got {self.wrench_filter_s!r}")


class BaseSensorControl:
    """BSC joint controller (a :class:`~autoinsert.robot.joint_control.JointController`).

    ``kinematics``: the controller's (nominal) model, used only for the joint
    axes and origins; any payload it carries is irrelevant. Call
    :meth:`reset` with the current state before the first :meth:`step`.
    """

    def __init__(self, gains: BSCGains | None = None, kinematics: Kinematics | None = None, period_s: float = 0.01) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ModelError(f"BaseSensorControl.period_s: expected a positive period, got {period_s!r}")
        self.gains = gains or BSCGains()
        self.kin = kinematics or Kinematics()
        self.period_s = period_s
        g = self.gains
        self._kp = np.asarray(g.kp_nm_per_rad)
        self._ki = np.asarray(g.ki_nm_per_rad_s)
        self._kt = np.asarray(g.kt_v_per_nm)
        self._kti = np.asarray(g.kti_v_per_nm_s)
        self._outer_lim = np.asarray(g.outer_integral_limit_nm)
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
        return joint_torques_from_base_wrench(np.asarray(wrench) - self._ref_wrench, origins, axes)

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
        self._outer_i = np.clip(self._outer_i + self._ki * e * dt, -self._outer_lim, self._outer_lim)
        dtau_des = self._kp * e + self._outer_i
        err = dtau_des - dtau_hat
        lim = self.gains.inner_integral_limit_v
        self._inner_i = np.clip(self._inner_i + self._kti * err * dt, -lim, lim)
        v = np.clip(self._inner_i + self._kt * err, -DAC_LIMIT_V, DAC_LIMIT_V)
        self._last_v = v
        self.torque_estimate_nm = dtau_hat
        self.torque_desired_nm = dtau_des
        return ValveCommand.clipped(v)
