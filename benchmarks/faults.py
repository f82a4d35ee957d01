"""Faults mid-insertion: fault-injected campaigns on the kinematic and pybullet backends and trials through the
VME emulator, with the fault table of each (autoinsert.faults, autoinsert.trials.fault_table).

- kinematic and pybullet: ``autoinsert trials exploratory --sim SIM --faults all --n N`` into a fresh store,
  its JSON summary's fault table printed; the kinematic campaign is also SIGKILLed once mid-run and resumed,
  and the store checked: every trial once, each with its fault record;
- emulator: ``autoinsert trials exploratory --robot vme --faults all --n N --workers 1``: insertions through
  the link (the same SensedArm, tree and monitors as the hardware run), each to an emulator of its own that
  injects the trial's fault (every kind, the link's too; ``sims.emulated_world``). Lock-step, except the
  kinds whose effect is time (``link_loss``, ``late_reply``, ``overrun``), which run with the real-time loop
  pacing the controller (a link timeout of 40 ms, four periods): a late reply makes it miss its deadline; the
  lock-step world waits for the link meanwhile (a real one would run on until the PMAC watchdog, 100 ms).
  A trial is detected when the controller reports a fault, at the world's tick its supply was first cut
  after the injection.

    python benchmarks/faults.py [--kinematic 1000] [--pybullet 100] [--emulator 50] [--workers 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "autoinsert.cli"]


def _stored(store: Path) -> int:
    """Trials in the store so far (0 before it has its tables)."""
    try:
        with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as con:
            return int(con.execute("SELECT COUNT(*) FROM trial").fetchone()[0])
    except sqlite3.Error:
        return 0


def _campaign(sim: str, n: int, workers: int, store: Path, kill_at: int | None = None) -> dict:
    """The fault-injected campaign's JSON summary (SIGKILLed once ``kill_at`` trials are stored, then resumed,
    if set). ``sim`` "emulator": ``--robot vme``, every trial through the link to an emulator of its own."""
    where = ["--robot", "vme"] if sim == "emulator" else ["--sim", sim]
    argv = CLI + ["trials", "exploratory", *where, "--faults", "all", "--n", str(n), "--workers",
                  str(workers), "--store", str(store), "--no-progress", "--json"]
    killed = None
    if kill_at is not None:
        p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        while _stored(store) < kill_at and p.poll() is None:
            time.sleep(0.2)
        if p.poll() is not None:
            raise SystemExit(f"the campaign ended (exit {p.returncode}) before {kill_at} trials were stored")
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        killed = _stored(store)
    t0 = time.perf_counter()
    out = subprocess.run(argv, capture_output=True, text=True, check=True)
    s = json.loads(out.stdout)
    s["wall_after_kill_s" if killed is not None else "wall_s_total"] = time.perf_counter() - t0
    if killed is not None:
        with sqlite3.connect(store) as con:
            rows = con.execute("SELECT point, trial_index, fault_json FROM trial").fetchall()
        keys = [(p, i) for p, i, _ in rows]
        s["sigkill"] = {"stored_at_kill": killed, "rows": len(rows), "unique": len(set(keys)),
                        "without_fault_record": sum(1 for *_, f in rows if not f)}
    return s


def _print_table(title: str, table: dict) -> None:
    print(title)
    for kind, f in table.items():
        lat = "-" if f["latency_ticks_p50"] is None else \
            f"{f['latency_ticks_p50']:g}/{f['latency_ticks_p99']:g}/{f['latency_ticks_max']}"
        frac = "n/a" if f["detected_fraction"] is None else f"{100 * f['detected_fraction']:.0f} %"
        print(f"  {kind:17s} trials {f['trials']:4d} injected {f['injected']:4d} detected {f['detected']:4d} ({frac}) "
              f"latency p50/p99/max {lat} ticks, peak true force after {f['peak_force_after_n']:.0f} N, "
              f"unsafe {f['unsafe']}; endings {f['endings']}; by {f['detected_by']}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kinematic", type=int, default=1000)
    ap.add_argument("--pybullet", type=int, default=100)
    ap.add_argument("--emulator", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kill-at", type=int, default=400, help="SIGKILL the kinematic campaign once it has stored this many")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    d = Path(tempfile.mkdtemp(prefix="autoinsert-faults-"))
    report: dict = {}
    for sim, n in (("kinematic", a.kinematic), ("pybullet", a.pybullet)):
        if n:
            t0 = time.perf_counter()
            s = _campaign(sim, n, a.workers, d / f"{sim}.db", min(a.kill_at, n // 2) if sim == "kinematic" else None)
            s["wall_s"] = time.perf_counter() - t0
            report[sim] = s
            _print_table(f"{sim}: {s['n']} trials, {s['successes']} seated, failures {s['failure_modes']}, "
                         f"{s['wall_s']:.0f} s wall" + (f"; SIGKILL: {s['sigkill']}" if "sigkill" in s else ""),
                         s["faults"])
    if a.emulator:  # one trial at a time: the timed kinds run on the real-time loop, which a loaded core makes late
        t0 = time.perf_counter()
        s = _campaign("emulator", a.emulator, 1, d / "emulator.db")
        s["wall_s"] = time.perf_counter() - t0
        report["emulator"] = s
        _print_table(f"emulator (--robot vme): {s['n']} trials, {s['successes']} seated, failures "
                     f"{s['failure_modes']}, {s['wall_s']:.0f} s wall", s["faults"])
    if a.json:
        print(json.dumps(report))


if __name__ == "__main__":
    main()
