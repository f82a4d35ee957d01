"""Helpers of the review tests: a short, seeded kinematic run recorded as a trace; cutting a file short."""

from __future__ import annotations

from pathlib import Path

from autoinsert.fixture import ReceptacleGeometry, seat_check
from autoinsert.review.trace import TraceRecorder
from autoinsert.runner import run_insertion
from autoinsert.skills.context import backend_params

SHORT_RUN_S = 6.0  # about 600 ticks: the approach and the first floor contact


def record_run(path: Path, *, seconds: float = SHORT_RUN_S, seed: int = 3, truth: bool = True) -> TraceRecorder:
    """Run the exploratory tree on the kinematic sim for ``seconds`` (simulated) and record it at ``path``."""
    from sims.kinematic import KinematicConfig, KinematicSim

    rec = ReceptacleGeometry(misalign=(0.003, -0.002, 0.0, 0.0, 0.0, 0.004))
    ksim = KinematicSim(KinematicConfig(receptacle=rec, seed=seed))
    meta = {"sim": "kinematic", "seed": seed, "test": True}
    with TraceRecorder(path, tree="exploratory", truth=ksim.plate_pose_in_receptacle if truth else None,
                       meta=meta) as recorder:
        out = run_insertion("exploratory", ksim, rec, lambda: seat_check(ksim.plate_pose_in_receptacle(), rec),
                            backend_params("kinematic"), max_time_s=seconds, observers=(recorder,))
        recorder.outcome = out
    return recorder


def cut(path: Path, keep_lines: int, extra: bytes = b"") -> Path:
    """Keep the first ``keep_lines`` lines of ``path`` and append ``extra`` (a partial line)."""
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:keep_lines]) + extra)
    return path
