"""Groot2's ``.btlog`` (BehaviorTree.CPP v4 ``FileLogger2``) from a trace, and a reader for it.

The format, as BT.CPP's ``bt_file_logger_v2`` writes it (all little-endian):

- 4 bytes: N, the length of the tree XML (int32);
- N bytes: the tree as BT.CPP v4 XML with ``_uid`` attributes (:mod:`.btcpp`);
- 8 bytes: the first timestamp, microseconds since the epoch (int64);
- then one 8-byte record per status transition, a uint64 whose low 45 bits
  are the time since the first timestamp [µs], the next 16 bits the node's
  ``_uid`` and the top 3 bits the new status (0 IDLE, 1 RUNNING, 2 SUCCESS,
  3 FAILURE, 4 SKIPPED).

Times are the trace's own (simulated) times; the first timestamp is when
the trace was recorded. py_trees' INVALID becomes IDLE. A guard is a
``ReactiveSequence`` (with the guard's status) whose ``Condition`` child
succeeds while the guard lets its child run and fails when the guard cut it.
"""

from __future__ import annotations

import datetime as _dt
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .btcpp import to_btcpp_from_nodes
from .describe import NodeInfo
from .trace import Trace

__all__ = ["IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED", "BtLog", "write_btlog", "read_btlog", "btlog_bytes",
           "summary"]

IDLE, RUNNING, SUCCESS, FAILURE, SKIPPED = 0, 1, 2, 3, 4
_CODE = {"I": IDLE, "R": RUNNING, "S": SUCCESS, "F": FAILURE}
_TS_BITS = 45
_UID_BITS = 16
_MAX_TS = (1 << _TS_BITS) - 1


@dataclass(frozen=True)
class BtLog:
    """A read ``.btlog``: the tree XML, the first timestamp [µs since the epoch], (time µs, uid, status) records."""

    xml: str
    first_timestamp_us: int
    transitions: list[tuple[int, int, int]]


def _infos(trace: Trace) -> list[NodeInfo]:
    return [NodeInfo.from_json(n) for n in trace.nodes]


def _first_timestamp_us(trace: Trace) -> int:
    created = trace.header.get("created")
    try:
        when = _dt.datetime.fromisoformat(str(created))
        if when.tzinfo is None:
            when = when.replace(tzinfo=_dt.timezone.utc)
        return int(when.timestamp() * 1_000_000)
    except (TypeError, ValueError):
        return 0


def _record(ts_us: int, uid: int, status: int) -> bytes:
    if not 0 <= uid < (1 << _UID_BITS):
        raise ValueError(f"btlog: node uid {uid} does not fit the format's 16 bits")
    ts = max(0, min(int(ts_us), _MAX_TS))
    return struct.pack("<Q", ts | (uid << _TS_BITS) | (status << (_TS_BITS + _UID_BITS)))


def btlog_bytes(trace: Trace) -> bytes:
    """The ``.btlog`` of ``trace`` (of the ticks it has: a broken trace gives the ticks before the break)."""
    infos = _infos(trace)
    tree_id = str(trace.header["tree"].get("name") or "tree")
    bt = to_btcpp_from_nodes(infos, tree_id, with_uids=True)
    xml = bt.xml.encode("utf-8")
    out = bytearray(struct.pack("<i", len(xml)))
    out += xml
    out += struct.pack("<q", _first_timestamp_us(trace))
    if not trace.ticks:
        return bytes(out)
    t0 = float(trace.ticks[0]["t"])
    guards = [i.id for i in infos if i.kind == "guard" and i.children]
    prev_status = "I" * len(infos)
    prev_cond: dict[int, int] = {g: IDLE for g in guards}
    for tick in trace.ticks:
        ts = int(round((float(tick["t"]) - t0) * 1_000_000))
        status = tick["status"]
        for i, (a, b) in enumerate(zip(prev_status, status)):
            if a != b:
                out += _record(ts, bt.uid_of[i], _CODE[b])
        for g in guards:
            gs, cs = status[g], status[infos[g].children[0]]
            if gs == "I":
                cond = IDLE
            elif gs == "F" and cs != "F":
                cond = FAILURE  # the guard's condition failed and cut its child
            else:
                cond = SUCCESS
            if cond != prev_cond[g]:
                out += _record(ts, bt.condition_uid_of[g], cond)
                prev_cond[g] = cond
        prev_status = status
    return bytes(out)


def write_btlog(trace: Trace, path: str | os.PathLike[str]) -> Path:
    """Write the ``.btlog`` of ``trace`` to ``path`` (Groot2 wants the ``.btlog`` extension)."""
    p = Path(path)
    if p.suffix != ".btlog":
        raise ValueError(f"{str(p)!r}: a Groot2 log must end in .btlog (Groot2 and BT.CPP refuse other names)")
    p.write_bytes(btlog_bytes(trace))
    return p


def read_btlog(data: bytes | str | os.PathLike[str]) -> BtLog:
    """Parse a ``.btlog`` (bytes or a path); says where it is malformed."""
    raw = data if isinstance(data, bytes) else Path(data).read_bytes()
    if len(raw) < 4:
        raise ValueError("btlog: shorter than its 4-byte header")
    (n,) = struct.unpack_from("<i", raw, 0)
    if n < 0 or 4 + n + 8 > len(raw):
        raise ValueError(f"btlog: the header says the tree XML has {n} bytes, but the file has {len(raw)} in all")
    xml = raw[4:4 + n].decode("utf-8")
    (first,) = struct.unpack_from("<q", raw, 4 + n)
    body = raw[4 + n + 8:]
    if len(body) % 8:
        raise ValueError(f"btlog: {len(body) % 8} stray bytes after the last whole transition record")
    transitions = []
    for (v,) in struct.iter_unpack("<Q", body):
        transitions.append((v & _MAX_TS, (v >> _TS_BITS) & ((1 << _UID_BITS) - 1), v >> (_TS_BITS + _UID_BITS)))
    return BtLog(xml=xml, first_timestamp_us=int(first), transitions=transitions)


def summary(log: BtLog) -> dict[str, Any]:
    return {"xml_bytes": len(log.xml.encode()), "transitions": len(log.transitions),
            "last_us": log.transitions[-1][0] if log.transitions else 0}
