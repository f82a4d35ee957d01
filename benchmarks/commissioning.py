"""The hardware commissioning path on the VME emulator, whole-size: the figures of docs/benchmarks.md, "Commissioning".

hw theodolite (80 poses, empty jaws then the 45 kg calibration mass) -> calibrate wrist --robot vme (8 wrist
orientations, 8 hangings, then the plate) -> calibrate gec (order 2) -> run exploratory with those files; beside
it the same run on the testbed's own (simulator) calibrations with --allow-sim-calibration. The survey comes
first: run after the hung-mass procedure on the same emulator, it stalls (docs/benchmarks.md, "Commissioning").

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

import autoinsert.runner  # noqa: F401  (every module the chain uses is imported before it starts)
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
        if cli(["hw", "theodolite", "--link", link, "-n", str(a.poses), "--seed", str(a.seed), "-o", log]) != 0:
            raise SystemExit("hw theodolite failed")
        print(f"theodolite: {a.poses} poses ({time.perf_counter() - t0:.0f} s wall)", flush=True)
        t1 = time.perf_counter()
        cal = _json(["calibrate", "wrist", "--robot", "vme", "--link", link, "-o", w])
        p = cal["payload"]
        print(f"wrist: {cal['n_samples']} samples in {cal['n_orientations']} orientations, condition "
              f"{cal['condition_number']:.1f}, residual Fz {cal['residual_rms']['Fz_n']:.2f} N; plate "
              f"{p['mass_kg']:.2f} kg at ({', '.join(f'{v * 1e3:.1f}' for v in p['com_sensor_m'])}) mm "
              f"({time.perf_counter() - t1:.0f} s wall)", flush=True)
        fit = _json(["calibrate", "gec", log, "-o", g])
        print(f"GEC order {fit['order']}: held-out {fit['rms_holdout_before_m'] * 1e3:.1f} -> "
              f"{fit['rms_holdout_after_m'] * 1e3:.2f} mm (max {fit['max_holdout_after_m'] * 1e3:.2f}), "
              f"provenance {fit['provenance']['source']}", flush=True)
        run = _json(["run", "exploratory", "--robot", "vme", "--link", link, "--wrist", w, "--gec", g,
                     "--seed", str(a.seed)])
        _say("arm's own calibrations", run)
        sim_w, sim_g = str(d / "sim_wrist.json"), str(d / "sim_gec.json")
        default_wrist_calibration().save(sim_w)
        default_gec().save(sim_g)
        ref = _json(["run", "exploratory", "--robot", "vme", "--link", link, "--wrist", sim_w, "--gec", sim_g,
                     "--allow-sim-calibration", "--seed", str(a.seed)])
        _say("simulator calibrations", ref)
    print(f"whole chain {time.perf_counter() - t0:.0f} s wall")


def _say(name: str, r: dict) -> None:
    print(f"run on the {name}: {r['failure_mode'] or 'seated'} after {r['sim_time_s']:.1f} s simulated, "
          f"peak {r['peak_force_n']:.0f} N, fault {r['fault']}, verified by {', '.join(r['verified_by'])}", flush=True)

if __name__ == "__main__":
    main()
