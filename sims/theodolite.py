"""The simulated theodolite experiment: pose the true arm, read the resolvers, measure the tool point.

Thesis 3.3.2: a pair of optical theodolites triangulate the tool point to
0.29 mm (30 arc-seconds as placed); one point gives no orientation. With
``targets=3`` they also sight two more targets fixed to the tool (at
:data:`autoinsert.measurement_logs.TARGET_OFFSETS_M`), each to the same
0.29 mm, and the three points give the tool's orientation. Here the testbed
arm (with its hidden errors) is posed at each configuration and held; the log
row holds what the resolvers read and where the tool truly is, plus Gaussian
theodolite noise. The format is the pose log of docs/measurement_logs.md.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from autoinsert.measurement_logs import TARGET_OFFSETS_M, PoseLog
from autoinsert.robot.model import NominalModel, default_model
from autoinsert.robot.theodolite import MEASUREMENT_RANGE_DEG, sample_configurations

from .testbed import PybulletTestbed, TestbedConfig

__all__ = ["MEASUREMENT_RANGE_DEG", "sample_configurations", "theodolite_log"]

def theodolite_log(
    q_true_rad: np.ndarray,
    payloads: Sequence[str],
    *,
    config: TestbedConfig | None = None,
    seed: int = 0,
    model: NominalModel | None = None,
    targets: int = 1,
) -> PoseLog:
    """Measure the true arm at each configuration with its payload; rows in the given order. ``targets`` 1:
    the tool point only; 3: also targets 2 and 3 (a log that gives orientation)."""
    if targets not in (1, 3):
        raise ValueError(f"theodolite_log: targets must be 1 or 3, got {targets!r}")
    model = model or default_model()
    base = config or TestbedConfig(model=model)
    rng = np.random.default_rng(seed)
    sigma = model.theodolite_stddev_m
    q_read = np.empty((len(payloads), 6))
    xyz = np.empty((len(payloads), 3))
    offsets = np.array(TARGET_OFFSETS_M)
    extra = np.empty((len(payloads), len(offsets), 3))
    for name in sorted(set(payloads)):
        idx = [i for i, p in enumerate(payloads) if p == name]
        cfg = replace(base, payload=name, receptacle=None, seed=int(rng.integers(1 << 31)))
        with PybulletTestbed(cfg) as tb:
            tb.configure()
            for i in idx:
                state = tb.place(q_true_rad[i])
                q_read[i] = state.q_rad
                T = tb.truth().tool_pose
                xyz[i] = T[:3, 3]
                extra[i] = T[:3, 3] + offsets @ T[:3, :3].T
    xyz += rng.normal(0.0, sigma, xyz.shape)
    if targets == 1:
        return PoseLog(q_read, tuple(payloads), xyz, source="testbed")
    extra += rng.normal(0.0, sigma, extra.shape)
    return PoseLog(q_read, tuple(payloads), xyz, targets_m=extra, source="testbed")
