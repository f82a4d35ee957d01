"""Size and cost of a tick-by-tick trace of a 60 s insertion (autoinsert run --trace, trace view, trace export).

A 60 s run at the arm's 100 Hz is 6000 ticks. Here: the exploratory tree on
the kinematic simulator with a far misaligned receptacle (the longest runs seen, about 45 s), cut at ``--seconds``
simulated seconds (default 60), recorded once with the simulator's truth and
once without a recorder, to measure

- the trace's size (plain JSONL and gzip-compressed, ``.jsonl.gz``), per tick
  and for the whole run (a run that ends earlier is also scaled to 6000 ticks);
- the recorder's cost per tick (the time spent in its calls), and the run's
  wall time per tick with and without it;
- reading it back, and the sizes of the replay page and of the Groot2 log.

    python benchmarks/trace_size.py [--seconds 60] [--seed 1] [--json]
"""

from __future__ import annotations

import argparse
import gzip
import json
import tempfile
import time
from pathlib import Path

from autoinsert.fixture import ReceptacleGeometry, seat_check
from autoinsert.review.btlog import btlog_bytes
from autoinsert.review.replay import replay_html
from autoinsert.review.trace import TraceRecorder, read_trace
from autoinsert.runner import run_insertion
from sims.kinematic import KinematicConfig, KinematicSim

MISALIGN = (0.04, -0.03, 0.01, 0.0, 0.0, 0.02)  # 40, -30, 10 mm and 1.1 deg of yaw: a long search


def _run(seconds: float, seed: int, recorder: TraceRecorder | None) -> tuple[object, float, float]:
    """The outcome, the run's wall time, and the time spent in the recorder's calls."""
    rec = ReceptacleGeometry(misalign=MISALIGN)
    ksim = KinematicSim(KinematicConfig(receptacle=rec, seed=seed))
    spent = [0.0]

    def timed(root: object, sensing: object, tick: int) -> None:
        t = time.perf_counter()
        recorder(root, sensing, tick)  # type: ignore[misc]
        spent[0] += time.perf_counter() - t

    if recorder is not None:
        recorder.bind_truth(ksim.plate_pose_in_receptacle)
    t0 = time.perf_counter()
    out = run_insertion("exploratory", ksim, rec, lambda: seat_check(ksim.plate_pose_in_receptacle(), rec),
                        max_time_s=seconds, observers=() if recorder is None else (timed,))
    return out, time.perf_counter() - t0, spent[0]


def measure(seconds: float = 60.0, seed: int = 1) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.jsonl"
        _, plain_s, _ = _run(seconds, seed, None)
        recorder = TraceRecorder(path, tree="exploratory", meta={"sim": "kinematic", "seed": seed})
        out, traced_s, recorder_s = _run(seconds, seed, recorder)
        recorder.finish(out)
        raw = path.read_bytes()
        gz = gzip.compress(raw, compresslevel=6)
        t0 = time.perf_counter()
        trace = read_trace(path)
        read_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        page = replay_html(trace)
        page_s = time.perf_counter() - t0
        btlog = btlog_bytes(trace)
    ticks = len(trace.ticks)
    per_tick = len(raw) / ticks
    return {
        "ticks": ticks,
        "sim_time_s": round(float(trace.ticks[-1]["t"]), 2),
        "outcome": out.failure_mode or "inserted",  # type: ignore[attr-defined]
        "trace_bytes": len(raw),
        "trace_gz_bytes": len(gz),
        "bytes_per_tick": round(per_tick, 1),
        "gz_bytes_per_tick": round(len(gz) / ticks, 1),
        "trace_mib_per_6000_ticks": round(per_tick * 6000 / 2**20, 2),
        "trace_gz_mib_per_6000_ticks": round(len(gz) / ticks * 6000 / 2**20, 2),
        "header_bytes": len(raw.split(b"\n", 1)[0]),
        "recorder_ms_per_tick": round(recorder_s / ticks * 1e3, 3),
        "traced_run_ms_per_tick": round(traced_s / ticks * 1e3, 3),
        "run_ms_per_tick_untraced": round(plain_s / ticks * 1e3, 3),
        "read_s": round(read_s, 3),
        "replay_page_bytes": len(page.encode("utf-8")),
        "replay_build_s": round(page_s, 3),
        "btlog_bytes": len(btlog),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds to record (default 60)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = measure(args.seconds, args.seed)
    if args.json:
        print(json.dumps(res))
        return
    print(f"trace of {res['ticks']} ticks ({res['sim_time_s']} s simulated, {res['outcome']}):")
    print(f"  {res['trace_bytes'] / 2**20:.2f} MiB JSONL ({res['bytes_per_tick']} B/tick), "
          f"{res['trace_gz_bytes'] / 2**20:.2f} MiB gzipped ({res['gz_bytes_per_tick']} B/tick); header "
          f"{res['header_bytes'] / 1024:.1f} KiB")
    print(f"  per 6000 ticks (60 s): {res['trace_mib_per_6000_ticks']} MiB, "
          f"{res['trace_gz_mib_per_6000_ticks']} MiB gzipped")
    print(f"  recorder {res['recorder_ms_per_tick']} ms/tick (the run {res['run_ms_per_tick_untraced']} ms/tick "
          f"untraced, {res['traced_run_ms_per_tick']} traced); read back in {res['read_s']} s")
    print(f"  replay page {res['replay_page_bytes'] / 2**20:.2f} MiB, built in {res['replay_build_s']} s; "
          f"Groot2 log {res['btlog_bytes'] / 1024:.1f} KiB")


if __name__ == "__main__":
    main()
