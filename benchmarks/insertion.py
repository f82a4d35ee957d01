"""Insertion success of the trees on the kinematic backend: N seeded trials per tree, two worker processes.

Trial ``i`` of campaign seed ``S`` draws its misalignment and its noise seed
exactly as a campaign does (``autoinsert.trials.seeds``: ``misalign_rng(S, i)``
and ``trial_seed(S, i)``), uniform within the bounds (default
``x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg``) at 1 mm clearance, so a
failing trial can be rerun alone with ``--only i``.

Prints one JSON object: per tree, the success rate with its Wilson 95 %
interval, the failure modes (with the failing trials' indices), the peak
contact force against the force limit, the simulated time, and the wall and
CPU time per trial (the CPU time is the honest throughput figure on a shared
machine), plus the campaign's own wall time.

    python benchmarks/insertion.py [--n 200] [--tree exploratory --tree direct] [--seed 0] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.trials.campaign import DEFAULT_MISALIGN
from autoinsert.trials.seeds import misalign_rng, trial_seed
from autoinsert.trials.spec import Misalignment
from autoinsert.trials.stats import wilson_interval


def one(job: tuple[str, int, int, tuple[float, ...], float, str]) -> dict:
    """Run trial ``index`` of ``tree``; returns its outcome with its CPU time."""
    from autoinsert.runner import simulate

    tree, seed, index, bounds, clearance_m, dist = job
    mis = Misalignment(tuple(bounds), dist).draw(misalign_rng(seed, index))  # type: ignore[arg-type]
    rec = ReceptacleGeometry(clearance_m=clearance_m, misalign=mis)
    cpu0 = time.process_time()
    out = simulate(tree, "kinematic", rec, None, seed=trial_seed(seed, index))  # the kinematic backend's defaults
    return {"index": index, "misalign": mis, "cpu_s": time.process_time() - cpu0, **out.as_json()}


def summary(rows: list[dict]) -> dict:
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    lo, hi = wilson_interval(ok, n)
    modes: dict[str, list[int]] = {}
    for r in rows:
        if not r["success"]:
            modes.setdefault(str(r["failure_mode"]), []).append(r["index"])
    peak = max((r["peak_force_n"] for r in rows), default=0.0)
    limit = max((r["force_limit_n"] for r in rows), default=0.0)
    sim = np.array([r["sim_time_s"] for r in rows]) if rows else np.zeros(1)
    return {
        "n": n,
        "successes": ok,
        "success_rate": ok / n if n else None,
        "wilson95": [round(lo, 4), round(hi, 4)],
        "failure_modes": {m: {"count": len(ix), "trials": ix} for m, ix in sorted(modes.items())},
        "peak_force_max_n": round(peak, 1),
        "force_limit_n": limit,
        "force_limit_exceeded": int(sum(r["peak_force_n"] >= r["force_limit_n"] for r in rows)),
        "sim_time_s": {"mean": round(float(sim.mean()), 2), "max": round(float(sim.max()), 2)},
        "ticks_mean": round(float(np.mean([r["ticks"] for r in rows])), 1) if rows else None,
        "wall_s_per_trial_mean": round(float(np.mean([r["wall_time_s"] for r in rows])), 4) if rows else None,
        "cpu_s_per_trial_mean": round(float(np.mean([r["cpu_s"] for r in rows])), 4) if rows else None,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="trials per tree (default 200)")
    ap.add_argument("--tree", action="append", help="tree name, repeatable (default: exploratory and direct)")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--clearance-mm", type=float, default=1.0)
    ap.add_argument("--misalign", default=DEFAULT_MISALIGN, help=f"bounds (default {DEFAULT_MISALIGN})")
    ap.add_argument("--dist", choices=("uniform", "normal"), default="uniform")
    ap.add_argument("--only", type=int, action="append", help="run only these trial indices (debugging)")
    ap.add_argument("--trials", action="store_true", help="also print every trial's outcome")
    args = ap.parse_args()
    if args.n < 1 or args.workers < 1:
        ap.error("--n and --workers must be positive")
    bounds = Misalignment.parse(args.misalign, args.dist).bounds
    trees = args.tree or ["exploratory", "direct"]
    indices = args.only or list(range(args.n))
    report: dict = {
        "backend": "kinematic",
        "clearance_mm": args.clearance_mm,
        "misalign": args.misalign,
        "distribution": args.dist,
        "seed": args.seed,
        "workers": args.workers,
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "trees": {},
    }
    with ProcessPoolExecutor(args.workers) as pool:
        for tree in trees:
            jobs = [(tree, args.seed, i, bounds, args.clearance_mm / 1000.0, args.dist) for i in indices]
            t0 = time.perf_counter()
            rows = list(pool.map(one, jobs, chunksize=max(1, len(jobs) // (8 * args.workers))))
            wall = time.perf_counter() - t0
            s = summary(rows)
            s["campaign_wall_s"] = round(wall, 2)
            s["trials_per_s"] = round(len(rows) / wall, 2)
            if args.trials:
                s["trial_outcomes"] = [
                    {k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items() if k != "misalign"}
                    | {"misalign": [round(m, 5) for m in r["misalign"]]} for r in rows]
            report["trees"][tree] = s
    json.dump(report, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
