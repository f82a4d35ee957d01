"""The thesis' chapter-3 accuracy experiments on the testbed (absolute accuracy, the plane test).

- :func:`absolute_accuracy`: simulated theodolite poses with payloads 0, 18 and
  45 kg; fit GEC on most, test on the rest; uncorrected vs GEC order 0 vs 2
  (thesis: 34.3 -> 13.4 -> 7.3 mm RMS).
- :func:`plane_points`: the arm commanded to points in one plane under BSC
  alone, BSC + GEC order 0 and BSC + GEC order 2, the tool measured by the
  theodolite (thesis: 29.5 -> 11.4 -> 8.2 mm RMS).

The controller only ever sees the nominal model, the resolvers, the base
sensor and what GEC identified; the truth measures the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autoinsert.measurement_logs import PoseLog
from autoinsert.robot.cartesian import PositionLayer
from autoinsert.robot.gec import GECModel, fit_gec
from autoinsert.robot.ik import rpy_matrix

from .testbed import PybulletTestbed, TestbedConfig
from .theodolite import sample_configurations, theodolite_log

__all__ = ["AccuracyResult", "calibration_log", "absolute_accuracy", "plane_points", "plane_targets"]


@dataclass(frozen=True)
class AccuracyResult:
    uncorrected_rms_mm: float
    uncorrected_max_mm: float
    gec0_rms_mm: float
    gec2_rms_mm: float
    gec2_max_mm: float
    gec0_rank: int
    gec2_rank: int
    gec2_condition: float
    n_fit: int
    n_test: int


def calibration_log(n: int, seed: int) -> PoseLog:
    """``n`` theodolite poses; payloads empty : plate : heavy as 2 : 2 : 1 (thesis: mostly 0 and 18 kg)."""
    rng = np.random.default_rng(seed)
    q = sample_configurations(n, rng)
    pattern = ("empty", "plate", "empty", "plate", "heavy")
    payloads = [pattern[i % 5] for i in rng.permutation(n)]
    return theodolite_log(q, payloads, seed=seed)


def absolute_accuracy(n: int = 400, n_test: int = 50, seed: int = 1) -> tuple[AccuracyResult, GECModel, GECModel]:
    """Fit on ``n - n_test`` poses, report RMS 3-D errors on the ``n_test`` held out."""
    log = calibration_log(n, seed)
    fit, test = log.subset(np.arange(n - n_test)), log.subset(np.arange(n - n_test, n))
    g0 = fit_gec(fit, 0, holdout=test)
    g2 = fit_gec(fit, 2, holdout=test)
    r0, r2 = g0.report, g2.report
    assert r0.rms_holdout_before_m is not None and r0.rms_holdout_after_m is not None
    assert r2.rms_holdout_after_m is not None and r2.max_holdout_after_m is not None
    nominal_err = np.linalg.norm(test.xyz_m - np.array([g0.predict_position(q, p) - g0.predict_error(q, p)
                                                         for q, p in zip(test.q_rad, test.payloads)]), axis=1)
    return (
        AccuracyResult(
            uncorrected_rms_mm=r0.rms_holdout_before_m * 1e3,
            uncorrected_max_mm=float(nominal_err.max() * 1e3),
            gec0_rms_mm=r0.rms_holdout_after_m * 1e3,
            gec2_rms_mm=r2.rms_holdout_after_m * 1e3,
            gec2_max_mm=r2.max_holdout_after_m * 1e3,
            gec0_rank=r0.rank,
            gec2_rank=r2.rank,
            gec2_condition=r2.condition_number,
            n_fit=len(fit),
            n_test=len(test),
        ),
        g0,
        g2,
    )


def plane_targets(n: int = 11, z_m: float = 0.10) -> list[np.ndarray]:
    """``n`` tool poses on a horizontal plane across the working area, tool level, yaw following the arc."""
    out = []
    for k in range(n):
        a = np.radians(-25 + 50 * k / (n - 1))
        r = 1.25 + 0.10 * np.cos(3 * a)
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(0.0, 0.0, a)
        T[:3, 3] = [r * np.cos(a), r * np.sin(a), z_m]
        out.append(T)
    return out


def plane_points(controller: str, gec: GECModel | None, *, seed: int = 0, payload: str = "plate",
                 settle_s: float = 2.0, targets: list[np.ndarray] | None = None) -> np.ndarray:
    """True tool-position errors [m] (theodolite, 0.29 mm) at each plane target under ``controller``."""
    targets = targets if targets is not None else plane_targets()
    rng = np.random.default_rng(seed)
    errs = []
    with PybulletTestbed(TestbedConfig(receptacle=None, payload=payload, seed=seed)) as tb:
        tb.configure()
        tb.activate()
        layer = PositionLayer(tb, controller, gec=gec, payload=payload)
        layer.start()
        for T in targets:
            layer.move(T, settle_s=settle_s)
            measured = tb.truth().tool_pose[:3, 3] + rng.normal(0, tb.model.theodolite_stddev_m, 3)
            errs.append(np.linalg.norm(measured - T[:3, 3]))
    return np.array(errs)
