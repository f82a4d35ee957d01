"""Fuzzing traces (JSON Lines, plain and gzipped) and Groot2 logs: ``read_trace`` gives a trace (whole, or broken
with ``error`` naming the line) or raises ``TraceError`` naming the file; ``read_btlog`` raises ValueError; the
``trace check / export / view`` commands exit 0 or 1 (broken further on) or refuse with exit 2 and one line."""

from __future__ import annotations

import functools
import gzip
import json
from pathlib import Path

from fuzzlib import WEIRD_JSON, Fuzz, assert_cli_error, bounded, documented, dump_json, input_file, mutated_bytes, \
    mutated_text, mutated_tree, unchanged
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.review.btlog import btlog_bytes, read_btlog
from autoinsert.review.trace import Trace, TraceError, read_trace

DATA = Path(__file__).resolve().parents[1] / "data" / "btcpp-4.10"


@functools.cache
def seed_trace() -> str:
    """A real trace: the exploratory tree's first 0.3 s on the kinematic simulator, with the truth (34 lines)."""
    from autoinsert.fixture import ReceptacleGeometry, seat_check
    from autoinsert.review.trace import TraceRecorder
    from autoinsert.runner import run_insertion
    from autoinsert.skills.context import backend_params
    from sims.kinematic import KinematicConfig, KinematicSim

    rec = ReceptacleGeometry(misalign=(0.003, -0.002, 0.0, 0.0, 0.0, 0.004))
    ksim = KinematicSim(KinematicConfig(receptacle=rec, seed=3))
    recorder = TraceRecorder(None, tree="exploratory", truth=ksim.plate_pose_in_receptacle, meta={"seed": 3})
    with recorder:
        recorder.outcome = run_insertion("exploratory", ksim, rec,
                                         lambda: seat_check(ksim.plate_pose_in_receptacle(), rec),
                                         backend_params("kinematic"), max_time_s=0.3, observers=(recorder,))
    return recorder.text()


@st.composite
def mutated_lines(draw: st.DrawFn, text: str) -> bytes:
    """One line of a trace (often the header or the first tick) with its JSON mutated."""
    lines = text.splitlines(keepends=True)
    k = draw(st.sampled_from((0, 1, len(lines) - 1)) | st.integers(0, len(lines) - 1))
    try:
        doc = json.loads(lines[k])
    except (ValueError, RecursionError):  # an earlier mutation made the line something else: that is the case
        return text.encode()
    lines[k] = dump_json(draw(mutated_tree(doc))).decode() + "\n"
    return "".join(lines).encode()


def plain_traces() -> st.SearchStrategy[bytes]:
    seed = st.just(0).map(lambda _: seed_trace())
    return st.one_of(
        st.binary(max_size=200),
        st.sampled_from(WEIRD_JSON),
        seed.flatmap(mutated_lines),
        seed.flatmap(mutated_lines).flatmap(lambda b: mutated_lines(b.decode())),
        seed.flatmap(mutated_text),
        seed.map(str.encode).flatmap(mutated_bytes),
    )


def gz_traces() -> st.SearchStrategy[bytes]:
    """Compressed traces: mutated ones compressed, and the compressed bytes mutated (cut, flipped)."""
    return st.one_of(
        plain_traces().map(lambda b: gzip.compress(b, mtime=0)),
        st.just(0).map(lambda _: gzip.compress(seed_trace().encode(), mtime=0)).flatmap(mutated_bytes),
        plain_traces().map(lambda b: gzip.compress(b, mtime=0)).flatmap(mutated_bytes),
    )


def _check_read(data: bytes, name: str) -> None:
    with input_file(data, name) as p, unchanged(p), bounded():
        with documented(TraceError, names=str(p)) as err:
            trace = read_trace(p)
        if not err:
            assert isinstance(trace, Trace)
            if trace.error is not None:
                assert isinstance(trace.error, TraceError) and str(p) in trace.error.message
            # what the commands make of a read trace: a Groot2 log of it, read back
            with documented(ValueError):
                read_btlog(btlog_bytes(trace))


def check_read_trace(data: bytes) -> None:
    _check_read(data, "run.jsonl")


def check_read_trace_gz(data: bytes) -> None:
    _check_read(data, "run.jsonl.gz")


def _check_cli(data: bytes, name: str) -> None:
    with input_file(data, name) as p, unchanged(p):
        out = p.parent / "out"
        out.mkdir()
        assert_cli_error(["trace", "check", str(p), "--json"], allowed=(0, 1))
        assert_cli_error(["trace", "export", str(p), "-o", str(out / "run.btlog")], allowed=(0, 1))
        assert_cli_error(["trace", "export", str(p), "--format", "btcpp-xml", "-o", str(out / "run.xml")],
                         allowed=(0, 1))
        assert_cli_error(["trace", "view", str(p), "-o", str(out / "run.html")], allowed=(0, 1))


def check_cli_trace(data: bytes) -> None:
    _check_cli(data, "run.jsonl")


def check_cli_trace_gz(data: bytes) -> None:
    _check_cli(data, "run.jsonl.gz")


# -- Groot2 logs ----------------------------------------------------------------------------------------------
@functools.cache
def btlog_seeds() -> tuple[bytes, ...]:
    from autoinsert.review.trace import read_trace as _read

    with input_file(seed_trace().encode(), "run.jsonl") as p:
        ours = btlog_bytes(_read(p))
    return ours, (DATA / "direct.btlog").read_bytes()[:3000], (DATA / "exploratory.btlog").read_bytes()[:3000]


def btlogs() -> st.SearchStrategy[bytes]:
    seeds = st.sampled_from((0, 1, 2)).map(lambda i: btlog_seeds()[i])
    return st.one_of(st.binary(max_size=300), seeds.flatmap(mutated_bytes),
                     st.binary(max_size=40).map(lambda b: b"BTCPP4-FileLogger2\x01" + b))


def check_btlog(data: bytes) -> None:
    with bounded():
        with documented(ValueError) as err:
            log = read_btlog(data)
        if not err:
            assert all(0 <= t and 0 <= uid <= 0xFFFF for t, uid, _ in log.transitions)
    with input_file(data, "run.btlog") as p, unchanged(p):
        assert_cli_error(["trace", "check", str(p), "--json"], allowed=(0,))


FUZZ = [
    Fuzz("trace JSONL", "read_trace", plain_traces, check_read_trace),
    Fuzz("trace JSONL", "cli trace check/export/view", plain_traces, check_cli_trace),
    Fuzz("trace JSONL.gz", "read_trace", gz_traces, check_read_trace_gz),
    Fuzz("trace JSONL.gz", "cli trace check/export/view", gz_traces, check_cli_trace_gz),
    Fuzz("Groot2 .btlog", "read_btlog, cli trace check", btlogs, check_btlog),
]


@given(plain_traces())
def test_fuzz_read_trace(data):
    check_read_trace(data)


@given(plain_traces())
def test_fuzz_cli_trace(data):
    check_cli_trace(data)


@given(gz_traces())
def test_fuzz_read_trace_gz(data):
    check_read_trace_gz(data)


@given(gz_traces())
def test_fuzz_cli_trace_gz(data):
    check_cli_trace_gz(data)


@given(btlogs())
def test_fuzz_btlog(data):
    check_btlog(data)


def test_seed_trace_is_whole():
    with input_file(seed_trace().encode(), "run.jsonl") as p:
        assert read_trace(p).complete
    assert all(read_btlog(b).transitions for b in btlog_seeds()[:1])


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
import pytest  # noqa: E402

from fuzzlib import assert_sentence  # noqa: E402


def _seed_lines() -> list[dict]:
    return [json.loads(line) for line in seed_trace().splitlines()]


def _write(lines: list) -> bytes:
    return "".join((line if isinstance(line, str) else json.dumps(line)) + "\n" for line in lines).encode()


def test_defect_trace_gz_corrupt_deflate_stream():
    """A compressed trace whose deflate data is damaged raised zlib.error out of read_trace."""
    gz = bytearray(gzip.compress(seed_trace().encode(), mtime=0))
    gz[20] ^= 0xFF  # early in the deflate stream: "invalid bit length repeat"
    with input_file(bytes(gz), "run.jsonl.gz") as p:
        try:
            trace = read_trace(p)
        except TraceError as exc:
            assert_sentence(exc, names=str(p))
        else:
            assert trace.error is not None and str(p) in trace.error.message


@pytest.mark.parametrize("status", [["R"], {"a": 1}], ids=["list", "object"])
def test_defect_trace_status_not_a_string(status):
    """A node status that is a list or an object raised TypeError (unhashable) from the tick check."""
    lines = _seed_lines()
    lines[1]["s"]["0"] = status
    with input_file(_write(lines), "run.jsonl") as p:
        trace = read_trace(p)
        assert trace.error is not None and "unknown status" in trace.error.message


def test_defect_trace_line_nested_too_deeply():
    """A line of JSON nested past the parser's depth raised RecursionError."""
    lines = _seed_lines()
    lines[2] = "[" * 100000 + "]" * 100000
    with input_file(_write(lines), "run.jsonl") as p:
        trace = read_trace(p)
        assert trace.error is not None and "nested too deeply" in trace.error.message


def test_defect_trace_node_reads_not_strings():
    """A header node whose blackboard keys hold a null passed the reader, then the Groot2 export raised
    TypeError; the reader now checks every field of the tree nodes."""
    lines = _seed_lines()
    node = next(n for n in lines[0]["tree"]["nodes"] if n.get("reads"))
    node["reads"][0] = None
    with input_file(_write(lines), "run.jsonl") as p:
        with pytest.raises(TraceError, match="reads are not a list of blackboard keys"):
            read_trace(p)
        assert_cli_error(["trace", "export", str(p), "-o", str(p.parent / "run.btlog")])


def test_defect_trace_huge_rotation_vector():
    """A rotation vector too large to square made ``trace view`` print a numpy overflow warning and fail with
    'math domain error'; the reader now refuses the tick."""
    lines = _seed_lines()
    lines[3]["tr"] = [0.0, -5.9e165, 0.0]
    with input_file(_write(lines), "run.jsonl") as p:
        trace = read_trace(p)
        assert trace.error is not None and "tr is not a list of 3 finite numbers" in trace.error.message
        code, _, err = assert_cli_error(["trace", "view", str(p), "-o", str(p.parent / "run.html")], allowed=(1,))
        assert code == 1 and "RuntimeWarning" not in err


@pytest.mark.parametrize("edit", [
    lambda nodes: nodes[4]["params"].pop("duration_s"),  # a timeout without its duration: KeyError
    lambda nodes: nodes[3].update(children=[]),  # a guard without its child: IndexError
], ids=["timeout-without-duration", "guard-without-child"])
def test_defect_trace_node_kind_without_what_it_needs(edit):
    """A header node lacking what its kind needs passed the reader, then ``trace export`` (Groot2 log or BT.CPP
    XML) raised KeyError or IndexError; now ValueError naming the trace, exit 2."""
    lines = _seed_lines()
    edit(lines[0]["tree"]["nodes"])
    with input_file(_write(lines), "run.jsonl") as p:
        with pytest.raises(ValueError) as exc:
            btlog_bytes(read_trace(p))
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["trace", "export", str(p), "-o", str(p.parent / "run.btlog")])
        if "duration" in exc.value.args[0]:
            assert_cli_error(["trace", "export", str(p), "--format", "btcpp-xml", "-o", str(p.parent / "run.xml")])


@pytest.mark.parametrize("duration", [float("inf"), 1e308, -1.0, "2"], ids=["inf", "1e308", "negative", "text"])
def test_defect_trace_timeout_duration_not_finite(duration):
    """A timeout node whose duration_s was Infinity (or 1e308, infinite in milliseconds) passed the reader, then
    the Groot2 and BT.CPP XML exports raised OverflowError converting it to msec; the reader now refuses it."""
    lines = _seed_lines()
    node = next(n for n in lines[0]["tree"]["nodes"] if n.get("kind") == "timeout")
    node["params"]["duration_s"] = duration
    with input_file(_write(lines), "run.jsonl") as p:
        with pytest.raises(TraceError, match="duration_s is not a finite number") as exc:
            read_trace(p)
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["trace", "export", str(p), "-o", str(p.parent / "run.btlog")])
        assert_cli_error(["trace", "export", str(p), "--format", "btcpp-xml", "-o", str(p.parent / "run.xml")])


@pytest.mark.parametrize("edit", [
    lambda g: g["plate"]["boxes"].__setitem__(1, 1.5),  # b["xyz"] of a float: TypeError
    lambda g: g["plate"]["boxes"][0].pop("size"),  # KeyError: "autoinsert: error: 'size'"
    lambda g: g["plate"]["boxes"][0].update(xyz=[1e308, 0.0, 0.0]),  # the replay's arithmetic could overflow
    lambda g: g["plate"].update(tool_origin_in_plate="x"),  # ValueError: could not convert string to float
    lambda g: g.pop("plate"),  # KeyError: "autoinsert: error: 'plate'"
], ids=["box-a-number", "box-without-size", "box-at-1e308", "tool-origin-text", "no-plate"])
def test_defect_trace_geometry_malformed(edit):
    """A header whose drawing geometry had a plate box that was a number passed the reader, then ``trace view``
    raised TypeError finding the line of action (a box without its size, a plate without boxes: KeyError, an
    error line of one word); the reader now checks the geometry the replay reads, and says which file."""
    lines = _seed_lines()
    edit(lines[0]["geometry"])
    with input_file(_write(lines), "run.jsonl") as p:
        with pytest.raises(TraceError, match="the header's geometry") as exc:
            read_trace(p)
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["trace", "view", str(p), "-o", str(p.parent / "run.html")])


def test_defect_trace_huge_averaged_wrench():
    """An averaged wrench of 1e308 N made ``trace view`` print a numpy overflow warning (squaring the force) on
    stderr; the reader now refuses the tick."""
    lines = _seed_lines()
    lines[1]["wa"] = [1e308, 0.0, 0.0, 0.0, 0.0, 0.0]
    with input_file(_write(lines), "run.jsonl") as p:
        trace = read_trace(p)
        assert trace.error is not None and "wa is not a wrench of at most" in trace.error.message
        code, _, err = assert_cli_error(["trace", "view", str(p), "-o", str(p.parent / "run.html")], allowed=(1,))
        assert code == 1 and "RuntimeWarning" not in err


def test_defect_trace_status_key_of_5000_digits():
    """A status for node '000...0' (5000 digits) raised ValueError (Python's limit on int conversion) out of
    read_trace; it is now a status for an unknown node."""
    lines = _seed_lines()
    lines[1]["s"]["0" * 5000] = "R"
    with input_file(_write(lines), "run.jsonl") as p:
        trace = read_trace(p)
        assert trace.error is not None and "status for unknown node" in trace.error.message
        assert len(trace.error.message) < 400


@pytest.mark.parametrize("key", ["format", "version"])
def test_defect_trace_error_quotes_huge_header_value(key):
    """A header whose format or version was a text of 5000 characters was quoted whole: a TraceError (and a
    ``trace check`` error line) of 5000 characters."""
    lines = _seed_lines()
    lines[0][key] = "v" * 5000
    with input_file(_write(lines), "run.jsonl") as p:
        with pytest.raises(TraceError) as exc:
            read_trace(p)
        assert_sentence(exc.value, names=str(p))
        assert len(str(exc.value)) < 400
        assert_cli_error(["trace", "check", str(p), "--json"])
