"""Traces of a campaign's failed trials (``autoinsert trials ... --trace-failures DIR``).

Trials are seeded and repeatable (``trials --rerun`` relies on it), so the
campaign itself runs untraced at full speed; afterwards each failed trial is
run again here, alone, by the same trial function with a
:class:`~.trace.TraceRecorder` among its observers, and its trace
written to ``DIR/trial-<index>-p<point>-<failure mode>.jsonl``. Each trace's
closing line says whether the re-run reproduced the stored outcome.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from .trace import TraceRecorder

__all__ = ["trace_trial", "write_failure_traces", "DEFAULT_MAX_TRACES"]

DEFAULT_MAX_TRACES = 20
_BUILTIN_TRIAL = "autoinsert.runner:run_trial"


def trace_trial(spec: Any, path: str | os.PathLike[str], *, meta: dict[str, Any] | None = None) -> Any:
    """Run the trial ``spec`` (a TrialSpec) exactly as a campaign does, recording its trace at ``path``.

    The campaign's own trial function (``autoinsert.runner.run_trial``) runs it,
    after the worker's reset of global state, so that the parameters, world and
    seed are the campaign's; the recorder is added to the observers of its
    ``simulate`` call for the duration. Returns the TrialResult.
    """
    from .. import runner
    from ..fixture import ReceptacleGeometry
    from ..trials.worker import reset_global_state

    rec = ReceptacleGeometry(clearance_m=spec.clearance_m, misalign=tuple(spec.misalign))
    info = {"tree": spec.tree, "sim": spec.sim, "seed": spec.seed, "clearance_mm": spec.clearance_m * 1e3,
            "misalign": list(spec.misalign), "config": json.loads(spec.config_json)}
    info.update(meta or {})
    with TraceRecorder(path, tree=spec.tree, receptacle=rec, meta=info) as recorder:
        plain = runner.simulate

        def traced(*args: Any, **kwargs: Any) -> Any:
            kwargs["observers"] = tuple(kwargs.get("observers", ())) + (recorder,)
            return plain(*args, **kwargs)

        reset_global_state(spec.seed)  # as the campaign's worker does before every trial
        runner.simulate = traced  # type: ignore[assignment]
        try:
            result = runner.run_trial(spec)
        finally:
            runner.simulate = plain  # type: ignore[assignment]
        recorder.outcome = result
    return result


def _slug(text: str | None) -> str:
    return re.sub(r"[^a-z0-9_]+", "-", (text or "failed").lower()).strip("-") or "failed"


def write_failure_traces(store_path: str | os.PathLike[str], cfg: Any, out_dir: str | os.PathLike[str], *,
                         limit: int | None = DEFAULT_MAX_TRACES) -> list[dict[str, Any]]:
    """Trace the failed trials of campaign ``cfg`` (a CampaignConfig) in the store; at most ``limit`` (None: all).

    Returns one entry per trace written: index, point, path, failure mode, and
    whether the re-run reproduced the stored outcome. Trials whose trial
    function raised are skipped (their fault is in the store's error text).
    """
    from ..trials.store import TrialStore, check_store

    if getattr(cfg, "trial_fn", _BUILTIN_TRIAL) != _BUILTIN_TRIAL:
        raise ValueError(f"--trace-failures re-runs failed trials with the built-in trial function "
                         f"({_BUILTIN_TRIAL}); this campaign uses --trial {cfg.trial_fn!r}")
    if limit is not None and limit < 0:
        raise ValueError(f"--trace-max: expected 0 or more traces, got {limit}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--trace-failures {str(out)!r}: exists and is not a directory")
    if not check_store(store_path):
        return []
    with TrialStore.open(store_path, readonly=True) as store:
        camp = store.campaign_by_hash(cfg.config_hash())
        if camp is None:
            return []
        failed = [r for r in store.trials(camp.id) if not r.result.success and r.error is None]
    if limit is not None:
        failed = failed[:limit]
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for row in failed:
        path = out / f"trial-{row.trial_index:05d}-p{row.point}-{_slug(row.result.failure_mode)}.jsonl"
        got = trace_trial(row.spec, path, meta={"campaign": camp.id, "point": row.point, "index": row.trial_index,
                                                "stored_failure_mode": row.result.failure_mode})
        same = (bool(got.success), got.failure_mode) == (row.result.success, row.result.failure_mode)
        written.append({"index": row.trial_index, "point": row.point, "path": str(path),
                        "failure_mode": row.result.failure_mode, "reproduced": same})
    return written
