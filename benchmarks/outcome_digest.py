"""A digest of trial outcomes, to show a refactor changed no outcome (run it before and after, compare).

Each trial's success, failure mode, ticks, simulated time and peak force
(full precision) go into one SHA-256 per tree and backend; the trials are the
campaign's own (``CampaignConfig.spec``: seeded misalignment and noise).

    python benchmarks/outcome_digest.py --n 50 --pybullet 3
"""

from __future__ import annotations

import argparse
import hashlib
import json

from autoinsert.runner import run_trial
from autoinsert.trials.campaign import CampaignConfig


def digest(tree: str, sim: str, n: int, seed: int) -> tuple[str, int]:
    cfg = CampaignConfig(tree=tree, sim=sim, n=n, seed=seed)
    h = hashlib.sha256()
    seated = 0
    for i in range(n):
        r = run_trial(cfg.spec(0, i))
        seated += bool(r.success)
        row = [r.success, r.failure_mode, r.ticks, repr(r.sim_time_s), repr(r.peak_force_n)]
        h.update(json.dumps(row).encode())
    return h.hexdigest()[:16], seated


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="kinematic trials per tree")
    ap.add_argument("--pybullet", type=int, default=3, help="pybullet trials per tree (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trees", default="exploratory,direct,compliant")
    a = ap.parse_args()
    for tree in a.trees.split(","):
        for sim, n in (("kinematic", a.n), ("pybullet", a.pybullet)):
            if n:
                d, seated = digest(tree, sim, n, a.seed)
                print(f"{tree:12s} {sim:10s} n={n:<4d} seated {seated:<4d} digest {d}", flush=True)


if __name__ == "__main__":
    main()
