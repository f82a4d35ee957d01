"""The thesis' chapter-3 accuracy experiments on the testbed (absolute accuracy, the plane test).

- :func:`repeatability`: reference configuration, away, back, 30 times; the
  scatter of the true tool position, PI vs BSC (thesis: 14.3 vs 3.0 mm RMS).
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

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from autoinsert.measurement_logs import PoseLog
from autoinsert.robot.cartesian import PositionLayer
from autoinsert.robot.gec import GECModel, fit_gec
from autoinsert.robot.bsc import BaseSensorControl, BSCGains
from autoinsert.robot.ik import rpy_matrix
from autoinsert.robot.interface import RobotState
from autoinsert.robot.joint_control import JointController
from autoinsert.robot.kinematics import Kinematics
from autoinsert.robot.model import default_model
from autoinsert.robot.pi import JointPI

from .testbed import PybulletTestbed, TestbedConfig
from .theodolite import sample_configurations, theodolite_log

__all__ = [
    "AccuracyResult",
    "calibration_log",
    "absolute_accuracy",
    "plane_points",
    "plane_targets",
    "joint_ramp",
    "repeatability",
    "resolver_limit_rms_mm",
    "accuracy_figures",
]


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


def calibration_log(n: int, seed: int, targets: int = 1, config: TestbedConfig | None = None) -> PoseLog:
    """``n`` theodolite poses; payloads empty : plate : heavy as 2 : 2 : 1 (thesis: mostly 0 and 18 kg);
    ``targets`` points sighted per pose (1, or 3 for orientation)."""
    rng = np.random.default_rng(seed)
    q = sample_configurations(n, rng)
    pattern = ("empty", "plate", "empty", "plate", "heavy")
    payloads = [pattern[i % 5] for i in rng.permutation(n)]
    return theodolite_log(q, payloads, seed=seed, targets=targets, config=config)


def absolute_accuracy(n: int = 400, n_test: int = 50, seed: int = 1, targets: int = 1,
                      config: TestbedConfig | None = None) -> tuple[AccuracyResult, GECModel, GECModel]:
    """Fit on ``n - n_test`` poses, report RMS 3-D errors on the ``n_test`` held out (testbed ``config``, or
    the default testbed)."""
    log = calibration_log(n, seed, targets, config)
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


def joint_ramp(q0: np.ndarray, q1: np.ndarray, speed_rad_s: float, period_s: float) -> list[np.ndarray]:
    """Set-points from ``q0`` to ``q1`` [rad], straight in joint space, no joint faster than ``speed_rad_s``."""
    span = float(np.max(np.abs(q1 - q0)))
    n = max(1, int(math.ceil(span / (speed_rad_s * period_s))))
    return [q0 + (q1 - q0) * (k / n) for k in range(1, n + 1)]


class _Runner:
    """Drives one controller on one testbed, one tick per set-point."""

    def __init__(self, tb: PybulletTestbed, ctrl: JointController) -> None:
        self.tb, self.ctrl = tb, ctrl
        self.state: RobotState = tb.read()
        ctrl.reset(self.state)

    def track(self, setpoints: list[np.ndarray]) -> None:
        for q in setpoints:
            self.tb.write(self.ctrl.step(self.state, q))
            self.state = self.tb.read()

    def hold(self, q: np.ndarray, seconds: float) -> None:
        self.track([q] * int(round(seconds / self.tb.period_s)))


def repeatability(
    make_controller: Callable[[], JointController],
    *,
    returns: int,
    seed: int,
    amplitude_deg: float,
    speed_deg_s: float,
    dwell_away_s: float,
    settle_s: float,
) -> dict[str, object]:
    """Scatter [mm] of the true tool position over ``returns`` returns to the reference."""
    cfg = TestbedConfig(receptacle=None, payload="plate", seed=seed)
    with PybulletTestbed(cfg) as tb:
        tb.configure()
        tb.activate()
        run = _Runner(tb, make_controller())
        q_ref = run.state.q_rad.copy()
        lo = np.array(tb.model.lower_rad) + math.radians(2)
        hi = np.array(tb.model.upper_rad) - math.radians(2)
        rng = np.random.default_rng(seed)
        speed = math.radians(speed_deg_s)
        run.hold(q_ref, 3.0)  # settle at the reference first (the integrators take up the load)
        points, counts = [], []
        for _ in range(returns):
            q_away = np.clip(q_ref + np.radians(rng.uniform(-amplitude_deg, amplitude_deg, 6)), lo, hi)
            run.track(joint_ramp(q_ref, q_away, speed, tb.period_s))
            run.hold(q_away, dwell_away_s)
            run.track(joint_ramp(q_away, q_ref, speed, tb.period_s))
            run.hold(q_ref, settle_s)
            points.append(tb.truth().tool_pose[:3, 3].copy())
            counts.append((q_ref - run.state.q_rad) / tb.model.resolver_step_rad)
    p = np.array(points)
    d_mm = 1000.0 * np.linalg.norm(p - p.mean(axis=0), axis=1)
    c = np.array(counts)
    return {
        "rms_mm": float(np.sqrt(np.mean(d_mm**2))),
        "max_mm": float(d_mm.max()),
        "final_error_counts_rms": np.sqrt(np.mean(c**2, axis=0)).round(2).tolist(),
        "q_ref_rad": q_ref,
    }


def resolver_limit_rms_mm(q_rad: np.ndarray, step_rad: float) -> float:
    """RMS tool scatter [mm] from each joint lying uniformly within one resolver count (nominal Jacobian)."""
    J = Kinematics(payload="plate").jacobian(q_rad, "tool")[:3]
    return 1000.0 * math.sqrt(float(np.sum(J**2)) * step_rad**2 / 12.0)


def accuracy_figures(quick: bool = False, seed: int = 1) -> dict[str, object]:
    """All of chapter 3's figures in one dictionary (``quick``: fewer returns, poses and points)."""
    returns, n_poses, n_test, n_plane = (6, 160, 30, 5) if quick else (30, 400, 50, 11)
    common = dict(returns=returns, seed=seed, amplitude_deg=15.0, speed_deg_s=10.0, dwell_away_s=1.0, settle_s=2.5)
    pi = repeatability(JointPI, **common)  # type: ignore[arg-type]
    bsc = repeatability(BaseSensorControl, **common)  # type: ignore[arg-type]
    no_torque_loop = BSCGains(estimate_weight=(0.0,) * 6)  # the same cascade on the position error alone
    bsc_open = repeatability(lambda: BaseSensorControl(no_torque_loop), **common)  # type: ignore[arg-type]
    acc, g0, g2 = absolute_accuracy(n_poses, n_test, seed=seed)
    targets = plane_targets(n_plane)
    plane = {
        name: float(np.sqrt(np.mean(plane_points(ctrl, gec, seed=seed, targets=targets) ** 2)) * 1e3)
        for name, ctrl, gec in (("bsc", "bsc", None), ("bsc_gec0", "bsc+gec", g0), ("bsc_gec2", "bsc+gec", g2))
    }
    return {
        "repeatability_pi_rms_mm": round(pi["rms_mm"], 2),  # type: ignore[arg-type]
        "repeatability_pi_max_mm": round(pi["max_mm"], 2),  # type: ignore[arg-type]
        "repeatability_bsc_rms_mm": round(bsc["rms_mm"], 2),  # type: ignore[arg-type]
        "repeatability_bsc_max_mm": round(bsc["max_mm"], 2),  # type: ignore[arg-type]
        "repeatability_ratio": round(pi["rms_mm"] / bsc["rms_mm"], 2),  # type: ignore[operator]
        "repeatability_bsc_no_torque_loop_rms_mm": round(bsc_open["rms_mm"], 2),  # type: ignore[arg-type]
        "resolver_limit_rms_mm": round(resolver_limit_rms_mm(pi["q_ref_rad"], default_model().resolver_step_rad), 2),  # type: ignore[arg-type]
        "accuracy_uncorrected_rms_mm": round(acc.uncorrected_rms_mm, 2),
        "accuracy_uncorrected_max_mm": round(acc.uncorrected_max_mm, 2),
        "accuracy_gec0_rms_mm": round(acc.gec0_rms_mm, 2),
        "accuracy_gec2_rms_mm": round(acc.gec2_rms_mm, 2),
        "accuracy_gec2_max_mm": round(acc.gec2_max_mm, 2),
        "gec2_rank": acc.gec2_rank,
        "gec2_condition_number": round(acc.gec2_condition, 1),
        "plane_bsc_rms_mm": round(plane["bsc"], 2),
        "plane_bsc_gec0_rms_mm": round(plane["bsc_gec0"], 2),
        "plane_bsc_gec2_rms_mm": round(plane["bsc_gec2"], 2),
        "returns": returns,
        "poses": n_poses,
        "held_out": n_test,
        "plane_points": n_plane,
    }
