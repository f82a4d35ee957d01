"""The campaign results store: one SQLite file (stdlib ``sqlite3``, WAL mode).

Tables:

- ``meta``: key/value (``schema_version``, ``created_by``);
- ``campaign``: one row per campaign: tree, simulator, trial function, the
  configuration as canonical JSON and its hash (the campaign's identity), the
  campaign seed, the trial count asked for, the project version, created;
- ``trial``: one row per finished trial: sweep point and index
  (``UNIQUE(campaign_id, point, trial_index)``: a resumed campaign can never
  store a trial twice), the spec (seed, clearance, tree parameters,
  misalignment) and the result (outcome, failure mode, sim and wall time, peak
  force and its limit, ticks, path length, and the error text of a trial
  whose function raised), and ``fault_json``: the fault injected into the
  trial as JSON, NULL when none was (added in schema version 2; the last
  column).

Each finished trial is committed on its own, so a process killed at any
instant (even ``SIGKILL``) loses no trial it had stored. ``PRAGMA
user_version`` holds the schema version and ``PRAGMA application_id`` marks
the file as ours; :func:`check_store` reads both without writing anything
(from the file header when no write-ahead log is present), so an incompatible
or foreign file is refused untouched.

Schema versions: 2 is this one; a version-1 store (no ``fault_json``) is
still read, as it is, when opened read-only (every ``fault_json`` is None,
nothing is written), and opened to write it is migrated in one transaction
(``ALTER TABLE trial ADD COLUMN fault_json TEXT``, then ``user_version`` 2).

Concurrency: several processes may write one store at once (two campaigns,
or the same campaign twice) while others read it. Every write is a single
autocommit statement or a ``BEGIN IMMEDIATE`` transaction, so a writer waits
for the write lock (SQLite's busy handler, up to ``BUSY_TIMEOUT_S``) instead
of failing with "database is locked"; readers never wait for writers (WAL)
and see whole, committed trials only. A store being created by another
process (an SQLite file with no tables yet) counts as absent, not foreign.

A full disk (SQLite's "database or disk is full", ENOSPC) is
:class:`StoreFullError`, a :class:`StoreError` whose one sentence names the
store, says the trials stored before are kept and that rerunning the same
command resumes; the trial being written is not stored (its statement is
rolled back), so nothing is half-written.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from .spec import AXES, TrialResult, TrialSpec

__all__ = [
    "APPLICATION_ID",
    "SCHEMA_VERSION",
    "CampaignRow",
    "StoreError",
    "StoreFullError",
    "TrialRow",
    "TrialStore",
    "check_store",
]

#: Version of the tables below; a store with another one (older than ``OLDEST_SCHEMA_VERSION``, or newer) is refused.
SCHEMA_VERSION = 2
#: The oldest version still read (as it is, read-only) and migrated (opened to write).
OLDEST_SCHEMA_VERSION = 1
#: Seconds a writer (or a reader during a checkpoint) waits for the lock before "database is locked".
BUSY_TIMEOUT_S = 30.0
#: ``PRAGMA application_id`` of an autoinsert trial store ("AITR").
APPLICATION_ID = 0x41495452
_MAGIC = b"SQLite format 3\x00"

_SCHEMA = f"""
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
    fault_json    TEXT,
    UNIQUE (campaign_id, point, trial_index)
);
"""


class StoreError(ValueError):
    """The store cannot be used (incompatible version, not a store, unreadable); the file is left as it was."""


class StoreFullError(StoreError):
    """The store's disk is full (or SQLite's size limit reached): what was stored before is kept."""


def _is_full(exc: sqlite3.Error) -> bool:
    """Whether ``exc`` is SQLite's SQLITE_FULL (a write that met ENOSPC, or ``max_page_count``)."""
    return getattr(exc, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL or "database or disk is full" in str(exc)


def _full_message(p: Path, what: str, kept: int | None) -> str:
    if kept is None:
        kept_s = "the trials stored before are kept"
    elif kept == 0:
        kept_s = "no trial had been stored yet"
    else:
        kept_s = f"the {kept} trial{'s' if kept != 1 else ''} stored before {'are' if kept != 1 else 'is'} kept"
    return (f"the store {str(p)!r} is full (database or disk is full: no space left on its disk), so {what} was "
            f"not stored; {kept_s}; free some space, then rerun the same command to resume (stored trials are "
            "skipped)")


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def check_store(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an existing compatible store (``False``: absent or empty, a new one may be made).

    Raises :class:`StoreError` for a file that is not an autoinsert trial
    store or has a schema version this one neither reads nor migrates.
    Writes nothing, creates nothing. An SQLite file with no tables, no
    application id and no version (another process is creating the store, or
    was killed while it did) is empty.
    """
    return _store_version(Path(path)) is not None


def _store_version(p: Path) -> int | None:
    """:func:`check_store`, returning the schema version of a compatible store (``None``: absent or empty)."""
    if not p.exists():
        return None
    if p.is_dir():
        raise StoreError(f"store {str(p)!r} is a directory, not a trial store file")
    try:
        with open(p, "rb") as fh:
            header = fh.read(100)
    except OSError as exc:
        raise StoreError(f"cannot read store {str(p)!r}: {exc.strerror or exc}") from None
    if not header:
        return None
    if len(header) < 100 or not header.startswith(_MAGIC):
        raise StoreError(f"{str(p)!r} is not an autoinsert trial store (not an SQLite database); "
                         "choose another --store")
    wal = Path(str(p) + "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        # Unclean shutdown or open elsewhere: the header may be stale; ask SQLite (read-only).
        try:
            con = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True)
            try:
                version = con.execute("PRAGMA user_version").fetchone()[0]
                app_id = con.execute("PRAGMA application_id").fetchone()[0]
                blank = con.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0
            finally:
                con.close()
        except sqlite3.Error as exc:
            raise StoreError(f"cannot read store {str(p)!r}: {exc}") from None
        except UnicodeDecodeError:  # SQLite's message quotes a damaged schema's bytes, which are not UTF-8
            raise StoreError(f"cannot read store {str(p)!r}: malformed database schema (text that is not "
                             "UTF-8)") from None
    else:
        version, app_id = struct.unpack(">I", header[60:64])[0], struct.unpack(">i", header[68:72])[0]
        # a freshly made file (one page, no schema ever written: the schema cookie is 0)
        page = struct.unpack(">H", header[16:18])[0]
        page = 65536 if page == 1 else page
        blank = struct.unpack(">I", header[40:44])[0] == 0 and p.stat().st_size == page
    if app_id == 0 and version == 0 and blank:
        return None
    if app_id != APPLICATION_ID:
        raise StoreError(f"{str(p)!r} is an SQLite database but not an autoinsert trial store; "
                         "choose another --store")
    if not OLDEST_SCHEMA_VERSION <= version <= SCHEMA_VERSION:
        newer = "a newer" if version > SCHEMA_VERSION else "an older"
        raise StoreError(f"store {str(p)!r} was written by {newer} autoinsert (store schema version {version}; "
                         f"this autoinsert reads versions {OLDEST_SCHEMA_VERSION} to {SCHEMA_VERSION}); use a new "
                         "--store, or the autoinsert version that wrote it")
    return version


@dataclass(frozen=True)
class CampaignRow:
    """A campaign as stored."""

    id: int
    config_hash: str
    tree: str
    sim: str
    trial_fn: str
    config_json: str
    seed: int
    n: int
    n_points: int
    project_version: str
    created: str


@dataclass(frozen=True)
class TrialRow:
    """A finished trial as stored: where it sits in its campaign, its spec, its result."""

    campaign_id: int
    point: int
    trial_index: int
    spec: TrialSpec
    result: TrialResult
    error: str | None
    #: the fault injected into the trial (JSON), ``None`` when none was or the store predates schema version 2
    fault_json: str | None = None


_CAMPAIGN_COLUMNS = ("id", "config_hash", "tree", "sim", "trial_fn", "config_json", "seed", "n", "n_points",
                     "project_version", "created")
_TRIAL_NAMES = ("id", "campaign_id", "point", "trial_index", "seed", "clearance_m", "config_json",
                *("d" + a for a in AXES), "success", "failure_mode", "sim_time_s", "wall_time_s", "peak_force_n",
                "force_limit_n", "ticks", "path_length_m", "error", "finished")
#: the columns each schema version has (more are allowed: a store whose tables have more still reads)
_LAYOUTS = {1: {"meta": ("key", "value"), "campaign": _CAMPAIGN_COLUMNS, "trial": _TRIAL_NAMES},
            2: {"meta": ("key", "value"), "campaign": _CAMPAIGN_COLUMNS, "trial": (*_TRIAL_NAMES, "fault_json")}}
#: what makes a store of version ``v`` one of version ``v + 1`` (run in one transaction; a column already
#: there is not added again)
_MIGRATIONS = {1: (("trial", "fault_json", "ALTER TABLE trial ADD COLUMN fault_json TEXT"),)}


def _table_columns(con: sqlite3.Connection, table: str) -> tuple[set[str], str | None]:
    """The column names of ``table`` (none: no such table), and what made them unreadable (``None``: nothing).

    A damaged schema is an ``sqlite3.Error``, or a ``UnicodeDecodeError`` when SQLite's message quotes bytes
    that are not UTF-8; either way the statement is closed here and no exception (whose frames would keep it
    open, and the file locked) leaves this function."""
    cur: sqlite3.Cursor | None = None
    try:
        cur = con.execute(f"PRAGMA table_info({table})")
        return {row[1] for row in cur}, None
    except sqlite3.Error as exc:
        return set(), str(exc)
    except UnicodeDecodeError:
        return set(), "malformed database schema (text that is not UTF-8)"
    finally:
        if cur is not None:
            cur.close()


def _check_layout(con: sqlite3.Connection, p: Path, version: int = SCHEMA_VERSION) -> None:
    """Refuse (:class:`StoreError`) a store whose tables are not those of its schema ``version``: a table or a
    column missing. Reads only."""
    for table, columns in _LAYOUTS[version].items():
        have, problem = _table_columns(con, table)
        if problem is not None:
            problem = " ".join(problem.split())
            raise StoreError(f"cannot read store {str(p)!r}: {problem[:300]}{'...' if len(problem) > 300 else ''}")
        missing = [c for c in columns if c not in have]
        if missing:
            what = f"no {table} table" if not have else f"no column {missing[0]} in its {table} table"
            raise StoreError(f"store {str(p)!r} has {what}: it was not written by this autoinsert version (store "
                             f"schema version {version}); use a new --store, or the version that wrote it")


def _migrate(con: sqlite3.Connection, p: Path) -> None:
    """Bring the store to :data:`SCHEMA_VERSION` in one ``BEGIN IMMEDIATE`` transaction (another process may
    have done it meanwhile: the version is read again inside it). Nothing changes if it fails."""
    con.execute("BEGIN IMMEDIATE")
    try:
        version = con.execute("PRAGMA user_version").fetchone()[0]
        while version < SCHEMA_VERSION:
            for table, column, sql in _MIGRATIONS[version]:
                if column not in {row[1] for row in con.execute(f"PRAGMA table_info({table})")}:
                    con.execute(sql)
            version += 1
            con.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(version),))
            con.execute(f"PRAGMA user_version = {version}")
        con.execute("COMMIT")
    except BaseException:
        with contextlib.suppress(sqlite3.Error):
            con.execute("ROLLBACK")
        raise


class TrialStore:
    """An open store. Use :meth:`open` (checks compatibility first); close it (or use ``with``)."""

    def __init__(self, con: sqlite3.Connection, path: Path, readonly: bool) -> None:
        self._con = con
        self.path = path
        self.readonly = readonly

    # -- opening ---------------------------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | os.PathLike[str], *, readonly: bool = False, project_version: str = "") -> TrialStore:
        """Open (or, unless ``readonly``, create) the store at ``path``.

        A missing store with ``readonly`` raises :class:`StoreError`; so does an
        incompatible one, which is left untouched.
        """
        p = Path(path)
        version = _store_version(p)
        exists = version is not None
        if readonly:
            if not exists:
                raise StoreError(f"no trial store at {str(p)!r} (run `autoinsert trials ... --store {p}` first)")
            # Read-write connection that only reads (closing it tidies the -wal/-shm files away);
            # a file we may not write is opened read-only instead.
            mode = "rw" if os.access(p, os.W_OK) and os.access(p.parent, os.W_OK) else "ro"
            try:
                con = sqlite3.connect(f"{p.resolve().as_uri()}?mode={mode}", uri=True, timeout=BUSY_TIMEOUT_S,
                                      isolation_level=None)
                con.execute("PRAGMA query_only = ON")
                _check_layout(con, p, version)  # type: ignore[arg-type]
            except (sqlite3.Error, StoreError) as exc:
                with contextlib.suppress(UnboundLocalError, sqlite3.Error):
                    con.close()
                if isinstance(exc, StoreError):
                    raise
                raise StoreError(f"cannot open store {str(p)!r}: {exc}") from None
            return cls(con, p, True)
        if not p.parent.exists():
            raise StoreError(f"cannot create store {str(p)!r}: directory {str(p.parent)!r} does not exist")
        try:
            con = sqlite3.connect(p, timeout=BUSY_TIMEOUT_S, isolation_level=None)
            if exists:
                try:
                    _check_layout(con, p, version)  # type: ignore[arg-type]  # before anything is written:
                except StoreError:                  # a refused store stays as it was
                    con.close()
                    raise
            con.execute("PRAGMA journal_mode = WAL")
            con.execute("PRAGMA synchronous = NORMAL")  # WAL + NORMAL: durable against a killed process
            con.execute("PRAGMA foreign_keys = ON")
            if not exists:
                con.execute("BEGIN IMMEDIATE")
                # Another process may have created it meanwhile.
                if con.execute("PRAGMA application_id").fetchone()[0] != APPLICATION_ID:
                    if con.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:  # made a foreign one
                        con.execute("ROLLBACK")
                        con.close()
                        raise StoreError(f"{str(p)!r} is an SQLite database but not an autoinsert trial store; "
                                         "choose another --store")
                    for stmt in _SCHEMA.split(";"):
                        if stmt.strip():
                            con.execute(stmt)
                    con.execute("INSERT INTO meta VALUES ('schema_version', ?), ('created_by', ?)",
                                (str(SCHEMA_VERSION), f"autoinsert {project_version}".strip()))
                    con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                con.execute("COMMIT")
            elif version < SCHEMA_VERSION:  # type: ignore[operator]
                _migrate(con, p)
        except sqlite3.Error as exc:
            with contextlib.suppress(UnboundLocalError, sqlite3.Error):
                con.close()
            if _is_full(exc):
                raise StoreFullError(f"cannot open store {str(p)!r}: its disk is full (database or disk is full); "
                                     "free some space, then rerun the same command (nothing stored is lost)") from None
            raise StoreError(f"cannot open store {str(p)!r}: {exc}") from None
        return cls(con, p, False)

    def close(self) -> None:
        """Close the connection (checkpoints the write-ahead log)."""
        self._con.close()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- campaigns -------------------------------------------------------------------------------------------
    def _fetch(self, sql: str, args: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        """The rows of a query; a damaged file is a :class:`StoreError`."""
        try:
            return self._con.execute(sql, args).fetchall()
        except sqlite3.Error as exc:
            raise StoreError(f"cannot read store {str(self.path)!r}: {exc}") from None

    def _campaign_rows(self, where: str = "", args: tuple[Any, ...] = ()) -> list[CampaignRow]:
        # the columns by name: a store whose campaign table has more than these still reads
        rows = self._fetch(f"SELECT {', '.join(_CAMPAIGN_COLUMNS)} FROM campaign {where} ORDER BY id", args)
        return [CampaignRow(*row) for row in rows]

    def campaign_by_hash(self, config_hash: str) -> CampaignRow | None:
        """The campaign with this configuration hash, if stored."""
        rows = self._campaign_rows("WHERE config_hash = ?", (config_hash,))
        return rows[0] if rows else None

    def campaigns(self) -> list[CampaignRow]:
        """All campaigns, oldest first."""
        return self._campaign_rows()

    def campaign(self, campaign_id: int) -> CampaignRow:
        """The campaign with this id."""
        rows = self._campaign_rows("WHERE id = ?", (campaign_id,))
        if not rows:
            raise StoreError(f"store {str(self.path)!r} has no campaign {campaign_id}")
        return rows[0]

    def ensure_campaign(self, *, config_hash: str, tree: str, sim: str, trial_fn: str, config_json: str, seed: int,
                        n: int, n_points: int, project_version: str) -> tuple[CampaignRow, bool]:
        """The stored campaign of this configuration (``n`` raised to at least ``n``), or a new one; and whether new."""
        try:
            self._con.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as exc:
            raise self._write_error(exc, "the campaign") from None
        try:
            old = self.campaign_by_hash(config_hash)
            if old is None:
                self._con.execute(
                    "INSERT INTO campaign (config_hash, tree, sim, trial_fn, config_json, seed, n, n_points, "
                    "project_version, created) VALUES (?,?,?,?,?,?,?,?,?,?)",
                    (config_hash, tree, sim, trial_fn, config_json, seed, n, n_points, project_version, _now()))
            elif n > old.n:
                self._con.execute("UPDATE campaign SET n = ? WHERE id = ?", (n, old.id))
            self._con.execute("COMMIT")
        except BaseException as exc:
            with contextlib.suppress(sqlite3.Error):
                self._con.execute("ROLLBACK")
            if isinstance(exc, sqlite3.Error):
                raise self._write_error(exc, "the campaign") from None
            raise
        row = self.campaign_by_hash(config_hash)
        assert row is not None
        return row, old is None

    def _write_error(self, exc: sqlite3.Error, what: str, campaign_id: int | None = None) -> StoreError:
        """The :class:`StoreError` of a failed write: :class:`StoreFullError` for a full disk."""
        if _is_full(exc):
            kept = None
            with contextlib.suppress(sqlite3.Error, StoreError):  # reading needs no space
                kept = self.count(campaign_id)
            return StoreFullError(_full_message(self.path, what, kept))
        return StoreError(f"cannot write {what} to the store {str(self.path)!r}: {exc}")

    # -- trials ----------------------------------------------------------------------------------------------
    def done_keys(self, campaign_id: int) -> set[tuple[int, int]]:
        """``(point, trial_index)`` of the campaign's stored trials."""
        return {(p, i) for p, i in self._fetch("SELECT point, trial_index FROM trial WHERE campaign_id = ?",
                                               (campaign_id,))}

    _TRIAL_COLUMNS = ("campaign_id, point, trial_index, seed, clearance_m, config_json, "
                      + ", ".join("d" + a for a in AXES)
                      + ", success, failure_mode, sim_time_s, wall_time_s, peak_force_n, force_limit_n, ticks, "
                        "path_length_m, error, finished, fault_json")

    def add_trial(self, campaign_id: int, point: int, index: int, spec: TrialSpec, result: TrialResult,
                  error: str | None = None, *, fault_json: str | None = None) -> bool:
        """Store one finished trial and commit; ``False`` if that trial was already stored (nothing changes).

        ``fault_json``: the fault injected into the trial (JSON text, stored as it is), ``None`` for none. A full
        disk raises :class:`StoreFullError` (the trial is not stored, the others are kept); other SQLite
        errors (a lock held past ``BUSY_TIMEOUT_S``, an I/O error) propagate as ``sqlite3.Error``.
        """
        try:
            cur = self._con.execute(
                f"INSERT OR IGNORE INTO trial ({self._TRIAL_COLUMNS}) "
                f"VALUES ({', '.join(['?'] * len(self._TRIAL_COLUMNS.split(',')))})",
                (campaign_id, point, index, spec.seed, spec.clearance_m, spec.config_json, *spec.misalign,
                 int(bool(result.success)), result.failure_mode, float(result.sim_time_s),
                 float(result.wall_time_s), float(result.peak_force_n), float(result.force_limit_n),
                 int(result.ticks), float(result.path_length_m), error, _now(), fault_json))
        except sqlite3.Error as exc:
            if _is_full(exc):
                raise self._write_error(exc, f"trial {index} (point {point})", campaign_id) from None
            raise
        return cur.rowcount == 1

    def delete_errored(self, campaign_id: int) -> int:
        """Remove the campaign's trials whose trial function raised (to run them again); how many."""
        try:
            cur = self._con.execute("DELETE FROM trial WHERE campaign_id = ? AND error IS NOT NULL", (campaign_id,))
        except sqlite3.Error as exc:
            raise self._write_error(exc, "the removal of the errored trials", campaign_id) from None
        return cur.rowcount

    def count(self, campaign_id: int | None = None) -> int:
        """Number of stored trials (of one campaign, or all)."""
        if campaign_id is None:
            return self._fetch("SELECT COUNT(*) FROM trial")[0][0]
        return self._fetch("SELECT COUNT(*) FROM trial WHERE campaign_id = ?", (campaign_id,))[0][0]

    def trials(self, campaign_id: int, *, max_index: int | None = None) -> Iterator[TrialRow]:
        """The campaign's stored trials ordered by point and index (``trial_index < max_index`` if given)."""
        camp = self.campaign(campaign_id)
        q = "SELECT * FROM trial WHERE campaign_id = ?"
        args: list[Any] = [campaign_id]
        if max_index is not None:
            q += " AND trial_index < ?"
            args.append(max_index)
        q += " ORDER BY point, trial_index"
        cur: sqlite3.Cursor | None = None
        try:
            cur = self._con.execute(q, args)
            names = [d[0] for d in cur.description]
            for raw in cur:
                r = dict(zip(names, raw))
                try:
                    spec = TrialSpec(tree=camp.tree, sim=camp.sim, clearance_m=r["clearance_m"],
                                     misalign=tuple(r["d" + a] for a in AXES),  # type: ignore[arg-type]
                                     seed=r["seed"], config_json=r["config_json"])
                    result = TrialResult(success=bool(r["success"]), failure_mode=r["failure_mode"],
                                         sim_time_s=r["sim_time_s"], wall_time_s=r["wall_time_s"],
                                         peak_force_n=r["peak_force_n"], force_limit_n=r["force_limit_n"],
                                         ticks=r["ticks"], path_length_m=r["path_length_m"])
                    fault = r.get("fault_json")
                    if fault is not None and not isinstance(fault, str):
                        raise ValueError(f"fault_json: expected JSON text or NULL, got {type(fault).__name__}")
                except (ValueError, TypeError) as exc:
                    which = f"campaign {campaign_id} trial {r.get('trial_index')!r:.20}"
                    raise StoreError(f"store {str(self.path)!r}: {which} cannot be read ({exc}); use the autoinsert "
                                     "version that wrote it") from None
                yield TrialRow(campaign_id, r["point"], r["trial_index"], spec, result, r["error"], fault)
        except sqlite3.Error as exc:
            raise StoreError(f"cannot read store {str(self.path)!r}: {exc}") from None
        finally:  # a statement left open keeps the file locked, even after the store is closed
            if cur is not None:
                cur.close()
