"""Legacy PI joint position control: the baseline the thesis starts from.

Voltage to each servovalve from the resolver error alone, ``V = Kp e + Ki int(e)``,
with the integrator clamped (anti-windup) and the output saturated at the DAC
range. It knows nothing of friction, so joint stiction leaves the arm stopped
wherever the error's torque no longer beats it: the poor repeatability that
Base Sensor Control (``robot/bsc.py``) removes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .interface import DAC_LIMIT_V, RobotState, ValveCommand
from .model import ModelError

__all__ = ["PIGains", "JointPI"]


@dataclass(frozen=True)
class PIGains:
    """Per-joint gains: ``kp_v_per_rad`` [V/rad], ``ki_v_per_rad_s`` [V/(rad s)], integrator clamp [V].

    The defaults are a conservative legacy tuning, the same on every joint:
    60 V/rad (a position-loop gain of about 7 /s on the big joints, 1.5 V for
    a degree of error) and an integral time of 5 s (12 V/(rad s)), there to
    take out the gravity droop over a few seconds.
    """

    kp_v_per_rad: tuple[float, ...] = (60.0, 60.0, 60.0, 60.0, 60.0, 60.0)
    ki_v_per_rad_s: tuple[float, ...] = (12.0, 12.0, 12.0, 12.0, 12.0, 12.0)
    integral_limit_v: float = 5.0

    def __post_init__(self) -> None:
        for name in ("kp_v_per_rad", "ki_v_per_rad_s"):
            v = getattr(self, name)
            if len(v) != 6 or any(not math.isfinite(x) or x < 0 for x in v):
                raise ModelError(f"PIGains.{name}: expected 6 finite gains >= 0, got {v!r}")
        if not (0 <= self.integral_limit_v <= DAC_LIMIT_V):
            raise ModelError(f"PIGains.integral_limit_v: expected 0..{DAC_LIMIT_V:g} V, got {self.integral_limit_v!r}")


class JointPI:
    """Discrete PI on joint angles; call :meth:`step` once per control period."""

    def __init__(self, gains: PIGains | None = None, period_s: float = 0.01) -> None:
        self.gains = gains or PIGains()
        self.period_s = period_s
        self._kp = np.asarray(self.gains.kp_v_per_rad)
        self._ki = np.asarray(self.gains.ki_v_per_rad_s)
        self.reset()

    def reset(self, state: RobotState | None = None) -> None:
        """Forget the integrator (a new motion from rest)."""
        self._integral_v = np.zeros(6)

    def step(self, state: RobotState | np.ndarray, q_des_rad: np.ndarray) -> ValveCommand:
        """Voltages from the resolver error; ``state`` may be a RobotState or the measured angles."""
        q_meas = state.q_rad if isinstance(state, RobotState) else state
        e = np.asarray(q_des_rad) - np.asarray(q_meas)
        lim = self.gains.integral_limit_v
        self._integral_v = np.clip(self._integral_v + self._ki * e * self.period_s, -lim, lim)
        return ValveCommand.clipped(self._kp * e + self._integral_v)
