"""Fuzzing trial stores: truncated or damaged SQLite files, stores written by another version (another schema
version, another layout, values this one does not write), foreign files. ``check_store``, ``TrialStore.open``
and reading every campaign and trial raise ``StoreError`` naming the store (and leave a refused file as it
was), or read rows that validate; ``report`` and ``trials`` refuse such a store with exit 2 and one line."""

from __future__ import annotations

import functools
import shutil
import sqlite3
import tempfile
from pathlib import Path
from typing import Callable

from fuzzlib import Fuzz, assert_cli_error, bounded, documented, input_file, mutated_bytes, snapshot, unchanged
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.trials.spec import AXES, TrialResult, TrialSpec
from autoinsert.trials.store import StoreError, TrialStore, check_store

PAGE = 4096
#: SQLite's shared-memory index of a store in WAL mode: reading such a store may create it (not data)
SHM = ("-shm",)


def _fill(store: TrialStore, n: int = 3) -> None:
    camp, _ = store.ensure_campaign(config_hash="c0ffee", tree="exploratory", sim="kinematic",
                                    trial_fn="autoinsert.trials.worker:run_trial", config_json="{}", seed=1, n=n,
                                    n_points=1, project_version="0.1.0")
    for i in range(n):
        spec = TrialSpec("exploratory", "kinematic", 0.001, (0.001 * i, 0.0, 0.0, 0.0, 0.0, 0.01), 100 + i, "{}")
        ok = i % 2 == 0
        result = TrialResult(ok, None if ok else "jammed", 12.5 + i, 0.8, 150.0, 2000.0, 1250 + i, 0.4)
        store.add_trial(camp.id, 0, i, spec, result, None if i < 2 else "RuntimeError: boom")


@functools.cache
def seeds() -> dict[str, bytes]:
    """A closed store of three trials (``db``), and one left open mid-write: its file and its write-ahead log."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "t.db"
        with TrialStore.open(p, project_version="0.1.0") as st:
            _fill(st)
        out = {"db": p.read_bytes()}
        q = Path(d) / "w.db"
        con_store = TrialStore.open(q, project_version="0.1.0")
        con_store._con.execute("PRAGMA wal_autocheckpoint = 0")
        _fill(con_store, 2)
        out["wal_db"], out["wal"] = q.read_bytes(), Path(str(q) + "-wal").read_bytes()
        con_store.close()
    return out


#: what another version of the program, or another program, may have left in the file
OTHER_VERSION_SQL = (
    "PRAGMA user_version = 3", "PRAGMA user_version = 1", "PRAGMA user_version = 0", "PRAGMA user_version = -1", "PRAGMA application_id = 0",
    "PRAGMA application_id = 1094800466", "DROP TABLE trial", "DROP TABLE campaign", "DROP TABLE meta",
    "ALTER TABLE trial DROP COLUMN ticks", "ALTER TABLE trial DROP COLUMN error",
    "ALTER TABLE campaign DROP COLUMN project_version", "ALTER TABLE campaign ADD COLUMN extra TEXT",
    "ALTER TABLE trial ADD COLUMN extra REAL", "ALTER TABLE trial RENAME COLUMN dx TO d_x",
    "ALTER TABLE trial RENAME TO trials", "CREATE TABLE trial2 (x)", "DELETE FROM campaign",
    "UPDATE meta SET value = '2' WHERE key = 'schema_version'", "DELETE FROM trial",
)
#: columns of the trial and campaign tables, and values this version never writes there
COLUMNS = ("seed", "clearance_m", "config_json", *("d" + a for a in AXES), "success", "failure_mode", "sim_time_s",
           "wall_time_s", "peak_force_n", "force_limit_n", "ticks", "path_length_m", "error", "point",
           "trial_index", "campaign_id")
CAMPAIGN_COLUMNS = ("tree", "sim", "trial_fn", "config_json", "seed", "n", "n_points", "project_version", "id")
ODD_VALUES = ("NULL", "'abc'", "-1", "1e308", "X'00ff'", "'NaN'", "9223372036854775807", "2", "''", "'{'",
              "'exploded'", "0.5", "'[1]'", "-9.5e-300")


@st.composite
def other_version(draw: st.DrawFn) -> tuple[bytes, bytes | None]:
    """The closed seed store after SQL another version might have run: schema changes, odd values (the tables
    first rebuilt without their NOT NULL constraints, so that NULL can go in)."""
    statements = []
    if draw(st.booleans()):
        statements += ["ALTER TABLE trial RENAME TO old_trial", "CREATE TABLE trial AS SELECT * FROM old_trial",
                       "DROP TABLE old_trial", "ALTER TABLE campaign RENAME TO old_campaign",
                       "CREATE TABLE campaign AS SELECT * FROM old_campaign", "DROP TABLE old_campaign"]
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(("schema", "trial", "trial", "campaign")))
        if kind == "schema":
            statements.append(draw(st.sampled_from(OTHER_VERSION_SQL)))
        elif kind == "trial":
            statements.append(f"UPDATE trial SET {draw(st.sampled_from(COLUMNS))} = {draw(st.sampled_from(ODD_VALUES))}"
                              f" WHERE trial_index = {draw(st.integers(0, 2))}")
        else:
            statements.append(f"UPDATE campaign SET {draw(st.sampled_from(CAMPAIGN_COLUMNS))} = "
                              f"{draw(st.sampled_from(ODD_VALUES))}")
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "t.db"
        p.write_bytes(seeds()["db"])
        con = sqlite3.connect(p, isolation_level=None)
        try:
            for sql in statements:
                try:
                    con.execute(sql)
                except sqlite3.Error:
                    pass  # a statement the layout by now refuses: the file is what the others left
            con.execute("PRAGMA journal_mode = DELETE")
        finally:
            con.close()
        return p.read_bytes(), None


@st.composite
def damaged(draw: st.DrawFn) -> tuple[bytes, bytes | None]:
    """The seed store cut at a page boundary or anywhere, or with bytes changed; sometimes with its write-ahead
    log beside it (whole, cut or damaged)."""
    if draw(st.booleans()):
        db, wal = seeds()["db"], None
    else:
        db, wal = seeds()["wal_db"], seeds()["wal"]
    op = draw(st.sampled_from(("page", "bytes", "bytes", "wal", "header")))
    if op == "page":
        db = db[:draw(st.integers(0, len(db) // PAGE)) * PAGE + draw(st.sampled_from((0, 0, 1, 100)))]
    elif op == "bytes":
        db = draw(mutated_bytes(db))
    elif op == "header":
        b = bytearray(db)
        b[draw(st.integers(0, 99))] = draw(st.integers(0, 255))
        db = bytes(b)
    elif wal is not None:
        wal = draw(mutated_bytes(wal))
    return db, wal


def stores() -> st.SearchStrategy[tuple[bytes, bytes | None]]:
    return st.one_of(
        st.tuples(st.binary(max_size=300), st.none()),
        st.tuples(st.binary(min_size=100, max_size=300).map(lambda b: b"SQLite format 3\x00" + b), st.none()),
        other_version(),
        damaged(),
    )


def _read_all(p: Path) -> None:
    """Everything a report or a resumed campaign reads of a store."""
    if not check_store(p):
        return
    with TrialStore.open(p, readonly=True) as st:
        for camp in st.campaigns():
            st.count(camp.id)
            st.done_keys(camp.id)
            assert st.campaign_by_hash(camp.config_hash) is not None
            for row in st.trials(camp.id):
                assert isinstance(row.spec, TrialSpec) and isinstance(row.result, TrialResult)


def check_store_read(case: tuple[bytes, bytes | None]) -> None:
    db, wal = case
    with input_file(db, "t.db") as p:
        if wal is not None:
            Path(str(p) + "-wal").write_bytes(wal)
        with bounded():
            before = snapshot(p.parent, SHM)
            with documented(StoreError, names=str(p)) as err:
                _read_all(p)
            after = snapshot(p.parent, SHM)
            if err or wal is None:  # a refused store is left as it was; reading a closed one writes nothing
                changed = sorted(k for k in set(after) | set(before) if after.get(k) != before.get(k))
                assert not changed, f"reading the store changed {changed}"
            # opening to write: a refused store is left untouched too
            before = after
            with documented(StoreError, names=str(p)) as err:
                TrialStore.open(p).close()
            if err:
                assert snapshot(p.parent, SHM) == before, "a refused store was changed"


def _refused(p: Path, read: Callable[[Path], None]) -> bool:
    """Whether ``read`` refuses the store (StoreError); another exception is check_store_read's finding."""
    try:
        with bounded():
            read(p)
    except StoreError:
        return True
    except Exception:
        return False
    return False


def _open_and_list(p: Path) -> None:
    """What ``trials --store`` reads of a store before it runs anything: the file, its layout, and the campaign
    of its own configuration (other campaigns' rows it never reads)."""
    if check_store(p):
        with TrialStore.open(p, readonly=True) as st:
            st.campaign_by_hash("the hash of no campaign")


def check_cli_store(case: tuple[bytes, bytes | None]) -> None:
    """``report`` on a store the reader refuses, ``trials --store`` on one it refuses before running (only:
    an accepted one would run)."""
    db, wal = case
    with input_file(db, "t.db") as p:
        if wal is not None:
            Path(str(p) + "-wal").write_bytes(wal)
        if _refused(p, _read_all):
            with unchanged(p, SHM):
                assert_cli_error(["report", str(p), "-o", str(p.parent / "report")])
            assert not (p.parent / "report").exists()
        if _refused(p, _open_and_list):
            with unchanged(p, SHM):
                assert_cli_error(["trials", "exploratory", "--n", "1", "--no-progress", "--store", str(p)])


FUZZ = [
    Fuzz("trial store (SQLite)", "check_store/TrialStore.open/read", stores, check_store_read),
    Fuzz("trial store (SQLite)", "cli report/trials --store", stores, check_cli_store),
]


@given(stores())
def test_fuzz_store_read(case):
    check_store_read(case)


@given(stores())
def test_fuzz_cli_store(case):
    check_cli_store(case)


def test_seed_stores_are_valid():
    for db, wal in ((seeds()["db"], None), (seeds()["wal_db"], seeds()["wal"])):
        with input_file(db, "t.db") as p:
            if wal is not None:
                Path(str(p) + "-wal").write_bytes(wal)
            with TrialStore.open(p, readonly=True) as st:
                assert st.count() == (3 if wal is None else 2)
    shutil.rmtree(Path(tempfile.gettempdir()) / "never-made", ignore_errors=True)


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
import pytest  # noqa: E402

from fuzzlib import assert_sentence  # noqa: E402


def _store_after(*sql: str) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "t.db"
        p.write_bytes(seeds()["db"])
        con = sqlite3.connect(p, isolation_level=None)
        for statement in sql:
            con.execute(statement)
        con.close()
        return p.read_bytes()


REBUILT = ("ALTER TABLE trial RENAME TO old", "CREATE TABLE trial AS SELECT * FROM old", "DROP TABLE old")


@pytest.mark.parametrize("sql", [
    ("DROP TABLE trial",),  # OperationalError: no such table
    ("ALTER TABLE trial DROP COLUMN ticks",),  # KeyError: 'ticks'
    ("UPDATE trial SET dyaw = 'abc' WHERE trial_index = 0",),  # ValueError from TrialSpec
    REBUILT + ("UPDATE trial SET peak_force_n = NULL",),  # ValueError from TrialResult
    ("UPDATE campaign SET tree = '-1'",),  # ValueError from TrialSpec (the campaign's tree is each trial's)
], ids=["no-trial-table", "no-ticks-column", "text-misalignment", "null-force", "bad-tree-name"])
def test_defect_store_of_another_layout_raises_store_error(sql):
    """A store whose tables or values are not this version's raised sqlite3, Key, Type or Value errors while
    a report read it; now StoreError naming the store, and the file is left as it was."""
    with input_file(_store_after(*sql), "t.db") as p, unchanged(p):
        with pytest.raises(StoreError) as exc:
            _read_all(p)
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["report", str(p), "-o", str(p.parent / "report")])


def test_defect_store_damaged_page_raises_store_error():
    """A store with a damaged page raised sqlite3.DatabaseError ('database disk image is malformed')."""
    db = bytearray(seeds()["db"])
    db[3 * PAGE:4 * PAGE] = b"\xa5" * PAGE  # page 4: the campaign table (1: schema, 2-3: meta and its index)
    with input_file(bytes(db), "t.db") as p, unchanged(p):
        with pytest.raises(StoreError) as exc:
            _read_all(p)
        assert_sentence(exc.value, names=str(p))


def test_defect_store_bad_row_leaves_file_locked():
    """A trial row that could not be read left its statement open, so the closed store stayed locked: the next
    writer waited 30 s for the lock and failed."""
    with input_file(_store_after("UPDATE trial SET dyaw = 'abc' WHERE trial_index = 1"), "t.db") as p:
        exc_info = None
        try:
            _read_all(p)
        except StoreError as exc:
            exc_info = exc  # keeps the reader's frames (and whatever they hold) alive, as a caller's handler does
        assert exc_info is not None
        with bounded(5.0, "opening the store to write after a failed read"):
            TrialStore.open(p).close()


def test_defect_store_extra_campaign_column():
    """A campaign table with a column this version does not write made ``CampaignRow(*row)`` raise TypeError;
    the store now reads the columns it knows by name."""
    with input_file(_store_after("ALTER TABLE campaign ADD COLUMN extra TEXT"), "t.db") as p, unchanged(p):
        _read_all(p)


def _schema_not_utf8() -> bytes:
    """The closed store with a byte that is not UTF-8 in the trial table's CREATE statement: SQLite's
    "malformed database schema ... near ..." then quotes it."""
    db = seeds()["db"]
    old = b"UNIQUE (campaign_id, point"
    assert db.count(old) == 1
    return db.replace(old, b"UNIQUE \xffcampaign_id, point")


@pytest.mark.parametrize("wal", [None, b"wal-header"], ids=["closed", "with-wal"])
def test_defect_store_schema_not_utf8(wal):
    """A damaged schema whose SQLite message quoted bytes that are not UTF-8 raised UnicodeDecodeError from
    the layout check (and from check_store when a write-ahead log is beside the file)."""
    with input_file(_schema_not_utf8(), "t.db") as p:
        if wal is not None:
            Path(str(p) + "-wal").write_bytes(seeds()["wal"][:32])  # a log with a header and no frames
        with unchanged(p, SHM):
            with pytest.raises(StoreError, match="malformed database schema") as exc:
                _read_all(p)
            assert_sentence(exc.value, names=str(p))
            assert_cli_error(["report", str(p), "-o", str(p.parent / "report")])


def test_defect_store_damaged_schema_leaves_file_open():
    """A schema with a column name that is not UTF-8 was refused, but the layout check's statement stayed open
    in the error's frames: while the caller held the StoreError, the store's -wal file stayed beside it."""
    db = seeds()["db"]
    i = db.index(b"path_length_m REAL")
    with input_file(db[:i] + b"path_length\xff\xff" + db[i + 13:], "t.db") as p:
        before = snapshot(p.parent, SHM)
        held = None
        try:
            _read_all(p)
        except StoreError as exc:
            held = exc  # keeps the reader's frames (and whatever they hold) alive, as a caller's handler does
        assert held is not None
        assert_sentence(held, names=str(p))
        assert snapshot(p.parent, SHM) == before
