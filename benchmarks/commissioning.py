"""The hardware commissioning path on the VME emulator, whole-size: the figures of docs/benchmarks.md, "Commissioning".

calibrate wrist --robot vme (8 wrist orientations, 8 hangings, then the plate) -> hw theodolite (80 poses,
empty jaws then the 45 kg calibration mass) -> calibrate gec (order 2) -> run exploratory with those files;
beside it the same run on the testbed's own (simulator) calibrations with --allow-sim-calibration.

    python benchmarks/commissioning.py [--poses 80] [--seed 0]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path

from autoinsert.cli import main as cli
from sims.testbed_arm import default_gec, default_wrist_calibration
from sims.vme_emulator import running_emulator


def _json(argv: list[str]) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli(argv + ["--json"])
    if code != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {code}")
    return json.loads(out.getvalue())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=80)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    d = Path(tempfile.mkdtemp())
    w, log, g = str(d / "wrist.json"), str(d / "poses.csv"), str(d / "gec.json")
    with running_emulator() as server:
        link = server.url + "?rt=0"
        t0 = time.perf_counter()
        cal = _json(["calibrate", "wrist", "--robot", "vme", "--link", link, "-o", w])
        t1 = time.perf_counter()
        if cli(["hw", "theodolite", "--link", link, "-n", str(a.poses), "--seed", str(a.seed), "-o", log]) != 0:
            raise SystemExit("hw theodolite failed")
        t2 = time.perf_counter()
        fit = _json(["calibrate", "gec", log, "-o", g])
        run = _json(["run", "exploratory", "--robot", "vme", "--link", link, "--wrist", w, "--gec", g,
                     "--seed", str(a.seed)])
        t3 = time.perf_counter()
        sim_w, sim_g = str(d / "sim_wrist.json"), str(d / "sim_gec.json")
        default_wrist_calibration().save(sim_w)
        default_gec().save(sim_g)
        ref = _json(["run", "exploratory", "--robot", "vme", "--link", link, "--wrist", sim_w, "--gec", sim_g,
                     "--allow-sim-calibration", "--seed", str(a.seed)])
    p = cal["payload"]
    print(f"wrist: {cal['n_samples']} samples in {cal['n_orientations']} orientations, condition "
          f"{cal['condition_number']:.1f}, residual Fz {cal['residual_rms']['Fz_n']:.2f} N; plate "
          f"{p['mass_kg']:.2f} kg ({t1 - t0:.0f} s wall)")
    print(f"theodolite: {a.poses} poses ({t2 - t1:.0f} s wall); GEC order {fit['order']}: held-out "
          f"{fit['rms_holdout_before_m'] * 1e3:.1f} -> {fit['rms_holdout_after_m'] * 1e3:.2f} mm "
          f"(max {fit['max_holdout_after_m'] * 1e3:.2f}), provenance {fit['provenance']['source']}")
    for name, r in (("arm's own calibrations", run), ("simulator calibrations", ref)):
        print(f"run on the {name}: {r['failure_mode'] or 'seated'} after {r['sim_time_s']:.1f} s simulated, "
              f"peak {r['peak_force_n']:.0f} N, fault {r['fault']}, verified by {', '.join(r['verified_by'])}")
    print(f"whole chain {t3 - t0:.0f} s wall")


if __name__ == "__main__":
    main()
