"""Valve-controlled hydraulic joints with friction, as pure numpy functions.

Actuator model (per joint), the linearised steady-state form of a servovalve
driving a rotary actuator:

- valve current ``i = 8.30e-4 A/V * V_dac`` saturating at +-8 mA; the spool
  follows it with a first-order lag ``spool_lag_s``, giving the valve opening
  ``s`` in [-1, 1];
- actuator torque ``tau_a = B (omega_max s - qdot)``, clipped at +-``max_torque``,
  with ``B = pressure_gain * max_torque / omega_max``: at stall the valve makes
  ``pressure_gain * max_torque * s`` (relief-limited), and at full opening the
  no-load speed is the joint's slew limit ``omega_max``.

Friction is applied by the testbed as a velocity constraint (stiction while
stuck, Coulomb when sliding: pybullet's zero-target velocity motor) plus a
viscous torque. Friction is internal to the joint, so it never appears in the
base-sensor wrench, as on the real arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autoinsert.robot.model import ModelError, NominalModel

__all__ = ["HydraulicParams", "FrictionParams", "default_hydraulics", "default_friction", "valve_opening", "actuator_torque"]

SERVOVALVE_MAX_A = 8.0e-3


def _check(name: str, values: tuple[float, ...], *, positive: bool) -> None:
    if len(values) != 6:
        raise ModelError(f"{name}: expected 6 values, one per joint, got {len(values)}")
    for i, v in enumerate(values):
        if not math.isfinite(v) or (v <= 0 if positive else v < 0):
            raise ModelError(f"{name}[{i}] (joint {i + 1}): must be {'> 0' if positive else '>= 0'}, got {v!r}")


@dataclass(frozen=True)
class HydraulicParams:
    """Per-joint actuator parameters; see the module docstring for the model."""

    pressure_gain: tuple[float, ...] = (4.0,) * 6
    spool_lag_s: float = 0.005
    servovalve_amp_per_volt: float = 8.30e-4

    def __post_init__(self) -> None:
        _check("HydraulicParams.pressure_gain", self.pressure_gain, positive=True)
        if not (self.spool_lag_s >= 0 and math.isfinite(self.spool_lag_s)):
            raise ModelError(f"HydraulicParams.spool_lag_s: must be >= 0, got {self.spool_lag_s!r}")


@dataclass(frozen=True)
class FrictionParams:
    """Joint friction [Nm, Nm s/rad]: stiction holds below ``stick_speed_rad_s``."""

    stiction_nm: tuple[float, ...]
    coulomb_nm: tuple[float, ...]
    viscous_nms: tuple[float, ...]
    stick_speed_rad_s: float = 2e-3

    def __post_init__(self) -> None:
        _check("FrictionParams.stiction_nm", self.stiction_nm, positive=False)
        _check("FrictionParams.coulomb_nm", self.coulomb_nm, positive=False)
        _check("FrictionParams.viscous_nms", self.viscous_nms, positive=False)
        for i, (s, c) in enumerate(zip(self.stiction_nm, self.coulomb_nm)):
            if c > s:
                raise ModelError(f"FrictionParams.coulomb_nm[{i}]: {c!r} exceeds the stiction {s!r}")

    def scaled(self, factor: float) -> "FrictionParams":
        f = float(factor)
        return FrictionParams(
            tuple(v * f for v in self.stiction_nm),
            tuple(v * f for v in self.coulomb_nm),
            tuple(v * f for v in self.viscous_nms),
            self.stick_speed_rad_s,
        )


def default_hydraulics() -> HydraulicParams:
    return HydraulicParams()


def default_friction(model: NominalModel) -> FrictionParams:
    """Friction as fractions of each joint's torque rating (hydraulic actuators: high seal friction).

    Stiction 30 %, Coulomb 22.5 % of the rated torque, viscous 2 % of it per
    rad/s. The levels are the ones measured on this very arm: "the joint
    friction of the Schilling Titan II manipulator can reach 30 % of the
    nominal actuator torque", with "a 25 % drop between the static friction
    torque and the minimum torque" (Lischinsky, Canudas-de-Wit and Morel,
    Friction compensation for an industrial hydraulic robot, IEEE Control
    Systems 19(1), 1999). The tight seals that keep the high-pressure actuators
    from leaking cause it. This friction is what leaves the legacy PI with the
    thesis' poor repeatability, about 14 mm RMS (about 1.7 mm without it); the
    Base Sensor Control cascade brings it to the resolver limit
    (benchmarks/repeatability.py measures both).
    """
    tmax = np.array([j.max_torque_nm for j in model.joints])
    return FrictionParams(tuple(0.30 * tmax), tuple(0.225 * tmax), tuple(0.02 * tmax))


def valve_opening(dac_v: np.ndarray, spool: np.ndarray, dt_s: float, params: HydraulicParams) -> np.ndarray:
    """Advance the spool opening ``s`` in [-1, 1] by ``dt_s`` towards the commanded current."""
    target = np.minimum(np.maximum(dac_v * (params.servovalve_amp_per_volt / SERVOVALVE_MAX_A), -1.0), 1.0)
    if params.spool_lag_s <= 0:
        return target
    alpha = min(1.0, dt_s / params.spool_lag_s)
    return spool + alpha * (target - spool)


def actuator_torque(
    spool: np.ndarray, qdot_rad_s: np.ndarray, max_speed_rad_s: np.ndarray, max_torque_nm: np.ndarray, gain: np.ndarray
) -> np.ndarray:
    """Actuator torque [Nm] ``B (omega_max s - qdot)`` clipped at the rated torque."""
    b = gain * max_torque_nm / max_speed_rad_s
    return np.minimum(np.maximum(b * (max_speed_rad_s * spool - qdot_rad_s), -max_torque_nm), max_torque_nm)
