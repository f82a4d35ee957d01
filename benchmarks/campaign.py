"""Campaign throughput: trials per second per core with 1 and 2 local workers and on 1- and 2-worker Dask LocalClusters.

Runs the same seeded campaign (same trials) on each engine into a throw-away
store, the whole machinery included (spec building, pickling, the SQLite
commit of every trial). Two rates per engine: ``trials_per_s`` over the whole
call (pool or cluster start-up included) and ``steady_trials_per_s`` from the
first finished trial to the last. ``realtime_factor_per_core`` is simulated
seconds per wall second per worker. Every engine's outcomes are compared with
the first one's, trial by trial (success, failure mode, ticks, simulated time,
peak force). Targets checked: 1000 kinematic trials in <= 60 s on 2 cores,
pybullet >= 20x real time per core, 2 workers >= 1.8x one (local and Dask).

    python benchmarks/campaign.py [--trial autoinsert.runner:run_trial] [--sim kinematic] [--n 200]
    python benchmarks/campaign.py --trial tests/trials/doubles.py:scripted_trial   # machinery only

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from autoinsert import backends
from autoinsert.trials.campaign import DEFAULT_MISALIGN, DEFAULT_TRIAL_FN, CampaignConfig, run_campaign
from autoinsert.trials.executors import default_workers
from autoinsert.trials.spec import Misalignment, parse_clearances
from autoinsert.trials.store import TrialStore


def measure(cfg: CampaignConfig, label: str, workdir: Path, **kw) -> dict:
    stamps: list[float] = []
    store = workdir / f"{label}.db"
    run = run_campaign(cfg, store, progress=False, on_result=lambda *a: stamps.append(time.perf_counter()), **kw)
    with TrialStore.open(store, readonly=True) as st:
        sim_s = sum(r.result.sim_time_s for r in st.trials(run.campaign_id))
    workers = kw.get("workers") or 1
    steady = (len(stamps) - 1) / (stamps[-1] - stamps[0]) if len(stamps) > 2 and stamps[-1] > stamps[0] else None
    with TrialStore.open(store, readonly=True) as st:
        outcomes = {(r.point, r.trial_index): (r.result.success, r.result.failure_mode, r.result.ticks,
                                               r.result.sim_time_s, r.result.peak_force_n)
                    for r in st.trials(run.campaign_id)}
    return {
        "outcomes": outcomes,
        "engine": label,
        "executor": run.executor,
        "workers": workers,
        "trials": run.ran,
        "errors": run.errors,
        "first_error": run.first_error,
        "wall_s": round(run.wall_s, 3),
        "trials_per_s": round(run.ran / run.wall_s, 2),
        "steady_trials_per_s": None if steady is None else round(steady, 2),
        "trials_per_s_per_core": round(run.ran / run.wall_s / workers, 2),
        "realtime_factor_per_core": round(sim_s / run.wall_s / workers, 2),
        "success_rate": run.summary["success_rate"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trial", default=DEFAULT_TRIAL_FN, help=f"trial function (default {DEFAULT_TRIAL_FN})")
    ap.add_argument("--tree", default="exploratory")
    ap.add_argument("--sim", choices=backends.sim_names(), default="kinematic")
    ap.add_argument("--n", type=int, default=200, help="trials per engine (default 200)")
    ap.add_argument("--clearance-mm", default="1")
    ap.add_argument("--misalign", default=DEFAULT_MISALIGN)
    ap.add_argument("--config", default="{}", help="tree parameters (JSON)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-dask", action="store_true", help="skip the LocalCluster run")
    args = ap.parse_args()
    try:
        cfg = CampaignConfig(tree=args.tree, sim=args.sim, n=args.n, clearances_m=parse_clearances(args.clearance_mm),
                             misalignment=Misalignment.parse(args.misalign), seed=args.seed,
                             config_json=args.config, trial_fn=args.trial)
        from autoinsert.trials.worker import resolve

        resolve(cfg.trial_fn)
    except ValueError as exc:
        print(f"campaign benchmark: {exc}" + ("; to measure the machinery alone pass "
                                              "--trial tests/trials/doubles.py:scripted_trial"
                                              if args.trial == DEFAULT_TRIAL_FN else ""), file=sys.stderr)
        return 2
    results = []
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as tmp:
        work = Path(tmp)
        results.append(measure(cfg, "local-1", work, workers=1))
        results.append(measure(cfg, "local-2", work, workers=2))
        if not args.no_dask:
            try:
                import distributed
            except ImportError:
                print("campaign benchmark: distributed not installed, skipping the LocalCluster run "
                      "(pip install 'autoinsert[dask]')", file=sys.stderr)
            else:
                for n_workers in (1, 2):
                    t0 = time.perf_counter()
                    with distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                                  dashboard_address="127.0.0.1:0") as cluster:
                        startup = time.perf_counter() - t0
                        r = measure(cfg, f"dask-localcluster-{n_workers}", work, executor="dask",
                                    scheduler=cluster.scheduler_address, workers=n_workers)
                        r["cluster_startup_s"] = round(startup, 2)
                        results.append(r)
    reference = results[0].pop("outcomes")
    for r in results[1:]:
        r["outcomes_identical_to_local_1"] = r.pop("outcomes") == reference
    by = {r["engine"]: r for r in results}

    def ratio(name: str, key: str = "trials_per_s", base: str = "local-1") -> float | None:
        if name not in by or base not in by or not by[base][key] or by[name][key] is None:
            return None
        return round(by[name][key] / by[base][key], 2)

    two = by["local-2"]
    out = {
        "trial": cfg.trial_fn if not cfg.trial_fn.startswith("/") else os.path.relpath(cfg.trial_fn),
        "tree": cfg.tree,
        "sim": cfg.sim,
        "n": cfg.n,
        "cores": default_workers(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "results": results,
        "speedup_local_2_vs_1": ratio("local-2"),
        "speedup_local_2_vs_1_steady": ratio("local-2", "steady_trials_per_s"),
        "speedup_dask_2_vs_local_1": ratio("dask-localcluster-2"),
        "speedup_dask_2_vs_local_1_steady": ratio("dask-localcluster-2", "steady_trials_per_s"),
        "speedup_dask_2_vs_dask_1": ratio("dask-localcluster-2", base="dask-localcluster-1"),
        "speedup_dask_2_vs_dask_1_steady": ratio("dask-localcluster-2", "steady_trials_per_s", "dask-localcluster-1"),
        "estimated_1000_trials_2_workers_s": round(1000 / (two["steady_trials_per_s"] or two["trials_per_s"])
                                                   + (two["wall_s"] - two["trials"] / (two["steady_trials_per_s"]
                                                                                         or two["trials_per_s"])), 1),
        "targets": {
            "kinematic_1000_trials_s_max": 60,
            "pybullet_realtime_factor_per_core_min": 20,
            "speedup_2_workers_min": 1.8,
        },
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
