"""A longer fuzz run of every input the CLI reads: the properties of tests/fuzz, many more cases, failures counted.

The test suite runs each property with Hypothesis' ``ci`` profile (a few dozen seeded cases, stopping at the
first failure). Here the same strategies and checks (each tests/fuzz module's ``FUZZ`` list) run with
``--cases`` cases per input kind (shared among that kind's entry points; default: the ``long`` profile's
10,000), generation only (no shrinking), within ``--max-s`` seconds per kind, and every failing case is
counted rather than stopping the run. It prints, per kind, the cases tried, the failures and the seconds, and
the first distinct failures (exception and message) of each kind; exit code 1 if any case failed.

    python benchmarks/fuzz.py [--cases 10000] [--max-s 600] [--kind SUBSTRING] [--seed 0] [--save DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FUZZ_DIR = ROOT / "tests" / "fuzz"
sys.path.insert(0, str(FUZZ_DIR))

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402


class _TimeUp(Exception):
    """The kind's time budget is spent."""


def _load() -> list:
    """Every ``Fuzz`` entry of the tests/fuzz modules, in file order."""
    import importlib

    importlib.import_module("conftest")  # registers the profiles
    entries = []
    for path in sorted(FUZZ_DIR.glob("test_fuzz_*.py")):
        entries += getattr(importlib.import_module(path.stem), "FUZZ", [])
    return entries


def _signature(exc: BaseException) -> str:
    """Exception type, its first line, and where it was raised (the innermost frame outside the checks)."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb)
                  if "tests/fuzz" not in f.filename and "hypothesis" not in f.filename), "")
    first = (str(exc).strip().splitlines() or [""])[0]
    first = re.sub(r"/tmp/autoinsert-fuzz-\w+/", "", first)
    first = re.sub(r"\d+", "N", re.sub(r"(0x|\\x)[0-9a-fA-F]+", r"\1N", first))[:120]
    return f"{type(exc).__name__}: {first}" + (f" [{where}]" if where else "")


def run_entry(entry, cases: int, deadline: float, seed_value: int, save: Path | None = None) -> dict:
    """Run one entry point's property for up to ``cases`` cases, stopping at ``deadline`` (monotonic)."""
    tried = 0
    failures: Counter[str] = Counter()

    @seed(seed_value)
    @settings(max_examples=max(cases, 1), deadline=None, database=None, phases=(Phase.generate,),
              derandomize=False, print_blob=False, report_multiple_bugs=False,
              suppress_health_check=list(HealthCheck))
    @given(entry.strategy())
    def run(case):
        nonlocal tried
        if time.monotonic() > deadline:
            raise _TimeUp
        tried += 1
        try:
            entry.check(case)
        except Exception as exc:  # a failing case: count it, keep going
            sig = _signature(exc)
            failures[sig] += 1
            if save is not None and failures[sig] == 1:  # the first case of each distinct failure
                save.mkdir(parents=True, exist_ok=True)
                n = len(list(save.iterdir()))
                data = case if isinstance(case, bytes) else repr(case).encode()
                (save / f"{n:03d}.case").write_bytes(data)
                (save / f"{n:03d}.txt").write_text(f"{entry.kind} / {entry.name}\n{sig}\n\n"
                                                   + "".join(traceback.format_exception(exc)))

    t0 = time.perf_counter()
    if cases > 0:
        try:
            run()
        except _TimeUp:
            pass
        except Exception as exc:  # Hypothesis itself gave up (a flaky strategy, a health check): say so, go on
            failures[f"the run stopped: {_signature(exc)}"] += 1
    return {"kind": entry.kind, "entry": entry.name, "cases": tried, "failures": sum(failures.values()),
            "seconds": time.perf_counter() - t0, "distinct": dict(failures.most_common())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=None, help="cases per input kind (default: the long profile's)")
    ap.add_argument("--max-s", type=float, default=600.0, help="time budget per input kind [s] (default 600)")
    ap.add_argument("--kind", default=None, help="only the kinds (or entry points) whose name contains this")
    ap.add_argument("--seed", type=int, default=0, help="seed of the case generation (default 0)")
    ap.add_argument("--show", type=int, default=3, help="distinct failures to print per kind (default 3)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    ap.add_argument("--save", type=Path, default=None, metavar="DIR",
                    help="write the first case of each distinct failure (and its traceback) to DIR")
    args = ap.parse_args(argv)
    os.environ.setdefault("AUTOINSERT_FUZZ_PROFILE", "long")
    entries = _load()
    cases = args.cases if args.cases is not None else settings.get_profile("long").max_examples
    if args.kind:
        entries = [e for e in entries if args.kind.lower() in f"{e.kind} {e.name}".lower()]
    kinds: dict[str, list] = {}
    for e in entries:
        kinds.setdefault(e.kind, []).append(e)
    rows, per_entry = [], []
    for kind, group in kinds.items():
        t0 = time.monotonic()
        end = t0 + args.max_s
        row = {"kind": kind, "cases": 0, "failures": 0, "seconds": 0.0, "distinct": Counter()}
        for i, e in enumerate(group):
            share = cases // len(group) + (1 if i < cases % len(group) else 0)
            left = len(group) - i
            budget_end = time.monotonic() + (end - time.monotonic()) / left
            r = run_entry(e, share, budget_end, args.seed, args.save)
            per_entry.append(r)
            row["cases"] += r["cases"]
            row["failures"] += r["failures"]
            row["distinct"].update(r["distinct"])
            if not args.json:
                print(f"  {kind} / {e.name}: {r['cases']} cases, {r['failures']} failures, {r['seconds']:.1f} s",
                      file=sys.stderr, flush=True)
        row["seconds"] = time.monotonic() - t0
        rows.append(row)
    if args.json:
        print(json.dumps({"rows": [dict(r, distinct=dict(r["distinct"])) for r in rows], "entries": per_entry}))
    else:
        width = max(len(r["kind"]) for r in rows) if rows else 10
        print(f"{'input kind':{width}s}  {'cases':>7s}  {'failures':>8s}  {'seconds':>8s}")
        for r in rows:
            print(f"{r['kind']:{width}s}  {r['cases']:7d}  {r['failures']:8d}  {r['seconds']:8.1f}")
        total = sum(r["cases"] for r in rows), sum(r["failures"] for r in rows), sum(r["seconds"] for r in rows)
        print(f"{'total':{width}s}  {total[0]:7d}  {total[1]:8d}  {total[2]:8.1f}")
        for r in rows:
            for sig, n in list(r["distinct"].most_common())[:args.show]:
                print(f"  {r['kind']}: {n} x {sig}")
    return 1 if any(r["failures"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
