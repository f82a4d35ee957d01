"""The campaign store under stress, and its schema-version-1 migration.

- schema version 2 adds ``trial.fault_json``; a version-1 store (made here by hand with the old schema text)
  opens read-only untouched and read-write migrated;
- two campaigns (other configurations, or the same one twice) writing one store at once from two processes:
  every trial stored exactly once, no "database is locked";
- a reader (``TrialStore.open(readonly=True)``, the ``report`` path) while a campaign writes: whole rows of a
  growing set, no exception;
- a full disk (SQLite's own ``max_page_count`` limit, which reports SQLITE_FULL "database or disk is full"
  exactly as a write meeting ENOSPC does): the trials stored before are kept, the CLI says so in one sentence
  and exits 2, and rerunning once there is space completes the rest without duplicates;
- SIGKILL mid-run of ``autoinsert trials``: rerunning completes it, the rows stored before the kill unchanged.

The trials are the scripted double (``tests/trials/doubles.py``): no physics runs.
"""

from __future__ import annotations

import hashlib
import os
import signal
import sqlite3
import subprocess
import threading
import time
from pathlib import Path

import pytest
from trials_helpers import expected, make_cfg, outcomes, page_limited_open, start_cli, trials_argv

from autoinsert import cli
from autoinsert.trials import store as store_mod
from autoinsert.trials.campaign import run_campaign
from autoinsert.trials.spec import AXES, TrialResult, TrialSpec
from autoinsert.trials.store import (SCHEMA_VERSION, StoreError, StoreFullError, TrialStore, check_store)
from autoinsert.trials.worker import run_one


# -- helpers -----------------------------------------------------------------------------------------------

#: The trial table of store schema version 1 (autoinsert before ``fault_json``), as that version wrote it.
V1_SCHEMA = f"""
CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE campaign (
    id              INTEGER PRIMARY KEY,
    config_hash     TEXT NOT NULL UNIQUE,
    tree            TEXT NOT NULL,
    sim             TEXT NOT NULL,
    trial_fn        TEXT NOT NULL,
    config_json     TEXT NOT NULL,
    seed            INTEGER NOT NULL,
    n               INTEGER NOT NULL,
    n_points        INTEGER NOT NULL,
    project_version TEXT NOT NULL,
    created         TEXT NOT NULL
);
CREATE TABLE trial (
    id            INTEGER PRIMARY KEY,
    campaign_id   INTEGER NOT NULL REFERENCES campaign(id),
    point         INTEGER NOT NULL,
    trial_index   INTEGER NOT NULL,
    seed          INTEGER NOT NULL,
    clearance_m   REAL NOT NULL,
    config_json   TEXT NOT NULL,
    {", ".join(f"d{a} REAL NOT NULL" for a in AXES)},
    success       INTEGER NOT NULL,
    failure_mode  TEXT,
    sim_time_s    REAL NOT NULL,
    wall_time_s   REAL NOT NULL,
    peak_force_n  REAL NOT NULL,
    force_limit_n REAL NOT NULL,
    ticks         INTEGER NOT NULL,
    path_length_m REAL NOT NULL,
    error         TEXT,
    finished      TEXT NOT NULL,
    UNIQUE (campaign_id, point, trial_index)
);
"""


def make_v1_store(path: Path, cfg=None, k: int = 3) -> None:
    """A store as autoinsert with store schema version 1 left it (WAL, closed): one campaign, ``k`` trials
    (``cfg``'s first ``k`` trials, run here, if given: a campaign that can be resumed)."""
    con = sqlite3.connect(path, isolation_level=None)
    con.execute("PRAGMA journal_mode = WAL")
    con.execute("BEGIN IMMEDIATE")
    for stmt in V1_SCHEMA.split(";"):
        if stmt.strip():
            con.execute(stmt)
    con.execute("INSERT INTO meta VALUES ('schema_version', '1'), ('created_by', 'autoinsert 0.0.9')")
    con.execute(f"PRAGMA application_id = {store_mod.APPLICATION_ID}")
    con.execute("PRAGMA user_version = 1")
    if cfg is not None:
        ident = (cfg.config_hash(), cfg.tree, cfg.sim, cfg.trial_fn, cfg.identity_json(), cfg.seed, cfg.n,
                 len(cfg.points()))
        specs = [cfg.spec(0, i) for i in range(k)]
        results = [run_one(cfg.trial_fn, s) for s in specs]
    else:
        ident = ("c0ffee", "exploratory", "kinematic", "autoinsert.runner:run_trial", "{}", 1, k, 1)
        specs = [TrialSpec("exploratory", "kinematic", 0.001, (0.001 * i, 0, 0, 0, 0, 0.01), 100 + i, "{}")
                 for i in range(k)]
        results = [(TrialResult(i % 2 == 0, None if i % 2 == 0 else "jammed", 12.5, 0.8, 150.0, 2000.0, 1250, 0.4),
                    None) for i in range(k)]
    con.execute("INSERT INTO campaign (config_hash, tree, sim, trial_fn, config_json, seed, n, n_points, "
                "project_version, created) VALUES (?,?,?,?,?,?,?,?,'0.0.9','2024-01-01T00:00:00+00:00')", ident)
    for i, (spec, (r, err)) in enumerate(zip(specs, results)):
        con.execute(f"INSERT INTO trial VALUES (NULL, 1, 0, ?, ?, ?, ?, {', '.join('?' * 6)}, ?, ?, ?, ?, ?, ?, ?, ?, "
                    "?, '2024-01-01T00:00:00+00:00')",
                    (i, spec.seed, spec.clearance_m, spec.config_json, *spec.misalign, int(r.success), r.failure_mode,
                     r.sim_time_s, r.wall_time_s, r.peak_force_n, r.force_limit_n, r.ticks, r.path_length_m, err))
    con.execute("COMMIT")
    con.close()
    assert not Path(str(path) + "-wal").exists()


def snapshot(directory: Path) -> dict[str, tuple[str, int]]:
    return {p.name: (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(directory.iterdir()) if p.is_file()}


def raw_rows(db: Path) -> dict[tuple[int, int, int], tuple]:
    """Every stored trial row, whole (``SELECT *``), by ``(campaign_id, point, trial_index)``; asserts that no
    key is there twice."""
    con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro", uri=True, timeout=30)
    try:
        rows = con.execute("SELECT * FROM trial ORDER BY id").fetchall()
    finally:
        con.close()
    out = {(r[1], r[2], r[3]): r for r in rows}
    assert len(out) == len(rows), "a trial is stored twice"
    return out


def cli_cfg(n: int, *, seed: int = 5, sleep_s: float = 0.002):
    """The configuration :func:`trials_argv` describes (same campaign, same hash)."""
    return make_cfg(n=n, seed=seed, sleep_s=sleep_s)


def finish(proc: subprocess.Popen, timeout: float = 60) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"campaign did not finish in {timeout} s: {err}")
    return proc.returncode, out, err


def limit_pages(monkeypatch, extra_pages: int) -> list[int]:
    """Every store opened to write is as on a full disk (:func:`trials_helpers.page_limited_open`); the limits."""
    limited, limits = page_limited_open(extra_pages)
    monkeypatch.setattr(TrialStore, "open", limited)
    return limits


# -- task 1: the fault record column, schema version 1 still opens ----------------------------------------

def test_schema_version_is_2_with_a_nullable_fault_json_column(tmp_path):
    assert SCHEMA_VERSION == 2
    with TrialStore.open(tmp_path / "t.db") as st:
        cols = {r[1]: r for r in st._con.execute("PRAGMA table_info(trial)")}
        assert cols["fault_json"][2] == "TEXT" and cols["fault_json"][3] == 0  # nullable
        assert st._con.execute("PRAGMA user_version").fetchone()[0] == 2
        assert st._con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "2"


def test_a_trial_written_with_a_fault_reads_back_equal(tmp_path):
    fault = '{"kind": "sensor_dropout", "at_s": 1.25, "axes": ["fx", "fy"], "note": "caf\\u00e9 \\ud83d\\ude00"}'
    spec = TrialSpec("exploratory", "kinematic", 0.001, (0.001, 0.0, 0.0, 0.0, 0.0, 0.01), 42, "{}")
    result = TrialResult(False, "jammed", 3.5, 0.1, 120.0, 500.0, 350, 0.2)
    with TrialStore.open(tmp_path / "t.db") as st:
        camp, _ = st.ensure_campaign(config_hash="h", tree="exploratory", sim="kinematic", trial_fn="m:f",
                                     config_json="{}", seed=1, n=3, n_points=1, project_version="x")
        assert st.add_trial(camp.id, 0, 0, spec, result, None, fault_json=fault)
        assert st.add_trial(camp.id, 0, 1, spec, result)  # no fault: NULL
        assert not st.add_trial(camp.id, 0, 0, spec, result, fault_json="{}")  # already stored: unchanged
    with TrialStore.open(tmp_path / "t.db", readonly=True) as st:
        rows = list(st.trials(camp.id))
    assert [r.fault_json for r in rows] == [fault, None]
    assert rows[0].spec == spec and rows[0].result == result
    con = sqlite3.connect(tmp_path / "t.db")
    assert con.execute("SELECT fault_json FROM trial ORDER BY trial_index").fetchall() == [(fault,), (None,)]
    con.close()


def test_trial_row_keeps_its_positional_constructor():
    spec = TrialSpec("exploratory", "kinematic", 0.001, (0.0,) * 6, 1, "{}")
    result = TrialResult(True, None, 1.0, 0.1, 10.0, 500.0, 100, 0.1)
    row = store_mod.TrialRow(1, 0, 0, spec, result, None)
    assert row.fault_json is None
    assert store_mod.TrialRow(1, 0, 0, spec, result, None, '{"a": 1}').fault_json == '{"a": 1}'


def test_a_version_1_store_opens_read_only_untouched(tmp_path):
    db = tmp_path / "t.db"
    make_v1_store(db, k=3)
    before = snapshot(tmp_path)
    time.sleep(0.01)
    assert check_store(db) is True
    with TrialStore.open(db, readonly=True) as st:
        [camp] = st.campaigns()
        assert st.count() == 3 and st.done_keys(camp.id) == {(0, 0), (0, 1), (0, 2)}
        rows = list(st.trials(camp.id))
        assert [r.fault_json for r in rows] == [None, None, None]
        assert [r.result.failure_mode for r in rows] == [None, "jammed", None]
    assert snapshot(tmp_path) == before  # same bytes, same mtime, no -wal/-shm left
    con = sqlite3.connect(f"{db.as_uri()}?mode=ro", uri=True)
    assert con.execute("PRAGMA user_version").fetchone()[0] == 1
    assert "fault_json" not in {r[1] for r in con.execute("PRAGMA table_info(trial)")}
    con.close()


def test_a_version_1_store_opened_to_write_is_migrated(tmp_path):
    db = tmp_path / "t.db"
    make_v1_store(db, k=3)
    with TrialStore.open(db, readonly=True) as st:
        old = [(r.point, r.trial_index, r.spec, r.result, r.error) for r in st.trials(1)]
    with TrialStore.open(db) as st:
        assert st._con.execute("PRAGMA user_version").fetchone()[0] == 2
        assert st._con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == "2"
        rows = list(st.trials(1))
        assert [(r.point, r.trial_index, r.spec, r.result, r.error) for r in rows] == old
        assert all(r.fault_json is None for r in rows)
        assert st.add_trial(1, 0, 3, rows[0].spec, rows[0].result, fault_json='{"kind": "slip"}')
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert con.execute("SELECT trial_index, fault_json FROM trial ORDER BY trial_index").fetchall() == [
        (0, None), (1, None), (2, None), (3, '{"kind": "slip"}')]
    assert con.execute("PRAGMA application_id").fetchone()[0] == store_mod.APPLICATION_ID
    con.close()
    with TrialStore.open(db) as st:  # opening the migrated store again changes nothing
        assert st.count() == 4


def test_a_version_1_store_that_already_has_the_column_is_migrated_once(tmp_path):
    """A version-1 store with a fault_json column (say, a migration whose version update was reverted by
    hand) is brought to version 2 without adding the column twice."""
    db = tmp_path / "t.db"
    make_v1_store(db)
    con = sqlite3.connect(db)
    con.execute("ALTER TABLE trial ADD COLUMN fault_json TEXT")
    con.commit()
    con.close()
    TrialStore.open(db).close()
    assert check_store(db) and sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 2


def test_four_connections_migrating_one_version_1_store_at_once(tmp_path):
    db = tmp_path / "t.db"
    make_v1_store(db)
    errors: list[BaseException] = []
    gate = threading.Barrier(4)

    def open_it():
        try:
            gate.wait()
            TrialStore.open(db).close()
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=open_it) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not errors
    with TrialStore.open(db, readonly=True) as st:
        assert st.count() == 3
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 2


def test_a_campaign_started_by_version_1_resumes_after_migration(tmp_path):
    db = tmp_path / "t.db"
    cfg = make_cfg(n=12)
    make_v1_store(db, cfg, k=5)
    before = raw_rows(db)
    run = run_campaign(cfg, db, workers=1, progress=False)
    assert (run.skipped, run.ran, run.summary["n"]) == (5, 7, 12) and run.complete
    after = raw_rows(db)
    assert {k: v[:-1] for k, v in after.items() if k in before} == before  # old rows: same, fault_json NULL
    assert all(v[-1] is None for v in after.values())
    assert outcomes(db) == expected(cfg)


# -- the store being created by another process -----------------------------------------------------------

def test_defect_store_being_created_is_refused_as_foreign(tmp_path):
    """Between ``PRAGMA journal_mode = WAL`` and the commit of the tables, the new store is an SQLite file
    without our application id: a second campaign starting then was refused ("is an SQLite database but not
    an autoinsert trial store"), and so was the file forever after a creator killed in that instant. Such a
    blank file now counts as absent: it is made a store."""
    db = tmp_path / "t.db"
    creator = sqlite3.connect(db, isolation_level=None)
    creator.execute("PRAGMA journal_mode = WAL")
    assert check_store(db) is False  # header only, no WAL content
    creator.execute("BEGIN IMMEDIATE")
    creator.execute("CREATE TABLE scratch (x)")
    assert check_store(db) is False  # uncommitted tables in the WAL
    with pytest.raises(StoreError, match="no trial store at"):
        TrialStore.open(db, readonly=True)
    creator.execute("ROLLBACK")
    creator.close()  # as if killed: the blank file stays
    assert check_store(db) is False
    run = run_campaign(make_cfg(n=4), db, workers=1, progress=False)
    assert run.complete and check_store(db) is True


def test_a_blank_sqlite_file_someone_fills_meanwhile_is_still_refused(tmp_path):
    db = tmp_path / "t.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE notes (body TEXT)")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="is an SQLite database but not an autoinsert trial store"):
        check_store(db)


# -- two campaigns writing one store at once ---------------------------------------------------------------

@pytest.mark.parametrize("same", [False, True], ids=["two-configs", "same-config"])
def test_two_writers_store_every_trial_exactly_once(tmp_path, same):
    """Two ``autoinsert trials`` processes writing one (new) store at once: both exit 0, every trial of both
    campaigns stored exactly once, nothing about a locked database (every write waits for the lock: SQLite's
    busy timeout, ``BEGIN IMMEDIATE``); also the same campaign from two processes (both run the trials, the
    store keeps one of each). One starting while the other creates the store: see
    test_defect_store_being_created_is_refused_as_foreign."""
    db = tmp_path / "t.db"
    go = tmp_path / "go"
    n = 60
    seeds = (5, 5) if same else (5, 6)
    procs = [start_cli(tmp_path, trials_argv(db, n, seed=s), go) for s in seeds]
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("go.*.ready"))) < 2:  # both imported and waiting
        assert all(p.poll() is None for p in procs) and time.monotonic() < deadline
        time.sleep(0.01)
    go.touch()
    results = [finish(p) for p in procs]
    for rc, _, err in results:
        assert rc == 0, err
        assert "locked" not in err and "Traceback" not in err
    rows = raw_rows(db)
    with TrialStore.open(db, readonly=True) as st:
        camps = st.campaigns()
        assert len(camps) == len(set(seeds))
        assert sorted(st.count(c.id) for c in camps) == [n] * len(set(seeds))
    assert len(rows) == n * len(set(seeds))
    by_hash = {c.config_hash: c.id for c in camps}
    for s in set(seeds):
        cfg = cli_cfg(n, seed=s)
        assert outcomes(db, by_hash[cfg.config_hash()]) == expected(cfg)


# -- a reader while a campaign writes ---------------------------------------------------------------------

def test_a_reader_while_a_campaign_writes_sees_whole_rows_of_a_growing_set(tmp_path):
    db = tmp_path / "t.db"
    n = 150
    proc = start_cli(tmp_path, trials_argv(db, n, sleep_s=0.01))
    seen: list[dict] = []
    reports = 0
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            if check_store(db):
                with TrialStore.open(db, readonly=True) as st:
                    camps = st.campaigns()
                    if camps:
                        got = {(r.point, r.trial_index): (r.spec, r.result, r.error) for r in st.trials(camps[0].id)}
                        assert st.count(camps[0].id) >= len(got)
                        seen.append(got)
                if seen and len(seen[-1]) >= 40 and reports == 0:  # the report CLI path, once, mid-run
                    assert cli.main(["report", str(db), "-o", str(tmp_path / "rep"), "--json"]) == 0
                    reports += 1
            time.sleep(0.01)
    finally:
        rc, _, err = finish(proc)
    assert rc == 0, err
    assert reports == 1 and (tmp_path / "rep" / "index.html").exists()
    with TrialStore.open(db, readonly=True) as st:
        final = {(r.point, r.trial_index): (r.spec, r.result, r.error) for r in st.trials(1)}
    assert len(final) == n
    partial = [s for s in seen if 0 < len(s) < n]
    assert len(partial) >= 3, "the reader never saw the campaign midway; nothing was tested"
    for earlier, later in zip(seen, seen[1:]):
        assert earlier.keys() <= later.keys()
    for s in seen:
        assert all(final[k] == v for k, v in s.items())  # every row read whole, as finally stored


# -- a full disk -------------------------------------------------------------------------------------------

def test_defect_full_disk_exit_1_and_unclear_message(tmp_path, monkeypatch, capsys):
    """The store filling up mid-campaign was "cannot write trial ...: database or disk is full" with exit 1
    (a machinery failure); now one sentence naming the store, saying it is full, that the trials stored
    before are kept and that rerunning the same command resumes; exit 2, no traceback. With space again the
    same command completes the rest, no trial twice, the kept ones unchanged."""
    db = tmp_path / "t.db"
    n = 200
    argv = trials_argv(db, n, sleep_s=0.0)
    limits = limit_pages(monkeypatch, extra_pages=3)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    kept = raw_rows(db)
    assert 0 < len(kept) < n and limits
    assert lines[0].startswith(f"autoinsert: error: the store {str(db)!r} is full (database or disk is full")
    assert f"the {len(kept)} trials stored before are kept" in lines[0]
    assert "rerun the same command to resume" in lines[0]
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()

    assert cli.main(argv) == 2  # still full: nothing more, nothing lost
    assert raw_rows(db) == kept
    capsys.readouterr()

    monkeypatch.undo()  # space freed
    assert cli.main([*argv, "--json"]) == 0
    after = raw_rows(db)
    assert len(after) == n
    assert {k: after[k] for k in kept} == kept
    assert outcomes(db) == expected(cli_cfg(n, sleep_s=0.0))


def test_full_disk_in_run_campaign_is_a_store_full_error(tmp_path, monkeypatch):
    db = tmp_path / "t.db"
    cfg = make_cfg(n=150, sleep_s=0.0)
    limit_pages(monkeypatch, extra_pages=2)
    with pytest.raises(StoreFullError, match=r"is full .*stored before (are|is) kept.*rerun the same command"):
        run_campaign(cfg, db, workers=1, progress=False)
    assert isinstance(StoreFullError("x"), ValueError)
    kept = raw_rows(db)
    monkeypatch.undo()
    rest = run_campaign(cfg, db, workers=1, progress=False)
    assert rest.complete and rest.skipped == len(kept) and rest.ran == 150 - len(kept)


class _FullAt:
    """A connection whose statements matching ``needle`` fail as on a full disk (the rest pass through)."""

    def __init__(self, con: sqlite3.Connection, needle: str) -> None:
        self._con, self._needle = con, needle

    def execute(self, sql, *args):
        if self._needle in sql:
            raise sqlite3.OperationalError("database or disk is full")
        return self._con.execute(sql, *args)

    def __getattr__(self, name):
        return getattr(self._con, name)


def test_defect_full_disk_when_the_campaign_is_recorded_is_a_traceback(tmp_path, monkeypatch, capsys):
    """A full disk at ``ensure_campaign`` (or at ``--retry-errors``' delete) raised sqlite3.OperationalError
    out of the CLI, a traceback; now StoreFullError, exit 2, one sentence."""
    db = tmp_path / "t.db"
    real = TrialStore.open.__func__  # type: ignore[attr-defined]

    def open_full(cls, path, *, readonly=False, project_version=""):
        st = real(cls, path, readonly=readonly, project_version=project_version)
        if not readonly:
            st._con = _FullAt(st._con, "INSERT INTO campaign")
        return st

    monkeypatch.setattr(TrialStore, "open", classmethod(open_full))
    assert cli.main(trials_argv(db, 5)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"the store {str(db)!r} is full" in err and "so the campaign was not stored" in err
    assert "rerun the same command" in err
    monkeypatch.undo()
    assert cli.main(trials_argv(db, 5)) == 0


def test_full_disk_while_migrating_a_version_1_store_leaves_it_version_1(tmp_path, monkeypatch):
    db = tmp_path / "t.db"
    make_v1_store(db)
    real_connect = sqlite3.connect

    def connect(*a, **k):
        con = real_connect(*a, **k)
        return _FullAt(con, "ALTER TABLE") if not str(a[0]).endswith("mode=ro") else con

    monkeypatch.setattr(store_mod.sqlite3, "connect", connect)
    with pytest.raises(StoreFullError, match=r"cannot open store .* its disk is full"):
        TrialStore.open(db)
    monkeypatch.undo()
    con = sqlite3.connect(f"{db.as_uri()}?mode=ro", uri=True)
    assert con.execute("PRAGMA user_version").fetchone()[0] == 1
    con.close()
    with TrialStore.open(db) as st:
        assert st.count() == 3


# -- SIGKILL mid-run ---------------------------------------------------------------------------------------

def test_a_sigkilled_cli_campaign_resumes_with_the_rows_before_the_kill_unchanged(tmp_path):
    db = tmp_path / "t.db"
    n = 120
    argv = trials_argv(db, n, sleep_s=0.02, workers=2)
    proc = start_cli(tmp_path, argv)
    seen: dict = {}
    try:
        deadline = time.monotonic() + 60
        while len(seen) < 30:
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "campaign too slow to start"
            if check_store(db):
                try:
                    seen = raw_rows(db)
                except sqlite3.OperationalError:  # no trial table yet
                    pass
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its workers, mid-run
        proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    before = raw_rows(db)
    assert seen.items() <= before.items() and len(before) < n
    rc, _, err = finish(start_cli(tmp_path, argv))
    assert rc == 0, err
    after = raw_rows(db)
    assert len(after) == n
    assert {k: after[k] for k in before} == before  # byte-identical rows, ids and timestamps included
    assert outcomes(db) == expected(cli_cfg(n, sleep_s=0.02))


def test_full_disk_ends_the_progress_bar_line_first(tmp_path, monkeypatch):
    """On a terminal the bar is redrawn in place without a newline: the full-disk sentence printed after it
    must start a line of its own."""
    import io

    from autoinsert.trials.progress import Progress

    stream = io.StringIO()
    bar = Progress(150, stream=stream, tty=True, min_interval_s=0.0)
    limit_pages(monkeypatch, extra_pages=2)
    with pytest.raises(StoreFullError):
        run_campaign(make_cfg(n=150, sleep_s=0.0), tmp_path / "t.db", workers=1, progress=bar)
    assert "[" in stream.getvalue() and stream.getvalue().endswith("\n")
