"""Groot2's .btlog: written from a trace and parsed back (header XML, timestamps, uids, statuses)."""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from review_helpers import cut

from autoinsert.review.btlog import FAILURE, IDLE, RUNNING, SUCCESS, btlog_bytes, read_btlog, write_btlog
from autoinsert.review.trace import read_trace


def test_written_and_parsed_back(short_trace, tmp_path: Path) -> None:
    tr = read_trace(short_trace[0])
    out = write_btlog(tr, tmp_path / "run.btlog")
    log = read_btlog(out)
    root = ET.fromstring(log.xml)
    assert root.get("BTCPP_format") == "4" and root.find("TreeNodesModel") is not None
    uids = {int(e.get("_uid")): e for e in root.iter() if e.get("_uid")}
    assert sorted(uids) == list(range(1, len(uids) + 1))
    assert log.transitions, "no transition"
    times = [t for t, _, _ in log.transitions]
    assert times == sorted(times) and times[0] == 0
    assert times[-1] <= int((tr.ticks[-1]["t"] - tr.ticks[0]["t"]) * 1e6) + 1
    for _, uid, status in log.transitions:
        assert uid in uids and status in (IDLE, RUNNING, SUCCESS, FAILURE)
    first = [(u, s) for t, u, s in log.transitions if t == 0]
    assert (1, RUNNING) in first  # the root starts running
    # the guards' conditions pass while the placement runs
    conds = [u for u, e in uids.items() if e.tag == "ForceBelow"]
    assert conds and (conds[0], SUCCESS) in first
    # the first skill's transitions match the trace's
    skill = next(n for n in tr.nodes if n["kind"] == "skill")
    uid = next(u for u, e in uids.items() if e.get("name") == skill["name"])
    changes = [t for t in tr.ticks if str(skill["id"]) in t["s"]]
    assert len([1 for _, u, _ in log.transitions if u == uid]) == len(changes)


def test_record_bit_layout() -> None:
    from autoinsert.review.btlog import _record

    (v,) = struct.unpack("<Q", _record(123456, 7, FAILURE))
    assert v & ((1 << 45) - 1) == 123456 and (v >> 45) & 0xFFFF == 7 and v >> 61 == FAILURE


def test_broken_trace_exports_what_came_before(trace_copy: Path, tmp_path: Path) -> None:
    cut(trace_copy, 120, b'{"k":119,"t"')
    tr = read_trace(trace_copy)
    assert tr.error is not None
    log = read_btlog(btlog_bytes(tr))
    assert log.transitions and max(t for t, _, _ in log.transitions) <= (tr.ticks[-1]["t"] - tr.ticks[0]["t"]) * 1e6


def test_btlog_name_and_malformed_input(short_trace, tmp_path: Path) -> None:
    tr = read_trace(short_trace[0])
    with pytest.raises(ValueError, match="must end in .btlog"):
        write_btlog(tr, tmp_path / "run.log")
    data = btlog_bytes(tr)
    with pytest.raises(ValueError, match="stray bytes"):
        read_btlog(data + b"\x01\x02")
    with pytest.raises(ValueError, match="header says"):
        read_btlog(data[:100])
