"""Fuzzing the measurement logs (pose and wrench CSV): ``read_pose_log`` / ``read_wrench_log`` raise ``LogError``
naming the file, or read finite arrays; ``calibrate gec`` and ``discrepancy`` refuse a bad log with exit 2."""

from __future__ import annotations

import functools

import numpy as np
from fuzzlib import Fuzz, assert_cli_error, bounded, documented, input_file, mutated_bytes, mutated_csv, \
    mutated_text, unchanged
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.measurement_logs import LogError, PoseLog, WrenchLog, read_pose_log, read_wrench_log, \
    write_pose_log, write_wrench_log
from autoinsert.robot.model import default_model

KIND = "measurement-log CSV"


@functools.cache
def seeds() -> dict[str, str]:
    """Valid logs of five rows: a pose log with targets, set and source columns, a plain one, a wrench log."""
    import tempfile
    from pathlib import Path

    model = default_model()
    rng = np.random.default_rng(0)
    lo, hi = np.array(model.lower_rad), np.array(model.upper_rad)
    q = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(5, 6))
    payloads = ("plate", "empty", "heavy", "plate", "empty")
    xyz = rng.normal(size=(5, 3))
    targets = rng.normal(size=(5, 2, 3))
    split = ("fit", "fit", "holdout", "fit", "holdout")
    out = {}
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "log.csv"
        write_pose_log(p, PoseLog(q, payloads, xyz, split, targets, "testbed"))
        out["pose_full"] = p.read_text()
        write_pose_log(p, PoseLog(q, payloads, xyz))
        out["pose"] = p.read_text()
        write_wrench_log(p, WrenchLog(q, payloads, rng.normal(size=(5, 6)) * 50, split))
        out["wrench"] = p.read_text()
    return out


def log_bytes(kinds: tuple[str, ...]) -> st.SearchStrategy[bytes]:
    seeds_ = st.sampled_from(kinds).map(lambda k: seeds()[k])
    return st.one_of(
        st.binary(max_size=400),
        st.text(max_size=200).map(str.encode),
        seeds_.flatmap(mutated_csv),
        seeds_.flatmap(mutated_csv).flatmap(mutated_bytes),
        seeds_.flatmap(mutated_text),
        seeds_.map(str.encode).flatmap(mutated_bytes),
    )


def _check(data: bytes, reader, ncols: int) -> None:
    model = default_model()
    with input_file(data, "log.csv") as p, unchanged(p), bounded():
        with documented(LogError, names=str(p)) as err:
            log = reader(p, model)
        if not err:
            values = log.xyz_m if ncols == 3 else log.wrench
            assert np.all(np.isfinite(log.q_rad)) and np.all(np.isfinite(values))
            assert values.shape == (len(log), ncols) and all(name in model.payloads for name in log.payloads)


def check_pose_log(data: bytes) -> None:
    _check(data, read_pose_log, 3)


def check_wrench_log(data: bytes) -> None:
    _check(data, read_wrench_log, 6)


def check_cli_calibrate_gec(data: bytes) -> None:
    """``calibrate gec LOG``: five rows are too few for any order, so every case is refused, and no output."""
    with input_file(data, "log.csv") as p, unchanged(p):
        out = p.parent / "gec.json"
        assert_cli_error(["calibrate", "gec", str(p), "--order", "0", "-o", str(out)])
        assert not out.exists(), "a refused log still wrote the calibration"


def check_cli_discrepancy(data: bytes) -> None:
    """``discrepancy LOG``: fewer rows than the workflow needs, so every case is refused."""
    with input_file(data, "log.csv") as p, unchanged(p):
        report = p.parent / "r.json"
        assert_cli_error(["discrepancy", str(p), "--report", str(report)])
        assert not report.exists()


FUZZ = [
    Fuzz(KIND, "read_pose_log", lambda: log_bytes(("pose_full", "pose", "wrench")), check_pose_log),
    Fuzz(KIND, "read_wrench_log", lambda: log_bytes(("wrench", "pose")), check_wrench_log),
    Fuzz(KIND, "cli calibrate gec", lambda: log_bytes(("pose_full", "pose")), check_cli_calibrate_gec),
    Fuzz(KIND, "cli discrepancy", lambda: log_bytes(("pose", "wrench")), check_cli_discrepancy),
]


@given(log_bytes(("pose_full", "pose", "wrench")))
def test_fuzz_read_pose_log(data):
    check_pose_log(data)


@given(log_bytes(("wrench", "pose")))
def test_fuzz_read_wrench_log(data):
    check_wrench_log(data)


@given(log_bytes(("pose_full", "pose")))
def test_fuzz_cli_calibrate_gec_log(data):
    check_cli_calibrate_gec(data)


@given(log_bytes(("pose", "wrench")))
def test_fuzz_cli_discrepancy_log(data):
    check_cli_discrepancy(data)


def test_seed_logs_are_valid():
    """The seeds the mutations start from read back (else the fuzzing would only test refusals)."""
    for kind, text in seeds().items():
        reader = read_wrench_log if kind == "wrench" else read_pose_log
        with input_file(text.encode(), "log.csv") as p:
            assert len(reader(p, default_model())) == 5


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
import pytest  # noqa: E402

from fuzzlib import assert_sentence  # noqa: E402


def test_defect_log_error_quotes_huge_cell():
    """A cell of 5000 digits (an infinite number) was quoted whole: an error line of 5000 characters."""
    lines = seeds()["pose"].splitlines()
    lines[1] = "1" + "0" * 5000 + lines[1][lines[1].index(","):]
    with input_file("\n".join(lines).encode(), "log.csv") as p:
        with pytest.raises(LogError) as exc:
            read_pose_log(p, default_model())
        assert_sentence(exc.value, names=str(p))
        assert len(str(exc.value)) < 300


def test_defect_log_column_name_with_line_end():
    """A quoted header cell holding a line end was printed as it is: ``discrepancy`` wrote a two-line error."""
    text = seeds()["wrench"].replace("tz,set", 'tz,"a\nb"', 1)
    with input_file(text.encode(), "log.csv") as p:
        with pytest.raises(LogError) as exc:
            read_pose_log(p, default_model())
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["discrepancy", str(p), "--report", str(p.parent / "sub" / "r.json"), "--kind", "pose"])
