"""Kinematic trial speed: CPU per trial, ticks per trial, us per tick, and 1000 trials on 2 workers (wall).

The trials are the campaign's own (``CampaignConfig.spec``: seeded
misalignment and noise, exploratory tree by default), run with
:func:`autoinsert.runner.run_trial`. CPU per trial is ``time.process_time``
around each trial, in one process; the figure is the median over ``--n``
trials (the first trial, which pays for imports and caches, is run once before
and not counted). The campaign figure runs ``--campaign-n`` trials through
:func:`autoinsert.trials.campaign.run_campaign` on ``--workers`` local worker
processes into a throw-away store: the whole machinery, as ``autoinsert
trials`` runs it. ``--profile`` prints cProfile's top 15 lines (by internal
time) over the ``--n`` trials instead of timing them. Targets (issue): median
CPU per trial <= 0.1 s, 1000 trials on 2 workers <= 60 s wall.

    python benchmarks/kinematic_speed.py [--n 200] [--campaign-n 1000] [--workers 2] [--tree exploratory]
    python benchmarks/kinematic_speed.py --profile [--n 50] [--sort cumulative]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import statistics
import tempfile
import time
from pathlib import Path

import autoinsert
from autoinsert.runner import run_trial
from autoinsert.trials.campaign import CampaignConfig, run_campaign


def cpu_per_trial(cfg: CampaignConfig, n: int) -> tuple[list[float], list[int]]:
    """CPU seconds and ticks of each of the first ``n`` trials of ``cfg``, in this process."""
    run_trial(cfg.spec(0, 0))  # warm-up: imports, lazily built tables
    cpu, ticks = [], []
    for i in range(n):
        spec = cfg.spec(0, i)
        t0 = time.process_time()
        r = run_trial(spec)
        cpu.append(time.process_time() - t0)
        ticks.append(r.ticks)
    return cpu, ticks


def profile(cfg: CampaignConfig, n: int, sort: str, lines: int = 15) -> str:
    """cProfile's top ``lines`` lines (sorted by ``sort``) over the first ``n`` trials of ``cfg``."""
    run_trial(cfg.spec(0, 0))
    prof = cProfile.Profile()
    prof.enable()
    for i in range(n):
        run_trial(cfg.spec(0, i))
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).strip_dirs().sort_stats(sort).print_stats(lines)
    return out.getvalue()


def campaign_wall(cfg: CampaignConfig, workers: int) -> tuple[float, int, int]:
    """Wall seconds, trials run and seated of the campaign ``cfg`` on ``workers`` local processes."""
    with tempfile.TemporaryDirectory(prefix="kinematic-speed-") as tmp:
        t0 = time.perf_counter()
        run = run_campaign(cfg, Path(tmp) / "store.db", workers=workers, progress=False)
        wall = time.perf_counter() - t0
    return wall, run.ran, round(run.summary["success_rate"] * run.ran)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", default="exploratory")
    ap.add_argument("--seed", type=int, default=0, help="campaign seed")
    ap.add_argument("--n", type=int, default=200, help="trials timed in this process (default 200)")
    ap.add_argument("--campaign-n", type=int, default=1000, help="trials of the campaign run (0: skip it)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--profile", action="store_true", help="print cProfile's top 15 lines over --n trials")
    ap.add_argument("--sort", default="tottime", help="pstats sort key for --profile (default tottime)")
    a = ap.parse_args()
    print(f"autoinsert from {os.path.dirname(autoinsert.__file__)}; load average {os.getloadavg()[0]:.1f}")
    cfg = CampaignConfig(tree=a.tree, sim="kinematic", n=max(a.n, 1), seed=a.seed)
    if a.profile:
        print(profile(cfg, a.n, a.sort))
        return
    cpu, ticks = cpu_per_trial(cfg, a.n)
    med = statistics.median(cpu)
    us_tick = 1e6 * sum(cpu) / sum(ticks)
    print(f"{a.tree} kinematic, {a.n} trials in one process: CPU per trial median {med:.4f} s "
          f"(min {min(cpu):.4f}, max {max(cpu):.4f}), ticks per trial median {statistics.median(ticks):.0f} "
          f"(mean {statistics.mean(ticks):.1f}), {us_tick:.1f} us per tick", flush=True)
    if a.campaign_n:
        ccfg = CampaignConfig(tree=a.tree, sim="kinematic", n=a.campaign_n, seed=a.seed)
        wall, ran, seated = campaign_wall(ccfg, a.workers)
        print(f"campaign of {ran} trials on {a.workers} workers: {wall:.1f} s wall ({seated} seated), "
              f"load average {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
    main()
