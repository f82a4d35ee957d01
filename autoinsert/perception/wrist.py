"""The JR3 wrist force/torque sensor: from eight bridge volts to the contact wrench alone.

Thesis section 2.2.2. The chain, one function per step:

1. :func:`combination_vector`: the eight bridge signals (``Ah Av Bh Bv Ch Cv Dh
   Dv``, volts) to the six-component combination vector of eq. 2-2
   ``[Ch-Ah, Bh-Dh, Av+Bv+Cv+Dv, Av-Cv, Dv-Bv, Ah+Bh+Ch+Dh]`` (volts).
2. :class:`ZeroReference`: the mean combination vector of unloaded readings,
   subtracted from every later reading (the "offset vector" of the thesis).
3. :func:`fit_calibration_matrix`: the 6x6 matrix ``C`` of eq. 2-3 by the
   pseudo-inverse of eq. 2-4, ``C = F V^T (V V^T)^-1``, from hung-mass
   experiments (:class:`HungMassSample`), with the design's condition number
   and the fit residual; :func:`fit_wrist_calibration` wraps it with checks of
   the design, a refinement of each pose's gravity direction (below) and of
   what is left of the zero offset.
4. :class:`AveragingWindow` / :func:`average_readings`: readings are averaged
   to beat the Gaussian noise of Table 2 (:class:`WristNoiseModel`); every
   wrench carries its covariance (:class:`WristReading`).
5. :func:`identify_payload` and :class:`GravityCompensator`: the gripped
   payload's weight is removed using its mass and centre of mass (identified
   from free-space readings, or given) and the sensor's orientation, so that
   the skills receive the contact wrench alone.

Conventions: a wrench is ``[Fx Fy Fz Tx Ty Tz]`` (N, Nm) in the sensor frame,
moments about the sensor origin; it is the wrench the payload (and whatever
touches it) exerts on the sensor, so for a free payload ``F = m g``.

Why the gravity directions are refined
--------------------------------------
Eq. 2-4 needs the "ideal" wrench of every hung-mass reading, hence the
direction of gravity in the sensor frame. The nominal kinematics at the
resolver angles gets the sensor's orientation wrong by degrees on this arm
(joint zero offsets of one to two degrees), which would put 5 % errors into
``F``. All masses hung in one pose share one gravity direction, and known
lever arms in at least two directions fix the rotation (a rotated set of
forces would not reproduce the measured moments), so the fit alternates
between ``C`` and the per-pose directions (``refine_gravity=True``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..provenance import Provenance

__all__ = [
    "BRIDGE_ORDER",
    "CALIBRATION_FORMAT",
    "CALIBRATION_VERSION",
    "WristCalibrationError",
    "combination_matrix",
    "combination_vector",
    "average_readings",
    "AveragingWindow",
    "WristNoiseModel",
    "WristReading",
    "ZeroReference",
    "HungMassSample",
    "ideal_wrench",
    "fit_calibration_matrix",
    "CalibrationFit",
    "fit_wrist_calibration",
    "WristCalibration",
    "PayloadModel",
    "identify_payload",
    "GravityCompensator",
    "skew",
    "tool_in_sensor",
]

BRIDGE_ORDER = ("Ah", "Av", "Bh", "Bv", "Ch", "Cv", "Dh", "Dv")
CALIBRATION_FORMAT = "autoinsert-wrist-calibration"
CALIBRATION_VERSION = 1
G_STANDARD = 9.81
COMPONENTS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
#: bridge volts (each) up to which every reading must calibrate to a finite wrench (checked on construction)
_BRIDGE_RANGE_V = 10.0


class WristCalibrationError(ValueError):
    """A calibration set or file that cannot give a trustworthy calibration (the message says why)."""


def _short(text: str, limit: int = 300) -> str:
    """``text`` on one line, cut short for an error message."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit] + "..."


def _shown(v: Any, limit: int = 60) -> str:
    """``repr(v)``, cut short for an error message."""
    return _short(repr(v), limit)


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]x`` with ``[v]x @ w == v x w``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def combination_matrix() -> np.ndarray:
    """The 6x8 map of eq. 2-2 from bridges (``BRIDGE_ORDER``) to the combination vector.

    Rows: ``Ch-Ah, Bh-Dh, Av+Bv+Cv+Dv, Av-Cv, Dv-Bv, Ah+Bh+Ch+Dh``.
    """
    K = np.zeros((6, 8))
    Ah, Av, Bh, Bv, Ch, Cv, Dh, Dv = range(8)
    K[0, [Ch, Ah]] = [1, -1]
    K[1, [Bh, Dh]] = [1, -1]
    K[2, [Av, Bv, Cv, Dv]] = 1
    K[3, [Av, Cv]] = [1, -1]
    K[4, [Dv, Bv]] = [1, -1]
    K[5, [Ah, Bh, Ch, Dh]] = 1
    return K


def _finite_array(name: str, value: Any, shape_tail: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape[a.ndim - len(shape_tail):] != shape_tail or a.ndim < len(shape_tail):
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, shape_tail))}), got {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{name}: element {tuple(int(i) for i in bad[0])} is not a finite number ({a[tuple(bad[0])]!r})")
    return a


def combination_vector(bridges_v: np.ndarray) -> np.ndarray:
    """Eq. 2-2: bridge volts ``(..., 8)`` to combination volts ``(..., 6)``."""
    b = _finite_array("bridges_v", bridges_v, (8,))
    return b @ combination_matrix().T


def average_readings(bridges_v: np.ndarray) -> tuple[np.ndarray, int]:
    """Mean combination vector [V] of ``(n, 8)`` bridge readings, and ``n``."""
    b = _finite_array("bridges_v", bridges_v, (8,))
    b = b.reshape(-1, 8)
    if len(b) == 0:
        raise ValueError("bridges_v: no readings to average")
    return combination_vector(b).mean(axis=0), len(b)


class AveragingWindow:
    """The last ``size`` bridge readings (a sliding window); :meth:`mean` averages them."""

    def __init__(self, size: int) -> None:
        if not (isinstance(size, int) and 1 <= size <= 100_000):
            raise ValueError(f"AveragingWindow.size: expected an integer 1..100000, got {size!r}")
        self.size = size
        self._buf = np.zeros((size, 6))
        self._n = 0
        self._i = 0

    def push(self, bridges_v: np.ndarray) -> None:
        """Add one reading (8 bridge volts); a reading with a NaN is refused (ValueError)."""
        self._buf[self._i] = combination_vector(np.asarray(bridges_v, dtype=float).reshape(8))
        self._i = (self._i + 1) % self.size
        self._n = min(self._n + 1, self.size)

    @property
    def count(self) -> int:
        return self._n

    @property
    def full(self) -> bool:
        return self._n == self.size

    def clear(self) -> None:
        self._n = 0
        self._i = 0

    def mean(self) -> tuple[np.ndarray, int]:
        """Mean combination vector [V] of the readings held, and how many."""
        if self._n == 0:
            raise ValueError("AveragingWindow: no readings yet")
        return self._buf[: self._n].mean(axis=0) if self._n < self.size else self._buf.mean(axis=0), self._n


@dataclass(frozen=True)
class WristNoiseModel:
    """Per-reading noise of the calibrated sensor (thesis Table 2): independent Gaussian channels.

    ``std`` in N and Nm; ``systematic_std`` is a floor that averaging does not
    remove (calibration residual), added in quadrature whatever the window.
    """

    std: tuple[float, float, float, float, float, float]
    systematic_std: tuple[float, float, float, float, float, float] = (0.0,) * 6

    def __post_init__(self) -> None:
        for name in ("std", "systematic_std"):
            v = getattr(self, name)
            if len(v) != 6 or not all(isinstance(x, (int, float)) and math.isfinite(x) and x >= 0 for x in v):
                raise ValueError(f"WristNoiseModel.{name}: expected 6 finite values >= 0, got {v!r}")

    @classmethod
    def table2(cls, model: Any | None = None) -> "WristNoiseModel":
        """Table 2 of the thesis, as the nominal model carries it."""
        if model is None:
            from autoinsert.robot.model import default_model

            model = default_model()
        return cls(tuple(float(s) for s in model.wrist_noise.stddev))  # type: ignore[arg-type]

    def covariance(self, n_readings: int) -> np.ndarray:
        """6x6 covariance of the mean of ``n_readings`` readings."""
        if n_readings < 1:
            raise ValueError(f"n_readings: expected >= 1, got {n_readings!r}")
        return np.diag(np.square(self.std) / n_readings + np.square(self.systematic_std))


@dataclass(frozen=True)
class WristReading:
    """A wrench [N, Nm] (sensor frame, about its origin) with its 6x6 covariance, from ``n_readings``."""

    wrench: np.ndarray
    covariance: np.ndarray
    n_readings: int

    def __post_init__(self) -> None:
        w = np.asarray(self.wrench, dtype=float)
        if w.shape != (6,):
            raise ValueError(f"WristReading.wrench: expected 6 components, got shape {w.shape}")
        c = np.asarray(self.covariance, dtype=float)
        if c.shape != (6, 6) or not np.all(np.isfinite(c)):
            raise ValueError(f"WristReading.covariance: expected a finite 6x6 matrix, got shape {c.shape}")
        if not (isinstance(self.n_readings, (int, np.integer)) and self.n_readings >= 1):
            raise ValueError(f"WristReading.n_readings: expected an integer >= 1, got {self.n_readings!r}")
        object.__setattr__(self, "wrench", w)
        object.__setattr__(self, "covariance", c)

    @property
    def force(self) -> np.ndarray:
        return self.wrench[:3]

    @property
    def moment(self) -> np.ndarray:
        return self.wrench[3:]

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.wrench)))


@dataclass(frozen=True)
class ZeroReference:
    """The unloaded sensor: mean combination vector [V] and the per-reading scatter around it."""

    offset_v: np.ndarray
    reading_cov_v2: np.ndarray
    n_readings: int

    def __post_init__(self) -> None:
        o = np.asarray(self.offset_v, dtype=float)
        if o.shape != (6,) or not np.all(np.isfinite(o)):
            raise ValueError(f"ZeroReference.offset_v: expected 6 finite volts, got {self.offset_v!r}")
        object.__setattr__(self, "offset_v", o)
        object.__setattr__(self, "reading_cov_v2", np.asarray(self.reading_cov_v2, dtype=float).reshape(6, 6))

    @classmethod
    def from_readings(cls, bridges_v: np.ndarray) -> "ZeroReference":
        """Zero from ``(n, 8)`` unloaded bridge readings (n >= 2 for the scatter)."""
        v = combination_vector(np.asarray(bridges_v, dtype=float).reshape(-1, 8))
        if len(v) < 2:
            raise ValueError(f"ZeroReference: need at least 2 unloaded readings, got {len(v)}")
        return cls(v.mean(axis=0), np.cov(v.T), len(v))


@dataclass(frozen=True)
class HungMassSample:
    """One hung-mass reading set (eq. 2-3): mass ``mass_kg`` at ``point_sensor_m`` (sensor frame).

    ``combination_v`` is the averaged, *zeroed* combination vector [V] of
    ``n_readings`` readings; ``gravity_dir_sensor`` the believed unit direction
    of gravity in the sensor frame; samples with the same ``pose`` share one
    orientation (hence one gravity direction). Mass 0 is allowed (an unloaded pose).
    """

    combination_v: np.ndarray
    n_readings: int
    mass_kg: float
    point_sensor_m: np.ndarray
    gravity_dir_sensor: np.ndarray
    pose: int

    def __post_init__(self) -> None:
        v = np.asarray(self.combination_v, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ValueError(f"HungMassSample.combination_v: expected 6 finite volts, got {self.combination_v!r}")
        if not (math.isfinite(self.mass_kg) and self.mass_kg >= 0):
            raise ValueError(f"HungMassSample.mass_kg: expected a finite mass >= 0, got {self.mass_kg!r}")
        p = np.asarray(self.point_sensor_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"HungMassSample.point_sensor_m: expected 3 finite values, got {self.point_sensor_m!r}")
        u = np.asarray(self.gravity_dir_sensor, dtype=float)
        if u.shape != (3,) or not np.all(np.isfinite(u)) or abs(np.linalg.norm(u) - 1.0) > 1e-6:
            raise ValueError(f"HungMassSample.gravity_dir_sensor: expected a unit 3-vector, got {self.gravity_dir_sensor!r}")
        if self.n_readings < 1:
            raise ValueError(f"HungMassSample.n_readings: expected >= 1, got {self.n_readings!r}")
        object.__setattr__(self, "combination_v", v)
        object.__setattr__(self, "point_sensor_m", p)
        object.__setattr__(self, "gravity_dir_sensor", u)


def ideal_wrench(mass_kg: float, point_sensor_m: np.ndarray, gravity_dir_sensor: np.ndarray, g: float = G_STANDARD) -> np.ndarray:
    """The wrench [N, Nm] a mass hung at ``point_sensor_m`` exerts on the sensor: ``F = m g u``, ``M = p x F``."""
    f = mass_kg * g * np.asarray(gravity_dir_sensor, dtype=float)
    return np.concatenate([f, np.cross(np.asarray(point_sensor_m, dtype=float), f)])


def fit_calibration_matrix(V: np.ndarray, F: np.ndarray, *, offset: bool = False) -> tuple[np.ndarray, float, np.ndarray]:
    """Eq. 2-4: ``C = F V^T (V V^T)^-1`` for ``V`` (6xN combination volts) and ``F`` (6xN ideal wrenches).

    Returns ``C``, the condition number of ``V`` (the design: how well the
    experiment excites all six directions, in combination volts) and the
    6xN residual ``C V - F``. With ``offset`` a seventh column ``b`` is fitted
    too (``F = C V + b``: what is left of the zero offset), returned as
    ``C`` of shape 6x7. Raises :class:`WristCalibrationError` when ``V V^T``
    is singular.
    """
    V = np.asarray(V, dtype=float)
    F = np.asarray(F, dtype=float)
    if V.ndim != 2 or V.shape[0] != 6 or F.shape != V.shape:
        raise WristCalibrationError(f"calibration set: expected V and F of shape (6, N), got {V.shape} and {F.shape}")
    s = np.linalg.svd(V, compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not math.isfinite(cond) or cond > 1e12:
        raise WristCalibrationError(
            f"ill-conditioned calibration set: the readings span only {int(np.sum(s > s[0] * 1e-12))} of 6 directions"
        )
    X = np.vstack([V, np.ones((1, V.shape[1]))]) if offset else V
    C = F @ X.T @ np.linalg.inv(X @ X.T)
    return C, cond, C @ X - F


@dataclass(frozen=True)
class CalibrationFit:
    """What :func:`fit_wrist_calibration` reports about the experiment and the fit."""

    n_samples: int
    n_poses: int
    condition_number: float
    residual_rms: tuple[float, ...]  # per component, N and Nm
    residual_max: tuple[float, ...]
    residual_rms_nominal_gravity: tuple[float, ...]  # the same fit with the kinematics' gravity directions
    gravity_correction_max_deg: float
    iterations: int

    def as_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def _refine_directions(C: np.ndarray, V: np.ndarray, samples: Sequence[HungMassSample], poses: list[list[int]],
                       weights: np.ndarray, g: float) -> np.ndarray:
    """Per-pose unit gravity direction best explaining ``C V`` (``C`` 6x6, or 6x7 with an offset column)."""
    W = C[:, :6] @ V + (C[:, 6:7] if C.shape[1] == 7 else 0.0)
    out = np.zeros((len(samples), 3))
    for idx in poses:
        rows, rhs = [], []
        for i in idx:
            s = samples[i]
            if s.mass_kg == 0:
                continue
            A = s.mass_kg * g * np.vstack([np.eye(3), skew(s.point_sensor_m)])
            rows.append(A * weights[:, None])
            rhs.append(W[:, i] * weights)
        if rows:
            u, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
            n = np.linalg.norm(u)
            u = u / n if n > 0 else samples[idx[0]].gravity_dir_sensor
        else:
            u = samples[idx[0]].gravity_dir_sensor
        for i in idx:
            out[i] = u
    return out


def fit_wrist_calibration(
    samples: Sequence[HungMassSample],
    zero: ZeroReference,
    *,
    refine_gravity: bool = True,
    fit_offset: bool = True,
    max_condition: float = 200.0,
    min_samples: int = 12,
    noise: WristNoiseModel | None = None,
    g: float = G_STANDARD,
    max_iterations: int = 200,
) -> "WristCalibration":
    """The calibration from a hung-mass experiment (eq. 2-3/2-4), refusing weak designs.

    ``samples`` are zeroed against ``zero``; with ``fit_offset`` the fit also
    refines the zero offset (an error of the unloaded mean, a few tenths of a
    newton after 400 noisy readings, would otherwise leak into ``C`` as a
    scale error). The design must have at least
    ``min_samples`` loaded samples in at least three poses, lever arms in at
    least two independent directions, and a condition number of the volt
    matrix below ``max_condition``; otherwise :class:`WristCalibrationError`
    says which ("ill-conditioned ...", "too small ...").
    """
    loaded = [s for s in samples if s.mass_kg > 0]
    if len(loaded) < min_samples:
        raise WristCalibrationError(
            f"calibration set too small: {len(loaded)} loaded samples, need at least {min_samples} "
            "(several masses at several points in several orientations)"
        )
    pose_ids = sorted({s.pose for s in loaded})
    if len(pose_ids) < 3:
        raise WristCalibrationError(f"calibration set too small: {len(pose_ids)} orientation(s), need at least 3")
    points = np.array([s.point_sensor_m for s in loaded])
    lever_rank = np.linalg.matrix_rank(points - points.mean(axis=0), tol=1e-3)
    if lever_rank < 2:
        raise WristCalibrationError(
            "ill-conditioned calibration set: the masses hang at points along one line, "
            "so the moments about that line are not excited"
        )
    dirs = np.array([s.gravity_dir_sensor for s in loaded])
    if np.linalg.matrix_rank(dirs, tol=0.05) < 3:
        raise WristCalibrationError(
            "ill-conditioned calibration set: gravity points along fewer than 3 independent directions of the sensor; "
            "orient the end-effector differently"
        )
    V = np.array([s.combination_v for s in loaded]).T
    u = dirs.copy()

    masses = np.array([s.mass_kg for s in loaded])

    def wrenches(u_: np.ndarray) -> np.ndarray:
        f = masses[:, None] * g * u_
        return np.hstack([f, np.cross(points, f)]).T

    C, cond, res = fit_calibration_matrix(V, wrenches(u), offset=fit_offset)
    if cond > max_condition:
        raise WristCalibrationError(
            f"ill-conditioned calibration set: condition number {cond:.3g} of the volt matrix exceeds {max_condition:g}; "
            "add masses at other points or other orientations"
        )
    res_nominal = res
    iterations = 0
    if refine_gravity:
        noise = noise or WristNoiseModel.table2()
        weights = 1.0 / np.maximum(np.asarray(noise.std), 1e-9)
        groups: dict[int, list[int]] = {}
        for i, s in enumerate(loaded):
            groups.setdefault(s.pose, []).append(i)
        for iterations in range(1, max_iterations + 1):
            u_new = _refine_directions(C, V, loaded, list(groups.values()), weights, g)
            C, cond, res = fit_calibration_matrix(V, wrenches(u_new), offset=fit_offset)
            step = float(np.max(np.linalg.norm(u_new - u, axis=1)))
            u = u_new
            if step < 1e-10:
                break
    correction = np.degrees(np.arccos(np.clip(np.sum(u * dirs, axis=1), -1.0, 1.0)))
    fit = CalibrationFit(
        n_samples=len(loaded),
        n_poses=len(pose_ids),
        condition_number=cond,
        residual_rms=tuple(float(x) for x in np.sqrt(np.mean(res**2, axis=1))),
        residual_max=tuple(float(x) for x in np.max(np.abs(res), axis=1)),
        residual_rms_nominal_gravity=tuple(float(x) for x in np.sqrt(np.mean(res_nominal**2, axis=1))),
        gravity_correction_max_deg=float(np.max(correction)),
        iterations=iterations,
    )
    zero_v = zero.offset_v
    if fit_offset:
        C, b = C[:, :6], C[:, 6]
        zero_v = zero_v - np.linalg.solve(C, b)
    noise_std = np.sqrt(np.clip(np.diag(C @ zero.reading_cov_v2 @ C.T), 0.0, None))
    return WristCalibration(matrix=C, zero_v=zero_v, fit=fit, noise_std=tuple(float(x) for x in noise_std),
                            n_zero_readings=zero.n_readings)


@dataclass(frozen=True)
class WristCalibration:
    """An identified wrist sensor: ``wrench = C (combination - zero)``, with how it was obtained.

    ``noise_std`` is the per-reading scatter of the calibrated unloaded
    readings (compare with Table 2); ``payload`` the identified payload model
    (optional, written by ``autoinsert calibrate wrist``).
    """

    matrix: np.ndarray
    zero_v: np.ndarray
    fit: CalibrationFit
    noise_std: tuple[float, ...] = (0.0,) * 6
    n_zero_readings: int = 0
    payload: "PayloadModel | None" = None
    created: str = ""
    provenance: Provenance = field(default_factory=lambda: Provenance("unknown"))

    def __post_init__(self) -> None:
        C = np.asarray(self.matrix, dtype=float)
        if C.shape != (6, 6) or not np.all(np.isfinite(C)):
            raise WristCalibrationError(f"WristCalibration.matrix: expected a finite 6x6 matrix, got shape {C.shape}")
        with np.errstate(over="ignore", invalid="ignore"):  # a matrix of huge entries: inf, not a warning
            det = float(np.linalg.det(C))
        if not (abs(det) >= 1e-12 and np.isfinite(det)):
            raise WristCalibrationError(f"WristCalibration.matrix: singular or out of range (determinant {det:g})")
        z = np.asarray(self.zero_v, dtype=float)
        if z.shape != (6,) or not np.all(np.isfinite(z)):
            raise WristCalibrationError(f"WristCalibration.zero_v: expected 6 finite volts, got {_shown(self.zero_v)}")
        # every reading up to _BRIDGE_RANGE_V per bridge (a combination sums at most 4 bridges) gives a finite
        # wrench: a huge zero offset (or matrix) would make even the unloaded reading overflow to inf
        with np.errstate(over="ignore", invalid="ignore"):
            bound = np.abs(C) @ (np.abs(z) + 4 * _BRIDGE_RANGE_V)
        if not np.all(np.isfinite(bound)):
            raise WristCalibrationError("WristCalibration.zero_v: out of range (with this matrix the calibrated "
                                        f"wrench of a reading overflows; zero offsets up to {np.abs(z).max():.3g} V)")
        object.__setattr__(self, "matrix", C)
        object.__setattr__(self, "zero_v", z)

    def wrench_from_combination(self, combination_v: np.ndarray) -> np.ndarray:
        """Zeroed, calibrated wrench [N, Nm] of combination vector(s) ``(..., 6)``."""
        return (np.asarray(combination_v, dtype=float) - self.zero_v) @ self.matrix.T

    def wrench(self, bridges_v: np.ndarray) -> np.ndarray:
        """Calibrated wrench(es) of bridge reading(s) ``(..., 8)``; NaN readings raise ValueError."""
        return self.wrench_from_combination(combination_vector(bridges_v))

    def read(self, bridges_v: np.ndarray, noise: WristNoiseModel | None = None) -> WristReading:
        """The averaged wrench of ``(n, 8)`` readings with its covariance (Table 2 by default)."""
        v, n = average_readings(bridges_v)
        return self.reading_from_mean(v, n, noise)

    def reading_from_mean(self, combination_v: np.ndarray, n: int, noise: WristNoiseModel | None = None) -> WristReading:
        noise = noise or self.noise_model()
        return WristReading(self.wrench_from_combination(combination_v), noise.covariance(n), n)

    def noise_model(self) -> WristNoiseModel:
        """Table 2 per reading (the contact estimator adds the calibration's relative accuracy)."""
        table = WristNoiseModel.table2()
        return table

    # -- persistence -------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "format": CALIBRATION_FORMAT,
            "version": CALIBRATION_VERSION,
            "created": self.created,
            "provenance": self.provenance.to_json(),
            "components": list(COMPONENTS),
            "bridge_order": list(BRIDGE_ORDER),
            "matrix": self.matrix.tolist(),
            "zero_offset_v": self.zero_v.tolist(),
            "n_zero_readings": self.n_zero_readings,
            "noise_std_per_reading": list(self.noise_std),
            "fit": self.fit.as_dict(),
            "payload": None if self.payload is None else self.payload.to_json(),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1) + "\n")

    @classmethod
    def from_json(cls, raw: Any, where: str = "calibration") -> "WristCalibration":
        if not isinstance(raw, dict) or raw.get("format") != CALIBRATION_FORMAT:
            raise WristCalibrationError(f"{where}: not a wrist calibration (format must be {CALIBRATION_FORMAT!r})")
        if raw.get("version") != CALIBRATION_VERSION:
            raise WristCalibrationError(
                f"{where}: wrist calibration version {raw.get('version')!r}; this program reads version {CALIBRATION_VERSION}"
            )
        try:
            fit = raw["fit"]
            if not isinstance(fit, dict):
                raise TypeError(f"fit must be an object, got {type(fit).__name__}")
            fit = CalibrationFit(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in fit.items()})
            payload = raw.get("payload")
            noise_std = raw.get("noise_std_per_reading", (0.0,) * 6)
            if not (isinstance(noise_std, (list, tuple)) and len(noise_std) == 6 and all(
                    not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in noise_std)):
                raise ValueError(f"noise_std_per_reading must be 6 finite numbers, got {_shown(noise_std)}")
            return cls(
                matrix=np.asarray(raw["matrix"], dtype=float),
                zero_v=np.asarray(raw["zero_offset_v"], dtype=float),
                fit=fit,
                noise_std=tuple(float(v) for v in noise_std),
                n_zero_readings=int(raw.get("n_zero_readings", 0)),
                payload=None if payload is None else PayloadModel.from_json(payload),
                created=str(raw.get("created", "")),
                provenance=Provenance.from_json(raw.get("provenance"), where),
            )
        except WristCalibrationError as exc:  # a check of the calibration's own: say which file
            msg = str(exc)
            raise WristCalibrationError(msg if msg.startswith(where) else f"{where}: {msg}") from None
        except KeyError as exc:
            raise WristCalibrationError(f"{where}: malformed wrist calibration (missing {exc})") from None
        except (TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise WristCalibrationError(f"{where}: malformed wrist calibration ({_short(str(exc))})") from None

    @classmethod
    def load(cls, path: str | Path) -> "WristCalibration":
        try:
            raw = json.loads(Path(path).read_text(encoding="utf-8"))
        except OSError as exc:
            raise WristCalibrationError(f"cannot read wrist calibration {str(path)!r}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise WristCalibrationError(f"{path}: not JSON (not UTF-8 text: {exc.reason} at byte {exc.start})") \
                from None
        except json.JSONDecodeError as exc:
            raise WristCalibrationError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
        except RecursionError:
            raise WristCalibrationError(f"{path}: not JSON (nested too deeply to read)") from None
        except ValueError as exc:  # a number of more than 4300 digits
            raise WristCalibrationError(f"{path}: not JSON ({exc})") from None
        return cls.from_json(raw, str(path))

    def with_payload(self, payload: "PayloadModel") -> "WristCalibration":
        from dataclasses import replace

        return replace(self, payload=payload)


# ----------------------------------------------------------------------------- payload and gravity
@dataclass(frozen=True)
class PayloadModel:
    """The gripped payload as the wrist sees it: mass [kg] and centre of mass [m] in the sensor frame.

    ``com_cov_m2`` is the 3x3 covariance of the CoM estimate, ``mass_std_kg``
    that of the mass (zero for a payload given from its drawings).
    """

    name: str
    mass_kg: float
    com_sensor_m: tuple[float, float, float]
    mass_std_kg: float = 0.0
    com_cov_m2: tuple[tuple[float, ...], ...] = ((0.0,) * 3,) * 3
    n_orientations: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mass_kg) and self.mass_kg >= 0):
            raise ValueError(f"PayloadModel.mass_kg: expected a finite mass >= 0, got {self.mass_kg!r}")
        c = np.asarray(self.com_sensor_m, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"PayloadModel.com_sensor_m: expected 3 finite values, got {self.com_sensor_m!r}")

    @classmethod
    def from_body(cls, body: Any, tool_in_sensor: np.ndarray) -> "PayloadModel":
        """A payload known from its drawings (a ``PayloadBody`` in the tool frame) and the nominal tool pose in the sensor."""
        T = np.asarray(tool_in_sensor, dtype=float)
        com = T[:3, :3] @ np.asarray(body.com_m, dtype=float) + T[:3, 3]
        return cls(body.name, float(body.mass_kg), tuple(float(x) for x in com))  # type: ignore[arg-type]

    def gravity_wrench(self, gravity_sensor_m_s2: np.ndarray) -> np.ndarray:
        """Wrench [N, Nm] of the payload's weight on the sensor for gravity ``g`` (sensor axes, m/s^2)."""
        f = self.mass_kg * np.asarray(gravity_sensor_m_s2, dtype=float)
        return np.concatenate([f, np.cross(np.asarray(self.com_sensor_m), f)])

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "mass_kg": self.mass_kg,
            "com_sensor_m": list(self.com_sensor_m),
            "mass_std_kg": self.mass_std_kg,
            "com_cov_m2": [list(r) for r in self.com_cov_m2],
            "n_orientations": self.n_orientations,
        }

    @classmethod
    def from_json(cls, raw: dict[str, Any]) -> "PayloadModel":
        return cls(
            name=str(raw["name"]),
            mass_kg=float(raw["mass_kg"]),
            com_sensor_m=tuple(float(x) for x in raw["com_sensor_m"]),  # type: ignore[arg-type]
            mass_std_kg=float(raw.get("mass_std_kg", 0.0)),
            com_cov_m2=tuple(tuple(float(x) for x in r) for r in raw.get("com_cov_m2", ((0.0,) * 3,) * 3)),
            n_orientations=int(raw.get("n_orientations", 0)),
        )


def identify_payload(readings: Sequence[WristReading], name: str = "payload", g: float = G_STANDARD,
                     min_spread_deg: float = 20.0) -> PayloadModel:
    """Mass and CoM of a free payload from calibrated readings in several orientations.

    No kinematics needed: in free space ``F = m g`` gives the mass from its
    norm and ``M = c x F`` the CoM by least squares (``[F]x c = -M``), which
    needs gravity along at least two directions at least ``min_spread_deg``
    apart in the sensor frame.
    """
    if len(readings) < 2:
        raise WristCalibrationError(f"payload identification: need at least 2 orientations, got {len(readings)}")
    for i, r in enumerate(readings):
        if not r.finite:
            raise WristCalibrationError(f"payload identification: reading {i} has a NaN")
    F = np.array([r.force for r in readings])
    M = np.array([r.moment for r in readings])
    norms = np.linalg.norm(F, axis=1)
    if np.min(norms) < 1.0:
        raise WristCalibrationError("payload identification: a reading has no weight in it (is the payload gripped?)")
    u = F / norms[:, None]
    spread = max(np.degrees(np.arccos(np.clip(u[i] @ u[j], -1, 1))) for i in range(len(u)) for j in range(i + 1, len(u)))
    if spread < min_spread_deg:
        raise WristCalibrationError(
            f"ill-conditioned payload identification: gravity directions span only {spread:.1f} deg in the sensor frame "
            f"(need {min_spread_deg:g}); tilt or roll the wrist between readings"
        )
    m = float(np.mean(norms) / g)
    mass_std = float(np.std(norms, ddof=1) / g / math.sqrt(len(norms))) if len(norms) > 1 else 0.0
    A = np.vstack([skew(f) for f in F])
    b = -M.reshape(-1)
    c, *_ = np.linalg.lstsq(A, b, rcond=None)
    resid = A @ c - b
    dof = max(len(b) - 3, 1)
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.pinv(A.T @ A)
    return PayloadModel(name, m, tuple(float(x) for x in c), mass_std, tuple(tuple(float(x) for x in r) for r in cov),  # type: ignore[arg-type]
                        len(readings))


class GravityCompensator:
    """Removes the payload's weight from calibrated readings, leaving the contact wrench.

    ``sensor_rotation(q)`` gives the sensor's orientation in the base frame
    from the *nominal* kinematics. Two modes:

    - with a free-space reference (:meth:`set_reference`, taken just before
      contact): the contact wrench is ``W - W_ref - (G(u) - G(u_ref))`` where
      ``u_ref`` is gravity as the sensor measured it and ``u`` is ``u_ref``
      carried by the nominal *relative* rotation from the reference pose. The
      reference cancels sensor bias, payload-model error and the arm's
      absolute orientation error (degrees on this arm); only the change of
      orientation since the reference relies on the model.
    - without one: ``W - G(R(q)^T g)``, whose error is the arm's absolute
      orientation error times the payload's weight; ``orientation_std_rad``
      puts that into the covariance.
    """

    def __init__(self, payload: PayloadModel, sensor_rotation: Any, gravity_m_s2: Sequence[float] = (0.0, 0.0, -G_STANDARD),
                 *, orientation_std_rad: float = 0.05, relative_orientation_std: float = 0.05) -> None:
        self.payload = payload
        self._rotation = sensor_rotation
        self.gravity = np.asarray(gravity_m_s2, dtype=float)
        self.orientation_std_rad = float(orientation_std_rad)
        self.relative_orientation_std = float(relative_orientation_std)
        self._ref: tuple[WristReading, np.ndarray, np.ndarray] | None = None

    @classmethod
    def for_model(cls, payload: PayloadModel, model: Any | None = None, **kw: Any) -> "GravityCompensator":
        """A compensator using the nominal pinocchio kinematics of ``model`` (default: the nominal Titan II)."""
        from autoinsert.robot.kinematics import Kinematics

        kin = Kinematics(model)
        return cls(payload, lambda q: kin.frame_pose(np.asarray(q, dtype=float), "wrist_sensor").rotation,
                   kin.model.gravity_m_s2, **kw)

    @property
    def has_reference(self) -> bool:
        return self._ref is not None

    def set_reference(self, reading: WristReading, q_rad: np.ndarray) -> None:
        """Tare against a free-space reading taken at resolver angles ``q_rad`` (no contact!)."""
        if not reading.finite:
            raise ValueError("GravityCompensator.set_reference: the reference reading has a NaN")
        if np.linalg.norm(reading.force) < 0.2 * self.payload.mass_kg * np.linalg.norm(self.gravity):
            raise ValueError("GravityCompensator.set_reference: the reference reading does not carry the payload's weight")
        self._ref = (reading, np.asarray(q_rad, dtype=float).copy(), np.asarray(self._rotation(q_rad)))

    def clear_reference(self) -> None:
        self._ref = None

    def tilt_corrected_rotation(self, q_rad: np.ndarray) -> np.ndarray:
        """The sensor's orientation in the base frame at ``q_rad``, its tilt corrected by the reference.

        The nominal kinematics gets the orientation wrong by degrees; the
        free-space reference measured the true direction of gravity in the
        sensor frame, which fixes the two tilt angles (not the rotation about
        the vertical). The correction found at the reference pose is applied
        at ``q_rad`` (valid near it). Without a reference: the nominal rotation.
        """
        R = np.asarray(self._rotation(q_rad), dtype=float)
        if self._ref is None:
            return R
        ref, _, R_ref = self._ref
        u = ref.force / np.linalg.norm(ref.force)
        g = self.gravity / np.linalg.norm(self.gravity)
        u_nom = R_ref.T @ g
        v = np.cross(u, u_nom)
        s, c = float(np.linalg.norm(v)), float(u @ u_nom)
        if s < 1e-12:
            return R
        K = skew(v / s)
        ang = math.atan2(s, c)
        R_c = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K  # rotates u onto u_nom
        return R @ R_c

    def _jac(self, u: np.ndarray) -> np.ndarray:
        """d G / d gravity vector (6x3)."""
        m = self.payload.mass_kg
        return m * np.vstack([np.eye(3), skew(np.asarray(self.payload.com_sensor_m))])

    def contact_wrench(self, reading: WristReading, q_rad: np.ndarray) -> WristReading:
        """The contact wrench alone (sensor frame, about its origin) with its covariance."""
        if not reading.finite:
            return WristReading(np.full(6, np.nan), reading.covariance, reading.n_readings)
        R = np.asarray(self._rotation(q_rad))
        gnorm = float(np.linalg.norm(self.gravity))
        if self._ref is None:
            g_s = R.T @ self.gravity
            w = reading.wrench - self.payload.gravity_wrench(g_s)
            J = self._jac(g_s)
            ang = (self.orientation_std_rad * gnorm) ** 2
            cov_g = ang * (np.eye(3) - np.outer(g_s, g_s) / gnorm**2)
            cov = reading.covariance + J @ cov_g @ J.T
            return WristReading(w, cov, reading.n_readings)
        ref, _, R_ref = self._ref
        f_ref = ref.force
        g_ref = f_ref / np.linalg.norm(f_ref) * gnorm
        R_rel = R_ref.T @ R  # sensor(now) in sensor(ref) axes
        g_now = R_rel.T @ g_ref
        dG = self.payload.gravity_wrench(g_now) - self.payload.gravity_wrench(g_ref)
        w = reading.wrench - ref.wrench - dG
        angle = float(np.arccos(np.clip((np.trace(R_rel) - 1) / 2, -1.0, 1.0)))
        J = self._jac(g_now)
        ang = (self.relative_orientation_std * angle * gnorm) ** 2
        cov_g = ang * (np.eye(3) - np.outer(g_now, g_now) / gnorm**2)
        cov = reading.covariance + ref.covariance + J @ cov_g @ J.T
        return WristReading(w, cov, reading.n_readings)


def tool_in_sensor(model: Any | None = None) -> np.ndarray:
    """4x4 nominal pose of the tool frame in the wrist-sensor frame (both fixed on the last link)."""
    from autoinsert.robot.kinematics import Kinematics

    kin = Kinematics(model)
    q = np.zeros(6)
    s = kin.frame_pose(q, "wrist_sensor")
    t = kin.frame_pose(q, "tool")
    T = np.eye(4)
    T[:3, :3] = s.rotation.T @ t.rotation
    T[:3, 3] = s.rotation.T @ (t.position_m - s.position_m)
    return T
