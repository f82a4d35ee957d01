"""Benchmark of the discrepancy workflow: detection threshold per effect, false naming, wall time.

For each vocabulary effect (one representative joint / axis each, ``--all``
for every one), seeded logs are made with the effect hidden in the testbed
(``tests/discrepancy/hidden.py``: the simulated theodolite on the testbed's
true arm for pose logs, the testbed's true wrist wrench with a perturbed
payload body or sensor for wrench logs), at sizes given in multiples of the
noise floor. The size of an effect is the RMS over the log's rows of the
change it makes to the predicted measurements (3-D tool position for pose
logs, channel / sigma for wrench logs), divided by the log's noise floor;
the value giving a size is found from the workflow's own linearization on a
reference log of the same design.

An effect is *named correctly* when the verdict is ``explained`` and the
named effects are exactly that one, at its joint / axis, with a value within
20 %. For each effect the benchmark reports the smallest size on the ladder at
which >= 95 % of the seeded logs are named correctly (sizes are tried in
order; a size is abandoned as soon as 95 % is out of reach). Then the
false-naming rate on clean logs (target <= 5 %) and the wall time of
``autoinsert discrepancy`` on a 400-row log with plots (target <= 10 s).

    python benchmarks/discrepancy.py [--seeds 20] [--clean 40] [--rows 400] [--all] [--jobs 2] [-o out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "discrepancy"))

from hidden import arm, pose_log, wrench_log  # noqa: E402

from autoinsert.discrepancy.problems import PoseProblem, WrenchProblem  # noqa: E402
from autoinsert.discrepancy.workflow import analyze  # noqa: E402
from autoinsert.robot.model import default_model  # noqa: E402

LADDER = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)
POSE_PAYLOADS = ("empty", "plate", "heavy")
WRENCH_PAYLOADS = ("plate",)


def _pose(eid, where):
    def make(v, n, seed):
        if eid == "joint_offset":
            e = arm(joint_offset={where: v})
        elif eid == "link_length":
            e = arm(link_length={where: v})
        elif eid == "joint_compliance":
            e = arm(joint_compliance={where: v})
        elif eid == "base_tilt":
            e = arm(base_tilt=(v, 0.0) if where == "x" else (0.0, v))
        else:
            e = arm(tool_offset=tuple(v * (a == where) for a in "xyz"))
        return pose_log(n, errors=e, payloads=POSE_PAYLOADS, seed=seed)
    return make


def _wrench(eid, where):
    def make(v, n, seed):
        kw = {}
        if eid == "sensor_bias":
            kw["bias"] = tuple(v * (c == where) for c in ("fx", "fy", "fz", "tx", "ty", "tz"))
        elif eid == "payload_mass":
            kw["mass_delta"] = v
        elif eid == "payload_com":
            kw["com_delta"] = tuple(v * (a == where) for a in "xyz")
        else:
            kw["rotation"] = tuple(v * (a == where) for a in "xyz")
        return wrench_log(n, payloads=WRENCH_PAYLOADS, seed=seed, **kw)
    return make


REPRESENTATIVE = [
    ("pose", "joint_offset", 3), ("pose", "link_length", 3), ("pose", "joint_compliance", 3),
    ("pose", "base_tilt", "y"), ("pose", "tool_offset", "z"),
    ("wrench", "sensor_bias", "tz"), ("wrench", "payload_mass", "–"), ("wrench", "payload_com", "z"),
    ("wrench", "sensor_rotation", "y"),
]
ALL = (
    [("pose", "joint_offset", j) for j in range(1, 6)] + [("pose", "link_length", j) for j in range(2, 6)]
    + [("pose", "joint_compliance", j) for j in (2, 3, 4)] + [("pose", "base_tilt", a) for a in "xy"]
    + [("pose", "tool_offset", a) for a in "xyz"]
    + [("wrench", "sensor_bias", c) for c in ("fx", "fy", "fz", "tx", "ty", "tz")] + [("wrench", "payload_mass", "–")]
    + [("wrench", "payload_com", a) for a in "xyz"] + [("wrench", "sensor_rotation", a) for a in "xyz"]
)


def unit_size(kind: str, eid: str, where, rows: int) -> float:
    """Size (multiples of the noise floor) of a unit value of the effect, on a reference clean log."""
    model = default_model()
    if kind == "pose":
        log = pose_log(rows, payloads=POSE_PAYLOADS, seed=999)
        prob = PoseProblem(log, model)
        col = prob.columns({}, [(eid, where, None)])[:, :, 0]
        cov = prob.covariance({})
        floor = np.sqrt(np.mean(np.trace(cov, axis1=1, axis2=2)))
        return float(np.sqrt(np.mean(np.sum(col**2, axis=1))) / floor)
    log = wrench_log(rows, payloads=WRENCH_PAYLOADS, seed=999)
    prob = WrenchProblem(log, model)
    key = (eid, where, WRENCH_PAYLOADS[0] if eid.startswith("payload") else None)
    col = prob.columns({}, [key])[:, :, 0] / prob.sigma
    cov = prob.covariance({})
    floor = np.sqrt(np.mean(np.diagonal(cov, axis1=1, axis2=2) / prob.sigma**2))
    return float(np.sqrt(np.mean(col**2)) / floor)


def _one(job):
    kind, eid, where, value, rows, seed = job
    make = (_pose if kind == "pose" else _wrench)(eid, where)
    log = make(value, rows, seed)
    r = analyze(log, seed=seed).report
    named = [(e["id"], e["where"]) for e in r["effects"]]
    ok = (r["verdict"] == "explained" and named == [(eid, where)]
          and abs(r["effects"][0]["value"] - value) <= 0.2 * abs(value))
    return ok, r["verdict"], named


def threshold(kind, eid, where, rows, seeds, pool) -> dict:
    u = unit_size(kind, eid, where, rows)
    need = int(np.ceil(0.95 * seeds))
    tried = []
    for size in LADDER:
        value = size / u
        jobs = [(kind, eid, where, value, rows, 1000 + s) for s in range(seeds)]
        ok = fails = 0
        outcomes: dict[str, int] = {}
        # in chunks, so that a size can be abandoned as soon as 95 % is out of reach
        chunk = max(2, getattr(pool, "_max_workers", 1) * 2) if pool else 1
        for i in range(0, seeds, chunk):
            res = list(pool.map(_one, jobs[i:i + chunk])) if pool else [_one(j) for j in jobs[i:i + chunk]]
            for good, verdict, named in res:
                ok += good
                fails += not good
                key = verdict if good or not named else f"{verdict}: " + ", ".join(f"{a} {b}" for a, b in named)
                outcomes[key] = outcomes.get(key, 0) + 1
            if seeds - fails < need:
                break
        tried.append({"size": size, "value": value, "named_correctly": ok, "runs": ok + fails, "outcomes": outcomes})
        if ok >= need:
            return {"effect": f"{eid} {where}" if where != "–" else eid, "kind": kind, "threshold_size": size,
                    "threshold_value": value, "value_per_unit_size": 1.0 / u, "ladder": tried}
    return {"effect": f"{eid} {where}", "kind": kind, "threshold_size": None, "ladder": tried}


def _clean(job):
    kind, rows, seed = job
    log = pose_log(rows, payloads=POSE_PAYLOADS, seed=seed) if kind == "pose" else \
        wrench_log(rows, payloads=WRENCH_PAYLOADS, seed=seed)
    r = analyze(log, seed=seed).report
    return r["verdict"], [f"{e['id']} {e['where']}" for e in r["effects"]]


def wall_time(rows: int) -> dict:
    from autoinsert.discrepancy.commands import add_discrepancy
    from autoinsert.measurement_logs import write_pose_log, write_wrench_log

    p = argparse.ArgumentParser()
    add_discrepancy(p.add_subparsers(dest="c"))
    out = {}
    with tempfile.TemporaryDirectory() as d:
        write_pose_log(f"{d}/pose.csv", pose_log(rows, errors=arm(joint_offset={3: 0.003}), seed=5))
        write_wrench_log(f"{d}/wrench.csv", wrench_log(rows, payloads=WRENCH_PAYLOADS, mass_delta=0.3, seed=5))
        for kind in ("pose", "wrench"):
            times = []
            for _ in range(3):
                args = p.parse_args(["discrepancy", f"{d}/{kind}.csv", "--report", f"{d}/r.json", "--plots", f"{d}/plots",
                                     "--write-model", f"{d}/ov.yaml", "--json"])
                t0 = time.perf_counter()
                import contextlib
                import io

                with contextlib.redirect_stdout(io.StringIO()):
                    args.func(args)
                times.append(time.perf_counter() - t0)
            out[kind] = {"median_s": float(np.median(times)), "max_s": float(np.max(times))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeded logs per effect and size")
    ap.add_argument("--clean", type=int, default=40, help="clean logs per kind for the false-naming rate")
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--all", action="store_true", help="every joint / axis, not one representative per effect")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--only", default=None, help="comma-separated effect ids to run")
    ap.add_argument("-o", "--output", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    effects = ALL if args.all else REPRESENTATIVE
    if args.only:
        keep = set(args.only.split(","))
        effects = [e for e in effects if e[1] in keep]
    pool = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    try:
        thresholds = []
        for kind, eid, where in effects:
            res = threshold(kind, eid, where, args.rows, args.seeds, pool)
            thresholds.append(res)
            print(f"# {res['effect']}: {res['threshold_size']} x noise floor", file=sys.stderr, flush=True)
        clean = {}
        for kind in ("pose", "wrench"):
            jobs = [(kind, args.rows, 5000 + s) for s in range(args.clean)]
            res = list(pool.map(_clean, jobs)) if pool else [_clean(j) for j in jobs]
            verdicts: dict[str, int] = {}
            for v, _ in res:
                verdicts[v] = verdicts.get(v, 0) + 1
            false = [n for _, n in res if n]
            clean[kind] = {"logs": args.clean, "false_naming_rate": len(false) / args.clean, "verdicts": verdicts,
                           "falsely_named": false}
    finally:
        if pool:
            pool.shutdown()
    total_clean = sum(c["logs"] for c in clean.values())
    out = {
        "benchmark": "discrepancy workflow (benchmarks/discrepancy.py)",
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": platform.python_version()},
        "rows_per_log": args.rows,
        "seeds_per_size": args.seeds,
        "criterion": "verdict explained, exactly the hidden effect named at its joint/axis, value within 20 %; "
                     ">= 95 % of seeded logs",
        "pose_payloads": list(POSE_PAYLOADS),
        "wrench_payloads": list(WRENCH_PAYLOADS),
        "thresholds": [{k: v for k, v in t.items() if k != "ladder"} for t in thresholds],
        "false_naming_rate_clean": sum(len(c["falsely_named"]) for c in clean.values()) / total_clean,
        "false_naming_target": 0.05,
        "clean": clean,
        "wall_time_400_rows_s": wall_time(400),
        "wall_time_target_s": 10.0,
        "details": thresholds,
        "benchmark_wall_time_s": time.perf_counter() - t0,
    }
    text = json.dumps(out, indent=1)
    if args.output:
        Path(args.output).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
