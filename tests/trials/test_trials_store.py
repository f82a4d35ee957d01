"""The results store: resume without duplicates, no finished trial lost to SIGKILL or Ctrl-C,
faults recorded and retried, and incompatible files refused untouched."""

import hashlib
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from trials_helpers import FAULTY, expected, make_cfg, outcomes

from autoinsert.trials.campaign import run_campaign
from autoinsert.trials.executors import CampaignError
from autoinsert.trials.store import SCHEMA_VERSION, StoreError, TrialStore, check_store


def _rows(path):
    con = sqlite3.connect(path)
    try:
        return con.execute("SELECT campaign_id, point, trial_index FROM trial").fetchall()
    finally:
        con.close()


def test_the_store_is_wal_with_schema_version_and_unique_trials(tmp_path):
    run_campaign(make_cfg(n=5), tmp_path / "t.db", workers=1, progress=False)
    con = sqlite3.connect(tmp_path / "t.db")
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    with pytest.raises(sqlite3.IntegrityError):
        con.execute("INSERT INTO trial SELECT NULL, campaign_id, point, trial_index, seed, clearance_m, config_json, "
                    "dx, dy, dz, droll, dpitch, dyaw, success, failure_mode, sim_time_s, wall_time_s, peak_force_n, "
                    "force_limit_n, ticks, path_length_m, error, finished, fault_json FROM trial LIMIT 1")
    con.close()
    [camp] = TrialStore.open(tmp_path / "t.db", readonly=True).campaigns()
    assert camp.tree == "exploratory" and camp.n == 5 and camp.project_version and camp.created


def test_rerunning_resumes_and_extends_without_duplicates(tmp_path):
    db = tmp_path / "t.db"
    cfg = make_cfg(n=50, clearances_m=(0.0008, 0.0015))
    first = run_campaign(make_cfg(n=20, clearances_m=(0.0008, 0.0015)), db, workers=2, progress=False)
    assert (first.ran, first.skipped, first.summary["n"]) == (40, 0, 40)
    second = run_campaign(cfg, db, workers=2, progress=False)  # same campaign, more trials
    assert (second.ran, second.skipped, second.summary["n"]) == (60, 40, 100)
    assert second.campaign_id == first.campaign_id
    third = run_campaign(cfg, db, workers=2, progress=False)  # nothing left: no executor, nothing written
    assert (third.ran, third.skipped, third.summary["n"]) == (0, 100, 100) and third.executor == ""
    rows = _rows(db)
    assert len(rows) == len(set(rows)) == 100
    assert outcomes(db) == expected(cfg)
    assert second.summary == third.summary


def test_a_sigkilled_campaign_loses_no_finished_trial(tmp_path):
    db = tmp_path / "t.db"
    cfg = make_cfg(n=150, sleep_s=0.02)
    script = tmp_path / "campaign.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from trials_helpers import make_cfg
        from autoinsert.trials.campaign import run_campaign
        if __name__ == "__main__":
            run_campaign(make_cfg(n=150, sleep_s=0.02), {str(db)!r}, workers=2, progress=False)
    """))
    proc = subprocess.Popen([sys.executable, str(script)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen: set = set()
    try:
        deadline = time.monotonic() + 60
        while len(seen) < 40:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "campaign too slow to start"
            if db.exists():
                try:
                    seen = set(_rows(db))
                except sqlite3.OperationalError:  # schema not there yet
                    pass
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the campaign and its workers, mid-run
        proc.wait(10)
    assert proc.returncode == -signal.SIGKILL
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    after = set(_rows(db))
    assert seen <= after, "a trial stored before the kill is gone"
    assert len(after) < 150, "the campaign finished before it was killed; nothing was tested"
    resumed = run_campaign(cfg, db, workers=2, progress=False)
    assert resumed.skipped == len(after) and resumed.ran == 150 - len(after)
    rows = _rows(db)
    assert len(rows) == len(set(rows)) == 150
    assert outcomes(db) == expected(cfg)


def test_ctrl_c_stops_cleanly_with_what_is_done_saved(tmp_path):
    db = tmp_path / "t.db"
    cfg = make_cfg(n=200, sleep_s=0.01)
    count = [0]

    def interrupt_after_ten(point, index, result):
        count[0] += 1
        if count[0] == 10:
            os.kill(os.getpid(), signal.SIGINT)

    before = signal.getsignal(signal.SIGINT)  # default_int_handler, or SIG_IGN under a background shell job
    run = run_campaign(cfg, db, workers=2, progress=False, on_result=interrupt_after_ten)
    assert run.interrupted and not run.complete
    stored = len(_rows(db))
    assert 10 <= stored < 200 and run.summary["n"] == stored == run.ran
    assert signal.getsignal(signal.SIGINT) is before  # handler restored
    rest = run_campaign(cfg, db, workers=2, progress=False)
    assert rest.complete and rest.ran == 200 - stored
    assert outcomes(db) == expected(cfg)


def test_a_raising_trial_is_a_fault_and_can_be_retried(tmp_path, monkeypatch):
    db = tmp_path / "t.db"
    cfg = make_cfg(n=30, trial_fn=FAULTY)
    monkeypatch.setenv("AUTOINSERT_TEST_FAULTS", "1")
    run = run_campaign(cfg, db, workers=2, progress=False)
    n_fault = sum(1 for i in range(30) if cfg.spec(0, i).seed % 5 == 0)
    assert n_fault > 0
    assert run.complete and run.errors == n_fault and run.summary["errors"] == n_fault
    assert run.summary["failure_modes"].get("fault", 0) >= n_fault
    assert "ZeroDivisionError: scripted fault for seed" in run.first_error and "doubles.py" in run.first_error
    monkeypatch.setenv("AUTOINSERT_TEST_FAULTS", "0")  # the trial function is fixed
    again = run_campaign(cfg, db, workers=2, progress=False)
    assert again.ran == 0  # faults count as done...
    fixed = run_campaign(cfg, db, workers=2, progress=False, retry_errors=True)
    assert fixed.ran == n_fault and fixed.summary["errors"] == 0 and fixed.summary["n"] == 30  # ...unless retried
    assert len(_rows(db)) == 30


def test_a_trial_function_that_always_raises_stops_the_campaign(tmp_path):
    broken = FAULTY.replace("faulty_trial", "broken_trial")
    with pytest.raises(CampaignError, match=r"the first 5 trials all raised.*KeyError: 'plate_pose'.*--retry-errors"):
        run_campaign(make_cfg(n=200, trial_fn=broken), tmp_path / "t.db", workers=2, progress=False)
    assert len(_rows(tmp_path / "t.db")) < 20


def _snapshot(directory: Path):
    return {p.name: (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(directory.iterdir())}


def _future_store(path: Path) -> None:
    run_campaign(make_cfg(n=3), path, workers=1, progress=False)
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    con.commit()
    con.close()


def _foreign_db(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE notes (body TEXT)")
    con.execute("INSERT INTO notes VALUES ('mine')")
    con.commit()
    con.close()


@pytest.mark.parametrize(
    "make, message",
    [
        (_future_store, "was written by a newer autoinsert (store schema version 3; this autoinsert reads versions 1 to 2)"),
        (_foreign_db, "is an SQLite database but not an autoinsert trial store"),
        (lambda p: p.write_text("trial,outcome\n1,ok\n"), "is not an autoinsert trial store (not an SQLite database)"),
    ],
)
def test_an_incompatible_store_is_refused_untouched(tmp_path, make, message):
    db = tmp_path / "t.db"
    make(db)
    before = _snapshot(tmp_path)
    time.sleep(0.01)
    with pytest.raises(StoreError, match=message.replace("(", r"\(").replace(")", r"\)")):
        run_campaign(make_cfg(n=3), db, workers=1, progress=False)
    with pytest.raises(StoreError):
        TrialStore.open(db, readonly=True)
    with pytest.raises(StoreError):
        TrialStore.open(db)
    assert _snapshot(tmp_path) == before  # same bytes, same mtime, no -wal/-shm left behind
    assert isinstance(StoreError("x"), ValueError)  # so the CLI exits 2


def test_reading_a_store_changes_nothing(tmp_path):
    db = tmp_path / "t.db"
    run_campaign(make_cfg(n=4), db, workers=1, progress=False)
    before = _snapshot(tmp_path)
    assert check_store(db) is True
    run_campaign(make_cfg(n=4), db, workers=1, progress=False)  # all done: read-only look only
    with TrialStore.open(db, readonly=True) as st:
        assert st.count() == 4
        with pytest.raises(sqlite3.OperationalError):
            st._con.execute("DELETE FROM trial")
    assert _snapshot(tmp_path) == before
    assert check_store(tmp_path / "absent.db") is False and not (tmp_path / "absent.db").exists()
