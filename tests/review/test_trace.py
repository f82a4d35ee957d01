"""Traces: a recorded run reads back whole; a truncated or corrupt one says where it breaks, keeps what came before."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from autoinsert.review.trace import (FORMAT, Trace, TraceError, TraceRecorder, pose_mat, pose_vec, read_trace,
                                     tick_pose)

from review_helpers import cut, record_run


def test_round_trip(short_trace) -> None:
    path, recorder = short_trace
    tr = read_trace(path)
    assert tr.complete and tr.error is None
    assert tr.header["format"] == FORMAT and tr.header["tree"]["name"] == "exploratory"
    assert 300 <= len(tr.ticks) == recorder.ticks
    ks = [t["k"] for t in tr.ticks]
    assert ks == list(range(len(ks)))
    ts = tr.times()
    assert all(b > a for a, b in zip(ts, ts[1:]))
    n = len(tr.nodes)
    assert all(len(t["status"]) == n for t in tr.ticks)
    assert tr.ticks[0]["status"][0] == "R"  # the root runs
    assert set("".join(t["status"] for t in tr.ticks)) <= set("RSFI")
    # the visited nodes: the running ones are ticked; a node not ticked keeps its status
    for t in tr.ticks[1:]:
        for i, s in enumerate(t["status"]):
            if s == "R":
                assert i in t["v"]
    # blackboard values the skills read and wrote, the measured wrench, the truth
    last = tr.ticks[-1]
    for key in ("w", "wa", "f", "tp", "tr", "b", "ph", "ok", "x", "xr"):
        assert last.get(key) is not None, key
    assert any(t.get("cmd") is not None for t in tr.ticks)
    assert max(t["f"] for t in tr.ticks) > 10.0  # the corner touched the floor
    assert tr.end["outcome"]["ticks"] == recorder.ticks - 1
    assert tr.header["geometry"]["plate"]["boxes"][0]["name"] == "plate"


def test_only_changes_are_written(short_trace) -> None:
    path, _ = short_trace
    lines = [json.loads(x) for x in path.read_text().splitlines()[1:-1]]
    assert "b" in lines[0] and sum("b" in x for x in lines) < len(lines) / 10
    assert sum("s" in x for x in lines) < len(lines) / 5
    assert sum("v" in x for x in lines) < len(lines) / 5
    # the full state per tick is rebuilt by the reader
    tr = read_trace(path)
    assert all(t.get("b") is not None for t in tr.ticks)


def test_truth_is_the_simulated_plate_pose(short_trace) -> None:
    path, _ = short_trace
    tr = read_trace(path)
    X = tick_pose(tr.ticks[-1], "x", "xr")
    assert X is not None and abs(X[2, 3]) < 0.2  # near the receptacle, in its frame
    assert np.allclose(X[:3, :3] @ X[:3, :3].T, np.eye(3), atol=1e-5)


def test_pose_vector_round_trip() -> None:
    rng = np.random.default_rng(4)
    for angle in (0.0, 1e-7, 0.3, 2.0, np.pi - 1e-7, np.pi):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        v = [0.1, -0.2, 0.3, *(axis * angle)]
        T = pose_mat(v)
        assert np.allclose(pose_mat(pose_vec(T)), T, atol=1e-6)


def test_truncated_mid_line(trace_copy: Path) -> None:
    cut(trace_copy, 201, b'{"k":200,"t":2.01,"w":[1.2,')  # header + 200 ticks, then half a line
    tr = read_trace(trace_copy)
    assert tr.error is not None and len(tr.ticks) == 200
    assert tr.error.line == 202
    msg = tr.error.message
    assert "line 202" in msg and "cut short" in msg and "the 200 ticks before it" in msg
    assert "up to t = " in msg
    with pytest.raises(TraceError, match="line 202"):
        read_trace(trace_copy, strict=True)


def test_truncated_at_a_line_end(trace_copy: Path) -> None:
    cut(trace_copy, 101)
    tr = read_trace(trace_copy)
    assert len(tr.ticks) == 100 and tr.end is None
    assert "stops after line 101 without its closing line" in tr.error.message


def test_corrupt_line_in_the_middle(trace_copy: Path) -> None:
    lines = trace_copy.read_bytes().splitlines(keepends=True)
    lines[51] = b"\x00\x13garbage that is not JSON\n"
    trace_copy.write_bytes(b"".join(lines))
    tr = read_trace(trace_copy)
    assert len(tr.ticks) == 50 and tr.error.line == 52
    assert "not valid JSON" in tr.error.message


@pytest.mark.parametrize("bad, what", [
    ({"k": 999, "t": 9.0}, "follows tick"),
    ({"k": 50, "t": -1.0}, "time goes back"),
    ({"k": 50, "t": 0.5, "s": {"99": "R"}}, "unknown node"),
    ({"k": 50, "t": 0.5, "s": {"1": "X"}}, "unknown status"),
    ({"k": 50, "t": 0.5, "w": [1, 2]}, "not a list of 6 finite numbers"),
    ([1, 2, 3], "not a tick"),
])
def test_invalid_tick_is_reported(trace_copy: Path, bad, what: str) -> None:
    lines = trace_copy.read_bytes().splitlines(keepends=True)
    lines[51] = (json.dumps(bad) + "\n").encode()
    trace_copy.write_bytes(b"".join(lines))
    tr = read_trace(trace_copy)
    assert tr.error.line == 52 and what in tr.error.message and len(tr.ticks) == 50


def test_lines_after_the_end(trace_copy: Path) -> None:
    with open(trace_copy, "a") as fh:
        fh.write('{"k": 1, "t": 0}\n')
    tr = read_trace(trace_copy)
    assert "after the closing line" in tr.error.message and tr.end is not None


@pytest.mark.parametrize("content, what", [
    (b"", "empty"),
    (b"not json\n", "not valid JSON"),
    (b'{"format": "something-else", "version": 1}\n', "not an autoinsert trace"),
    (b'{"format": "autoinsert-trace", "version": 99, "tree": {"nodes": [{"id": 0, "name": "r"}]}}\n', "newer"),
])
def test_unreadable_header_raises(tmp_path: Path, content: bytes, what: str) -> None:
    p = tmp_path / "bad.jsonl"
    p.write_bytes(content)
    with pytest.raises(TraceError, match=what) as err:
        read_trace(p)
    assert err.value.line == 1 and isinstance(err.value, ValueError)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no trace file"):
        read_trace(tmp_path / "nope.jsonl")


def test_gzip_round_trip_and_cut(tmp_path: Path) -> None:
    p = tmp_path / "run.jsonl.gz"
    rec = record_run(p, seconds=1.5, truth=False)
    tr = read_trace(p)
    assert tr.complete and len(tr.ticks) == rec.ticks and tr.header["truth"] is False
    assert all(t.get("x") is None for t in tr.ticks)
    raw = p.read_bytes()
    (tmp_path / "cut.jsonl.gz").write_bytes(raw[: len(raw) // 2])
    tr = read_trace(tmp_path / "cut.jsonl.gz")
    assert tr.error is not None and 0 < len(tr.ticks) < rec.ticks
    assert f"line {len(tr.ticks) + 2}" in tr.error.message


def test_in_memory_recorder_and_save(tmp_path: Path) -> None:
    from sims.kinematic import KinematicConfig, KinematicSim

    from autoinsert.fixture import ReceptacleGeometry, seat_check
    from autoinsert.runner import run_insertion

    recg = ReceptacleGeometry()
    ksim = KinematicSim(KinematicConfig(receptacle=recg, seed=0))
    rec = TraceRecorder(None, tree="direct")
    rec.bind_truth(ksim.plate_pose_in_receptacle)
    out = run_insertion("direct", ksim, recg, lambda: seat_check(ksim.plate_pose_in_receptacle(), recg),
                        max_time_s=0.5, observers=rec.observers)
    rec.finish(out)
    saved = rec.save(tmp_path / "mem.jsonl")
    tr = read_trace(saved)
    assert tr.complete and tr.header["tree"]["name"] == "direct" and tr.ticks[-1].get("x") is not None
    with pytest.raises(RuntimeError):
        rec(None, None, 0)


def test_a_failing_run_leaves_an_end_line_with_the_error(tmp_path: Path) -> None:
    p = tmp_path / "err.jsonl"
    with pytest.raises(ZeroDivisionError):
        with TraceRecorder(p, tree="x"):
            raise ZeroDivisionError("division by zero")
    tr = read_trace(p)
    assert tr.complete and "ZeroDivisionError" in tr.end["error"] and not tr.ticks
    assert isinstance(tr, Trace)
