"""The thesis' chapter-3 experiments side by side: repeatability, absolute accuracy, the plane test.

    python benchmarks/accuracy.py [--quick] [--seed 1]

Same figures as ``autoinsert bench accuracy --json``. Thesis: repeatability
PI 14.3 / BSC 3.0 mm RMS (factor 4.73); absolute accuracy 34.3 -> 13.4 (GEC
order 0) -> 7.3 mm RMS (order 2); BSC+GEC on 11 points in a plane 29.5 ->
11.4 -> 8.2 mm RMS.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from sims.accuracy import accuracy_figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer returns, poses and points (under a minute)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    t0 = time.perf_counter()
    out = accuracy_figures(quick=args.quick, seed=args.seed)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    out["machine_cores"] = os.cpu_count()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
