"""The campaign store under stress, bigger than the tests: is any finished trial lost or stored twice?

Scenarios (the trials are the scripted double, ``tests/trials/doubles.py:scripted_trial``: no physics):

- ``two_writers``: two ``autoinsert trials`` processes, other campaigns, one new store, started together,
  while this process polls the store read-only (``TrialStore.open(readonly=True)``);
- ``same_config_twice``: the same campaign from two processes at once;
- ``enospc_max_page_count``: the store's ``PRAGMA max_page_count`` pinned a few pages above its size (SQLite
  then fails writes with SQLITE_FULL, "database or disk is full", as on ENOSPC); the CLI run in this
  process; then the limit removed and the same command run again;
- ``enospc_tmpfs``: a real full disk, if this machine lets us mount one (root, ``mount -t tmpfs -o size=``):
  the store on a small tmpfs, then the tmpfs remounted larger and the same command run again;
- ``sigkill_cycles``: ``autoinsert trials`` SIGKILLed (with its workers) mid-run, again and again, then run
  to completion; every row seen before a kill must be there, unchanged, at the end.

Per scenario: trials expected, stored, lost (expected but absent at the end, or a row seen before that
changed or vanished), duplicated (a (campaign, point, index) stored twice), reader errors, exit codes, the
message seen.

    python benchmarks/store_stress.py [--n 500] [--cycles 20] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "trials"))
from trials_helpers import start_cli as start  # noqa: E402  (the suite's launcher of separate campaign processes)
from trials_helpers import page_limited_open  # noqa: E402
from trials_helpers import trials_argv as argv  # noqa: E402

def wait_ready(work: Path, go: Path, procs: list[subprocess.Popen]) -> None:
    deadline = time.monotonic() + 120
    while len(list(work.glob(f"{go.name}.*.ready"))) < len(procs):
        if any(p.poll() is not None for p in procs) or time.monotonic() > deadline:
            raise RuntimeError("a campaign process did not start: " + " | ".join(
                p.stderr.read() for p in procs if p.poll() is not None))
        time.sleep(0.01)


def rows(db: Path) -> list[tuple]:
    if not db.exists():
        return []
    con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=30)
    try:
        return con.execute("SELECT * FROM trial ORDER BY id").fetchall()
    except sqlite3.OperationalError as exc:
        if "no such table" in str(exc):
            return []
        raise
    finally:
        con.close()


def tally(db: Path, expected: set[tuple[int, int, int]], seen_before: dict | None = None) -> dict:
    """stored / lost / duplicated of the store against the ``(campaign_id, point, index)`` keys expected."""
    rs = rows(db)
    keys = [(r[1], r[2], r[3]) for r in rs]
    by_key = {k: r for k, r in zip(keys, rs)}
    changed = 0 if seen_before is None else sum(1 for k, r in seen_before.items() if by_key.get(k) != r)
    return {"expected": len(expected), "stored": len(set(keys) & expected),
            "lost": len(expected - set(keys)) + changed, "changed_or_vanished": changed,
            "duplicated": len(keys) - len(set(keys)), "unexpected": len(set(keys) - expected)}


def last_line(text: str) -> str:
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def campaign_ids(db: Path) -> dict[int, int]:
    """seed -> campaign id."""
    con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=30)
    try:
        return {seed: cid for cid, seed in con.execute("SELECT id, seed FROM campaign")}
    finally:
        con.close()


# -- scenarios ---------------------------------------------------------------------------------------------

def two_writers(work: Path, n: int, seeds: tuple[int, int], name: str) -> dict:
    from autoinsert.trials.store import StoreError, TrialStore, check_store

    db, go = work / f"{name}.db", work / f"{name}.go"
    procs = [start(work, argv(db, n, seed=s), go) for s in seeds]
    wait_ready(work, go, procs)
    go.touch()
    polls, reader_errors, first_reader_error, regressions = 0, 0, "", 0
    seen: dict[tuple, tuple] = {}
    last = 0
    while any(p.poll() is None for p in procs):
        try:
            if check_store(db):
                with TrialStore.open(db, readonly=True) as st:
                    got = {}
                    for c in st.campaigns():
                        for r in st.trials(c.id):
                            got[(c.id, r.point, r.trial_index)] = (r.spec, r.result, r.error)
                    if len(got) < last:
                        regressions += 1
                    last = len(got)
                    for k, v in got.items():
                        if seen.setdefault(k, v) != v:
                            regressions += 1
                polls += 1
        except (StoreError, sqlite3.Error) as exc:
            reader_errors += 1
            first_reader_error = first_reader_error or str(exc)
        time.sleep(0.02)
    outs = [p.communicate() for p in procs]  # (stdout, stderr): the summary line, or the error
    ids = campaign_ids(db)
    expected = {(ids[s], 0, i) for s in set(seeds) if s in ids for i in range(n)}
    if len(ids) < len(set(seeds)):
        expected |= {(-s, 0, i) for s in set(seeds) if s not in ids for i in range(n)}
    out = {"scenario": name, **tally(db, expected)}
    with TrialStore.open(db, readonly=True) as st:
        final = {(c.id, r.point, r.trial_index): (r.spec, r.result, r.error)
                 for c in st.campaigns() for r in st.trials(c.id)}
    out.update(exit_codes=[p.returncode for p in procs], reader_polls=polls, reader_errors=reader_errors,
               reader_rows_not_as_stored=regressions + sum(1 for k, v in seen.items() if final.get(k) != v),
               message=" | ".join(f"exit {p.returncode}: {last_line(e) or last_line(o)}"
                                  for p, (o, e) in zip(procs, outs)))
    if first_reader_error:
        out["reader_error"] = first_reader_error
    return out


def run_cli(args: list[str]) -> tuple[int, str]:
    from autoinsert import cli

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main(args)
    return rc, err.getvalue()


def enospc_max_page_count(work: Path, n: int) -> dict:
    from autoinsert.trials.store import TrialStore

    db = work / "full.db"
    real = TrialStore.__dict__["open"]  # the classmethod itself, put back as it was
    TrialStore.open, _ = page_limited_open(extra_pages=10)
    try:
        rc_full, err = run_cli(argv(db, n, sleep_s=0.0))
    finally:
        TrialStore.open = real
    kept = {(r[1], r[2], r[3]): r for r in rows(db)}
    rc_resume, err2 = run_cli(argv(db, n, sleep_s=0.0))
    expected = {(1, 0, i) for i in range(n)}
    return {"scenario": "enospc_max_page_count", **tally(db, expected, kept), "stored_when_full": len(kept),
            "exit_codes": [rc_full, rc_resume], "traceback": "Traceback" in err + err2,
            "message": last_line(err), "after_resume": last_line(err2) or "(exit 0, no message)"}


def enospc_tmpfs(work: Path, n: int, size_kb: int = 512) -> dict:
    out: dict = {"scenario": "enospc_tmpfs"}
    if os.geteuid() != 0:
        return {**out, "skipped": "not root: cannot mount a tmpfs"}
    mnt = Path(tempfile.mkdtemp(prefix="store-tmpfs-"))
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(mnt)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        mnt.rmdir()
        return {**out, "skipped": f"mount refused: {r.stderr.strip()}"}
    try:
        db = mnt / "t.db"
        rc_full, err = run_cli(argv(db, n, sleep_s=0.0))
        kept = {(r[1], r[2], r[3]): r for r in rows(db)}
        files = {p.name: p.stat().st_size for p in mnt.iterdir()}
        subprocess.run(["mount", "-o", "remount,size=64m", str(mnt)], check=True)  # space freed
        rc_resume, err2 = run_cli(argv(db, n, sleep_s=0.0))
        expected = {(1, 0, i) for i in range(n)}
        out.update(tally(db, expected, kept), tmpfs_kb=size_kb, files_when_full=files, stored_when_full=len(kept),
                   exit_codes=[rc_full, rc_resume], traceback="Traceback" in err + err2, message=last_line(err),
                   after_resume=last_line(err2) or "(exit 0, no message)")
        return out
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
        with contextlib.suppress(OSError):
            mnt.rmdir()


def sigkill_cycles(work: Path, n: int, cycles: int, rng: random.Random) -> dict:
    db = work / "kill.db"
    args = argv(db, n, sleep_s=0.01, workers=2)
    seen: dict[tuple, tuple] = {}
    killed, finished_early, changed = 0, 0, 0
    for c in range(cycles):
        go = work / f"kill{c}.go"
        go.touch()
        proc = start(work, args, go)
        start_rows = len(seen)
        target = start_rows + rng.randint(1, max(2, (n - start_rows) // max(1, cycles - c)))
        deadline = time.monotonic() + 120
        current: dict = {}
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                current = {(r[1], r[2], r[3]): r for r in rows(db)}
            except sqlite3.Error:
                pass
            if len(current) >= target:
                break
            time.sleep(0.01)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            killed += 1
        else:
            finished_early += 1
        proc.communicate(timeout=30)
        after = {(r[1], r[2], r[3]): r for r in rows(db)}
        changed += sum(1 for k, r in seen.items() if after.get(k) != r)
        seen.update(after)
        if len(after) >= n:
            break
    rc, err = run_cli(args)  # to completion
    expected = {(1, 0, i) for i in range(n)}
    out = {"scenario": "sigkill_cycles", **tally(db, expected, seen), "kills": killed,
           "finished_before_kill": finished_early, "changed_between_cycles": changed, "exit_codes": [rc],
           "message": last_line(err) or "(exit 0, no message)"}
    con = sqlite3.connect(db)
    out["integrity"] = con.execute("PRAGMA integrity_check").fetchone()[0]
    con.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500, help="trials per campaign (default 500)")
    ap.add_argument("--cycles", type=int, default=20, help="SIGKILL/resume cycles (default 20)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the kill points (default 1)")
    ap.add_argument("--only", action="append", default=None, help="run only this scenario (repeatable)")
    ap.add_argument("--json", action="store_true", help="print one JSON object per scenario")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    scenarios = {
        "two_writers": lambda w: two_writers(w, a.n, (5, 6), "two_writers"),
        "same_config_twice": lambda w: two_writers(w, a.n, (5, 5), "same_config_twice"),
        "enospc_max_page_count": lambda w: enospc_max_page_count(w, a.n),
        "enospc_tmpfs": lambda w: enospc_tmpfs(w, a.n),
        "sigkill_cycles": lambda w: sigkill_cycles(w, max(a.n, 300), a.cycles, rng),
    }
    bad = 0
    with tempfile.TemporaryDirectory(prefix="store-stress-") as d:
        for name, fn in scenarios.items():
            if a.only and name not in a.only:
                continue
            work = Path(d) / name
            work.mkdir()
            t0 = time.perf_counter()
            res = fn(work)
            res["wall_s"] = round(time.perf_counter() - t0, 1)
            bad += bool(res.get("lost") or res.get("duplicated") or res.get("reader_errors")
                        or res.get("reader_rows_not_as_stored") or res.get("traceback"))
            if a.json:
                print(json.dumps(res))
            else:
                head = " ".join(f"{k}={res[k]}" for k in ("expected", "stored", "lost", "duplicated") if k in res)
                rest = {k: v for k, v in res.items() if k not in ("scenario", "expected", "stored", "lost",
                                                                  "duplicated", "message")}
                print(f"{name}: {head or res.get('skipped', '')}")
                print(f"    {json.dumps(rest)}")
                if res.get("message"):
                    print(f"    message: {res['message']}")
            sys.stdout.flush()
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
