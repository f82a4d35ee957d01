"""The testbed's sensor models: resolvers, the AMTI base sensor and the JR3 wrist bridges.

Each turns the simulator's truth into what the real sensor would give, and
nothing more: quantized angles, a noisy base wrench, and eight uncalibrated
bridge voltages produced through a coupled calibration the controller does
not know (it must identify it, thesis eq. 2-2 to 2-4).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from autoinsert.perception.wrist import combination_matrix  # eq. 2-2, defined once, on the controller's side
from autoinsert.robot.model import ModelError

__all__ = [
    "quantize_resolver",
    "combination_matrix",
    "WristBridgeModel",
    "BaseSensorNoise",
]


def quantize_resolver(q_rad: np.ndarray, counts_per_rev: int) -> np.ndarray:
    """Angles as a resolver-to-digital converter reports them: whole counts of 2 pi / counts_per_rev."""
    step = 2.0 * math.pi / counts_per_rev
    return np.round(np.asarray(q_rad) / step) * step


@dataclass(frozen=True)
class WristBridgeModel:
    """Hidden truth of the wrist sensor: wrench -> eight bridge voltages.

    ``calibration`` is the true 6x6 C of eq. 2-2 (combination volts -> wrench);
    the bridges carry ``C^-1 W`` through the pseudo-inverse of K, plus a common
    mode in K's null space and per-bridge offsets. Reading noise and bias are
    thesis Table 2, expressed in wrench units before the bridges.
    """

    calibration: np.ndarray
    bridge_offset_v: np.ndarray
    null_mix: np.ndarray
    noise_mean: np.ndarray
    noise_std: np.ndarray

    @classmethod
    def make(cls, noise_mean: tuple[float, ...], noise_std: tuple[float, ...], seed: int = 7) -> "WristBridgeModel":
        """A plausible coupled sensor: about 100 N and 10 Nm per combination volt, +-8 % cross-coupling."""
        rng = np.random.default_rng(seed)
        scale = np.diag([100.0, 100.0, 150.0, 10.0, 10.0, 8.0])
        coupling = np.eye(6) + rng.uniform(-0.08, 0.08, (6, 6))
        return cls(
            calibration=scale @ coupling,
            bridge_offset_v=rng.uniform(-0.05, 0.05, 8),
            null_mix=rng.uniform(-0.2, 0.2, (2, 6)),
            noise_mean=np.asarray(noise_mean, dtype=float),
            noise_std=np.asarray(noise_std, dtype=float),
        )

    def __post_init__(self) -> None:
        if np.asarray(self.calibration).shape != (6, 6):
            raise ModelError("WristBridgeModel.calibration: expected a 6x6 matrix")

    def bridges(self, wrench: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Eight bridge voltages for the true sensor-frame ``wrench`` [Fx Fy Fz Tx Ty Tz]."""
        w = np.asarray(wrench, dtype=float) + self.noise_mean
        if rng is not None:
            w = w + rng.normal(0.0, 1.0, 6) * self.noise_std
        return self._bridge_map @ w + self.bridge_offset_v

    @functools.cached_property
    def _bridge_map(self) -> np.ndarray:
        """8x6 map from the (noisy) wrench to bridge volts: pinv(K) C^-1 plus the null-space common mode."""
        K = combination_matrix()
        c_inv = np.linalg.inv(self.calibration)
        common = _null_basis(K) @ self.null_mix @ np.diag([1, 1, 1, 0.1, 0.1, 0.1]) @ c_inv
        return np.linalg.pinv(K) @ c_inv + common


def _null_basis(K: np.ndarray) -> np.ndarray:
    _, _, vt = np.linalg.svd(K)
    return vt[6:].T


@dataclass(frozen=True)
class BaseSensorNoise:
    """AMTI base sensor noise per reading (*chosen*: the thesis gives none), N and Nm."""

    force_std_n: float = 1.0
    moment_std_nm: float = 0.5

    def sample(self, rng: np.random.Generator | None) -> np.ndarray:
        if rng is None:
            return np.zeros(6)
        return rng.normal(0.0, 1.0, 6) * self._std

    @functools.cached_property
    def _std(self) -> np.ndarray:
        return np.array([self.force_std_n] * 3 + [self.moment_std_nm] * 3)
