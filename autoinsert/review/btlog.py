"""Groot2's ``.btlog`` (BehaviorTree.CPP v4 ``FileLogger2``) from a trace, and a reader for it.

The layout BT.CPP's ``bt_file_logger_v2.cpp`` has written since 4.3.0 (all
little-endian; tests/data/btcpp-4.10 holds logs BT.CPP 4.10.0 wrote):

- 18 bytes ``BTCPP4-FileLogger2``, 1 byte protocol version (1);
- 4 bytes: N, the length of the tree XML (int32);
- N bytes: the tree as ``WriteTreeToXML(tree, add_metadata=true,
  add_builtin_models=true)`` writes it: every node with its ``_uid``, the
  TreeNodesModel with BT.CPP's built-in nodes beside the custom ones
  (:mod:`.btcpp`);
- 8 bytes: the first timestamp, microseconds since the epoch (int64);
- then one 9-byte record per status change: 6 bytes time since the first
  timestamp [µs], 2 bytes the node's ``_uid``, 1 byte the new status
  (0 IDLE, 1 RUNNING, 2 SUCCESS, 3 FAILURE, 4 SKIPPED).

BT.CPP's semantics are kept in the records: a node that completes first
resets its children to IDLE (a decorator its child, a control node all of
them), the root is reset after it completes, a completed node ticked again
is reset before it runs, and a halt resets children before their parent.
Times are the trace's own (simulated) times; the first timestamp is when the
trace was recorded. py_trees' INVALID is IDLE. A guard is a
``ReactiveSequence`` (with the guard's status) whose ``Condition`` child
succeeds while the guard lets its child run and fails when the guard cut it.

:func:`read_btlog` also reads the layout of BT.CPP 4.0-4.2 (no header,
8-byte records packing 45 bits of time, 16 of uid and 3 of status) and says
which one it found.
"""

from __future__ import annotations

import datetime as _dt
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from .btcpp import BtcppTree, to_btcpp_from_nodes
from .describe import NodeInfo
from .trace import Trace

__all__ = ["IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED", "BtLog", "write_btlog", "read_btlog", "btlog_bytes",
           "summary", "MAGIC", "LAYOUT_V2", "LAYOUT_LEGACY"]

IDLE, RUNNING, SUCCESS, FAILURE, SKIPPED = 0, 1, 2, 3, 4
MAGIC = b"BTCPP4-FileLogger2"
PROTOCOL = 1
LAYOUT_V2 = "FileLogger2 protocol 1 (BT.CPP 4.3 and later)"
LAYOUT_LEGACY = "FileLogger2 before 4.3 (BT.CPP 4.0-4.2: no header, 8-byte records)"
_CODE = {"I": IDLE, "R": RUNNING, "S": SUCCESS, "F": FAILURE}
_MAX_TS = (1 << 48) - 1
_OLD_TS_BITS, _OLD_UID_BITS = 45, 16


@dataclass(frozen=True)
class BtLog:
    """A read ``.btlog``: the tree XML, the first timestamp [µs since the epoch], (time µs, uid, status) records,
    and which layout the file has."""

    xml: str
    first_timestamp_us: int
    transitions: list[tuple[int, int, int]]
    layout: str = LAYOUT_V2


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
    if not 0 <= uid < (1 << 16):
        raise ValueError(f"btlog: node uid {uid} does not fit the format's 16 bits")
    return max(0, min(int(ts_us), _MAX_TS)).to_bytes(6, "little") + struct.pack("<HB", uid, status)


class _Transitions:
    """BT.CPP's status records for a trace's ticks: the BT.CPP tree (guards with their Condition child) walked
    each tick, its statuses compared with what was last logged."""

    def __init__(self, infos: list[NodeInfo], bt: BtcppTree) -> None:
        self.infos = infos
        self.uid: dict[tuple[str, int], int] = {("node", i): u for i, u in bt.uid_of.items()}
        self.uid.update({("cond", g): u for g, u in bt.condition_uid_of.items()})
        self.logged = {u: IDLE for u in self.uid.values()}
        self.prev: dict[tuple[str, int], int] = {}
        self.status: str = ""

    def children(self, key: tuple[str, int]) -> list[tuple[str, int]]:
        kind, i = key
        if kind == "cond":
            return []
        info = self.infos[i]
        guard = [("cond", i)] if ("cond", i) in self.uid else []
        return guard + [("node", c) for c in info.children]

    def status_of(self, key: tuple[str, int]) -> int:
        kind, i = key
        if kind == "node":
            return _CODE[self.status[i]]
        guard, child = self.status[i], self.status[self.infos[i].children[0]]
        if guard == "I":
            return IDLE
        return FAILURE if guard == "F" and child != "F" else SUCCESS  # failed without its child: the condition cut it

    def tick(self, status: str, final: bool) -> Iterator[tuple[int, int]]:
        """The (uid, status) records of one tick, in BT.CPP's order."""
        self.status = status
        yield from self._visit(("node", 0))
        root = self.uid[("node", 0)]
        if final and self.logged[root] in (SUCCESS, FAILURE):  # the tree resets its root once it is done
            yield from self._set(root, IDLE)

    def _set(self, uid: int, status: int) -> Iterator[tuple[int, int]]:
        if self.logged[uid] != status:
            self.logged[uid] = status
            yield uid, status

    def _visit(self, key: tuple[str, int]) -> Iterator[tuple[int, int]]:
        """Records for a change of ``key``'s status since the last tick (a node BT.CPP reset and py_trees left
        as it was is not logged again)."""
        uid, new = self.uid[key], self.status_of(key)
        changed = new != self.prev.get(key, IDLE)
        self.prev[key] = new
        kids = self.children(key)
        if changed and new != IDLE and self.logged[uid] in (SUCCESS, FAILURE):
            yield from self._reset(kids)  # ticked again after completing: BT.CPP resets it first
            yield from self._set(uid, IDLE)
        if changed and new == RUNNING:
            yield from self._set(uid, RUNNING)
        for k in kids:
            yield from self._visit(k)
        if changed and new in (SUCCESS, FAILURE):
            yield from self._reset(kids)
            yield from self._set(uid, new)
        elif changed and new == IDLE:
            yield from self._set(uid, IDLE)

    def _reset(self, kids: list[tuple[str, int]]) -> Iterator[tuple[int, int]]:
        for k in kids:
            yield from self._set(self.uid[k], IDLE)


def btlog_bytes(trace: Trace) -> bytes:
    """The ``.btlog`` of ``trace`` (of the ticks it has: a broken trace gives the ticks before the break).

    A trace whose tree the BT.CPP mapping cannot follow (a node without what its kind needs: a guard without
    its child, a timeout without its duration) raises ValueError naming the trace."""
    try:
        return _btlog_bytes(trace)
    except (KeyError, IndexError, TypeError) as exc:
        raise ValueError(f"{trace.path}: the trace's tree cannot be written as a Groot2 log (a node lacks what "
                         f"its kind needs: {type(exc).__name__} {exc})") from None


def _btlog_bytes(trace: Trace) -> bytes:
    infos = [NodeInfo.from_json(n) for n in trace.nodes]
    tree_id = str(trace.header["tree"].get("name") or "tree")
    bt = to_btcpp_from_nodes(infos, tree_id, with_uids=True, builtin_models=True)
    xml = bt.xml.encode("utf-8")
    out = bytearray(MAGIC + bytes([PROTOCOL]) + struct.pack("<i", len(xml)))
    out += xml
    out += struct.pack("<q", _first_timestamp_us(trace))
    if not trace.ticks:
        return bytes(out)
    t0 = float(trace.ticks[0]["t"])
    walk = _Transitions(infos, bt)
    last = len(trace.ticks) - 1
    for n, tick in enumerate(trace.ticks):
        ts = int(round((float(tick["t"]) - t0) * 1_000_000))
        for uid, status in walk.tick(tick["status"], final=n == last):
            out += _record(ts, uid, status)
    return bytes(out)


def write_btlog(trace: Trace, path: str | os.PathLike[str]) -> Path:
    """Write the ``.btlog`` of ``trace`` to ``path`` (Groot2 wants the ``.btlog`` extension)."""
    p = Path(path)
    if p.suffix != ".btlog":
        raise ValueError(f"{str(p)!r}: a Groot2 log must end in .btlog (Groot2 and BT.CPP refuse other names)")
    p.write_bytes(btlog_bytes(trace))
    return p


def _xml_and_first(raw: bytes, start: int) -> tuple[str, int, int]:
    """The XML, the first timestamp and where the records begin, for a log whose length field is at ``start``."""
    if len(raw) < start + 4:
        raise ValueError(f"btlog: {len(raw)} bytes, shorter than its header")
    (n,) = struct.unpack_from("<i", raw, start)
    if n < 0 or start + 4 + n + 8 > len(raw):
        raise ValueError(f"btlog: the header says the tree XML has {n} bytes, but the file has {len(raw)} in all")
    try:
        xml = raw[start + 4:start + 4 + n].decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("btlog: the tree XML is not UTF-8 text") from None
    (first,) = struct.unpack_from("<q", raw, start + 4 + n)
    return xml, int(first), start + 4 + n + 8


def read_btlog(data: bytes | str | os.PathLike[str]) -> BtLog:
    """Parse a ``.btlog`` (bytes or a path) of either layout; says which it is, and where it is malformed."""
    raw = data if isinstance(data, bytes) else Path(data).read_bytes()
    if raw.startswith(MAGIC):
        if len(raw) <= len(MAGIC) or raw[len(MAGIC)] != PROTOCOL:
            got = raw[len(MAGIC)] if len(raw) > len(MAGIC) else "none"
            raise ValueError(f"btlog: FileLogger2 protocol {got}; this reader knows protocol {PROTOCOL}")
        xml, first, body_at = _xml_and_first(raw, len(MAGIC) + 1)
        body = raw[body_at:]
        if len(body) % 9:
            raise ValueError(f"btlog: {len(body) % 9} stray bytes after the last whole 9-byte transition record")
        transitions = [(int.from_bytes(body[i:i + 6], "little"), *struct.unpack_from("<HB", body, i + 6))
                       for i in range(0, len(body), 9)]
        return BtLog(xml=xml, first_timestamp_us=first, transitions=transitions, layout=LAYOUT_V2)
    xml, first, body_at = _xml_and_first(raw, 0)
    body = raw[body_at:]
    if len(body) % 8:
        raise ValueError(f"btlog: {len(body) % 8} stray bytes after the last whole 8-byte transition record "
                         f"(no {MAGIC.decode()} header: read as the pre-4.3 layout)")
    mask = (1 << _OLD_TS_BITS) - 1
    transitions = [(v & mask, (v >> _OLD_TS_BITS) & 0xFFFF, v >> (_OLD_TS_BITS + _OLD_UID_BITS))
                   for (v,) in struct.iter_unpack("<Q", body)]
    return BtLog(xml=xml, first_timestamp_us=first, transitions=transitions, layout=LAYOUT_LEGACY)


def summary(log: BtLog) -> dict[str, Any]:
    return {"layout": log.layout, "xml_bytes": len(log.xml.encode()), "transitions": len(log.transitions),
            "last_us": log.transitions[-1][0] if log.transitions else 0}
