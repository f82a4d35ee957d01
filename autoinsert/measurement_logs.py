"""Pose and wrench measurement logs (docs/measurement_logs.md): reading, validation, writing.

A pose log holds resolver angles, the payload name and the theodolite-measured
tool position; a wrench log holds resolver angles, the payload and the zeroed
wrist wrench. Both are a contract shared by the GEC calibration and the
discrepancy workflow. Every problem is a :class:`LogError` whose message says
which column, row or value is wrong.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .robot.model import NominalModel

__all__ = [
    "LogError",
    "PoseLog",
    "WrenchLog",
    "POSE_COLUMNS",
    "TARGET_COLUMNS",
    "TARGET_OFFSETS_M",
    "WRENCH_COLUMNS",
    "read_csv",
    "read_pose_log",
    "read_wrench_log",
    "write_pose_log",
    "write_wrench_log",
    "log_kind",
    "LOG_SOURCES",
]

Q_COLUMNS = ("q1", "q2", "q3", "q4", "q5", "q6")
POSE_COLUMNS = Q_COLUMNS + ("payload", "x", "y", "z")
#: optional pose-log columns: theodolite targets 2 and 3 beside the tool point (target 1), which give orientation
TARGET_COLUMNS = ("x2", "y2", "z2", "x3", "y3", "z3")
#: where targets 2 and 3 sit in the tool frame [m] (docs/measurement_logs.md): 200 mm along tool x and along tool y
TARGET_OFFSETS_M = ((0.2, 0.0, 0.0), (0.0, 0.2, 0.0))
WRENCH_COLUMNS = Q_COLUMNS + ("payload", "fx", "fy", "fz", "tx", "ty", "tz")


class LogError(ValueError):
    """A measurement log is malformed; the message names the column, row or value."""


def shown(text: str, limit: int = 40) -> str:
    """A cell or column name of a log as an error message quotes it: ``repr``, cut short (a cell may hold
    anything, a line end or a megabyte)."""
    r = repr(text)
    return r if len(r) <= limit else r[:limit] + "..."


def column_names(names: Iterable[str]) -> str:
    """Column names for a message, comma-separated; a name that is not plain printable text is quoted."""
    return ", ".join(n if n.isprintable() and len(n) <= 40 else shown(n) for n in names)


@dataclass(frozen=True)
class PoseLog:
    """``q_rad`` (N,6) resolver angles, ``payloads`` (N) names, ``xyz_m`` (N,3) measured tool positions.

    ``targets_m`` (N,2,3), when the theodolites also sighted targets 2 and 3
    (at :data:`TARGET_OFFSETS_M` in the tool frame): their measured positions,
    which make the tool's orientation observable. None: a position-only log.

    ``source`` (the optional ``source`` column, one value for the whole log):
    where the measurements were taken, ``testbed`` (the simulated theodolite),
    ``emulator`` or ``hardware`` (``autoinsert hw theodolite`` through a VME
    link); None for a log that does not say (a calibration fitted to it is
    ``measured``, see :mod:`autoinsert.provenance`). ``detail``: the file it
    was read from.
    """

    q_rad: np.ndarray
    payloads: tuple[str, ...]
    xyz_m: np.ndarray
    split: tuple[str, ...] | None = None  # the optional ``set`` column: "fit" / "holdout"
    targets_m: np.ndarray | None = None
    source: str | None = None
    detail: str = ""

    def __len__(self) -> int:
        return len(self.payloads)

    def subset(self, idx: np.ndarray) -> "PoseLog":
        idx = np.asarray(idx)
        split = tuple(self.split[i] for i in idx) if self.split else None
        targets = None if self.targets_m is None else self.targets_m[idx]
        return PoseLog(self.q_rad[idx], tuple(self.payloads[i] for i in idx), self.xyz_m[idx], split, targets,
                       self.source, self.detail)


@dataclass(frozen=True)
class WrenchLog:
    """``q_rad`` (N,6), ``payloads`` (N), ``wrench`` (N,6) [fx fy fz tx ty tz] in the wrist-sensor frame."""

    q_rad: np.ndarray
    payloads: tuple[str, ...]
    wrench: np.ndarray
    split: tuple[str, ...] | None = None

    def __len__(self) -> int:
        return len(self.payloads)

    def subset(self, idx: np.ndarray) -> "WrenchLog":
        idx = np.asarray(idx)
        split = tuple(self.split[i] for i in idx) if self.split else None
        return WrenchLog(self.q_rad[idx], tuple(self.payloads[i] for i in idx), self.wrench[idx], split)


def read_csv(path: str | Path) -> tuple[list[str], list[list[str]]]:
    """The header (stripped) and the non-blank rows of a CSV log; ``LogError`` for an unreadable or empty file."""
    p = Path(path)
    try:
        with p.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = [r for r in reader if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise LogError(f"cannot read log {str(p)!r}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise LogError(f"{p}: not a CSV text file ({exc})") from None
    if header is None:
        raise LogError(f"{p}: the log is empty (no header line)")
    return [h.strip() for h in header], rows


def log_kind(header: Sequence[str]) -> str | None:
    """``"pose"``, ``"wrench"`` or None, from which measurement columns the header has."""
    cols = set(header)
    if {"x", "y", "z"} <= cols:
        return "pose"
    if {"fx", "fy", "fz", "tx", "ty", "tz"} <= cols:
        return "wrench"
    return None


def _parse(path: str | Path, required: Sequence[str], value_cols: Sequence[str], model: NominalModel,
           kind: str, min_rows: int) -> tuple[np.ndarray, tuple[str, ...], np.ndarray, tuple[str, ...] | None]:
    header, rows = read_csv(path)
    if kind == "pose":
        some = [c for c in TARGET_COLUMNS if c in header]
        if some and len(some) < len(TARGET_COLUMNS):
            missing = [c for c in TARGET_COLUMNS if c not in header]
            raise LogError(f"{path}: target columns {', '.join(some)} without {', '.join(missing)} "
                           f"(targets 2 and 3 need all of {', '.join(TARGET_COLUMNS)})")
        if some:
            value_cols = tuple(value_cols) + TARGET_COLUMNS
    found = log_kind(header)
    if found is not None and found != kind:
        raise LogError(f"{path}: this is a {found} log (columns {column_names(header)}), not a {kind} log")
    missing = [c for c in required if c not in header]
    if missing:
        raise LogError(f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                       f"(a {kind} log needs {', '.join(required)})")
    if len(rows) < min_rows:
        raise LogError(f"{path}: {len(rows)} rows; at least {min_rows} are needed")
    col = {h: i for i, h in enumerate(header)}
    q = np.empty((len(rows), 6))
    vals = np.empty((len(rows), len(value_cols)))
    payloads = []
    split = [] if "set" in col else None
    for n, row in enumerate(rows, start=2):
        if len(row) < len(header):
            raise LogError(f"{path}: line {n} has {len(row)} fields, the header has {len(header)}")
        for j, name in enumerate(Q_COLUMNS):
            q[n - 2, j] = _number(path, n, name, row[col[name]])
        for j, name in enumerate(value_cols):
            vals[n - 2, j] = _number(path, n, name, row[col[name]])
        name = row[col["payload"]].strip()
        if name not in model.payloads:
            raise LogError(f"{path}: line {n}: unknown payload {shown(name)}; known payloads: {', '.join(sorted(model.payloads))}")
        payloads.append(name)
        if split is not None:
            s = row[col["set"]].strip()
            if s not in ("fit", "holdout"):
                raise LogError(f"{path}: line {n}: column set must be 'fit' or 'holdout', got {shown(s)}")
            split.append(s)
    return q, tuple(payloads), vals, tuple(split) if split is not None else None


def _number(path: str | Path, line: int, name: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise LogError(f"{path}: line {line}: column {name} is not a number ({shown(text)})") from None
    if not math.isfinite(v):
        raise LogError(f"{path}: line {line}: column {name} is {shown(text.strip())[1:-1]} (NaN or infinite)")
    return v


def read_pose_log(path: str | Path, model: NominalModel, *, min_rows: int = 1) -> PoseLog:
    """Read and validate a pose log; extra columns are ignored except ``set``."""
    q, payloads, vals, split = _parse(path, POSE_COLUMNS, ("x", "y", "z"), model, "pose", min_rows)
    targets = vals[:, 3:].reshape(-1, 2, 3) if vals.shape[1] > 3 else None
    return PoseLog(q, payloads, vals[:, :3].copy(), split, targets, _source(path), str(path))


#: values of the pose log's optional ``source`` column
LOG_SOURCES = ("testbed", "emulator", "hardware")


def _source(path: str | Path) -> str | None:
    """The log's ``source`` column: one of :data:`LOG_SOURCES`, the same on every row (None without the column)."""
    header, rows = read_csv(path)
    if "source" not in header:
        return None
    i = header.index("source")
    found = {row[i].strip() for row in rows if len(row) > i}
    bad = sorted(found - set(LOG_SOURCES))
    if bad:
        raise LogError(f"{path}: column source must be one of {', '.join(LOG_SOURCES)}, got {shown(bad[0])}")
    if len(found) > 1:
        raise LogError(f"{path}: column source must be the same on every row, got {', '.join(sorted(found))}")
    return found.pop() if found else None


def read_wrench_log(path: str | Path, model: NominalModel, *, min_rows: int = 1) -> WrenchLog:
    """Read and validate a wrench log; extra columns are ignored except ``set``."""
    q, payloads, w, split = _parse(path, WRENCH_COLUMNS, ("fx", "fy", "fz", "tx", "ty", "tz"), model, "wrench", min_rows)
    return WrenchLog(q, payloads, w, split)


def _write(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> None:
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([f"{v:.10g}" if isinstance(v, float) else v for v in r])


def write_pose_log(path: str | Path, log: PoseLog) -> None:
    targets = log.targets_m
    header = (list(POSE_COLUMNS) + (list(TARGET_COLUMNS) if targets is not None else []) + (["set"] if log.split else [])
              + (["source"] if log.source else []))
    rows = (
        [*map(float, log.q_rad[i]), log.payloads[i], *map(float, log.xyz_m[i])]
        + ([*map(float, targets[i].ravel())] if targets is not None else [])
        + ([log.split[i]] if log.split else [])
        + ([log.source] if log.source else [])
        for i in range(len(log))
    )
    _write(path, header, rows)


def write_wrench_log(path: str | Path, log: WrenchLog) -> None:
    header = list(WRENCH_COLUMNS) + (["set"] if log.split else [])
    rows = (
        [*map(float, log.q_rad[i]), log.payloads[i], *map(float, log.wrench[i])] + ([log.split[i]] if log.split else [])
        for i in range(len(log))
    )
    _write(path, header, rows)
