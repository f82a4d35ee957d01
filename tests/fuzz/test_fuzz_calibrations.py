"""Fuzzing the calibration JSON files: ``GECModel.load`` (``GECError``) and ``WristCalibration.load``
(``WristCalibrationError``) refuse a bad file naming it, or give a calibration whose numbers are finite; the
``run --robot vme --wrist W --gec G`` path refuses a bad one with exit 2 and one line."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
from fuzzlib import WEIRD_JSON, Fuzz, assert_cli_error, bounded, documented, dump_json, input_file, mutated_bytes, \
    mutated_text, mutated_tree, unchanged
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.perception.wrist import CalibrationFit, PayloadModel, WristCalibration, WristCalibrationError
from autoinsert.provenance import Provenance
from autoinsert.robot.gec import FEATURES, FitReport, GECError, GECModel
from autoinsert.robot.model import default_model


@functools.cache
def gec_seed() -> dict:
    rng = np.random.default_rng(1)
    coeffs = rng.normal(scale=1e-4, size=7 * 6 * len(FEATURES[1]))
    coeffs[::5] = 0.0  # terms the file leaves out
    report = FitReport(order=1, n_fit=70, n_holdout=10, n_parameters=126, rank=60, condition_number=12.5,
                       rms_fit_before_m=0.004, rms_fit_after_m=0.0004, rms_holdout_before_m=0.004,
                       rms_holdout_after_m=0.0005, max_holdout_after_m=0.001, targets=3)
    gec = GECModel(1, coeffs, report, default_model(), "2024-05-01T10:00:00+00:00", Provenance("testbed", "fuzz"))
    return gec.to_json()


@functools.cache
def wrist_seed() -> dict:
    fit = CalibrationFit(n_samples=12, n_poses=4, condition_number=3.5, residual_rms=(0.1,) * 6,
                         residual_max=(0.3,) * 6, residual_rms_nominal_gravity=(0.2,) * 6,
                         gravity_correction_max_deg=0.4, iterations=3)
    payload = PayloadModel("plate", 18.0, (0.3, 0.0, 0.02), 0.05, ((1e-6, 0.0, 0.0), (0.0, 1e-6, 0.0),
                                                                   (0.0, 0.0, 1e-6)), 4)
    matrix = np.eye(6) * 120.0 + np.random.default_rng(2).normal(scale=2.0, size=(6, 6))
    cal = WristCalibration(matrix, np.full(6, 0.01), fit, (0.2, 0.2, 0.3, 0.01, 0.01, 0.01), 500, payload,
                           "2024-05-01T10:00:00+00:00", Provenance("testbed", "fuzz"))
    return cal.to_json()


def json_bytes(seed: dict) -> st.SearchStrategy[bytes]:
    text = json.dumps(seed, indent=1)
    return st.one_of(
        st.binary(max_size=200),
        st.sampled_from(WEIRD_JSON),
        mutated_tree(seed).map(dump_json),
        mutated_tree(seed, max_ops=6).map(dump_json),
        mutated_text(text),
        mutated_bytes(text.encode()),
    )


def check_gec(data: bytes) -> None:
    with input_file(data, "gec.json") as p, unchanged(p), bounded():
        with documented(GECError, names=str(p)) as err:
            gec = GECModel.load(p)
        if not err:
            assert gec.order in FEATURES
            c = np.asarray(gec.coefficients)
            assert c.dtype == float and c.shape == (7 * 6 * len(FEATURES[gec.order]),) and np.all(np.isfinite(c))
            assert isinstance(gec.corrects_orientation, bool)
            assert np.all(np.isfinite(gec.predict_twist(np.zeros(6), "plate")))


def check_wrist(data: bytes) -> None:
    with input_file(data, "wrist.json") as p, unchanged(p), bounded():
        with documented(WristCalibrationError, names=str(p)) as err:
            cal = WristCalibration.load(p)
        if not err:
            assert len(cal.noise_std) == 6 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                                  for v in cal.noise_std)
            assert np.all(np.isfinite(cal.wrench(np.zeros(8))))
            if cal.payload is not None:
                assert math.isfinite(cal.payload.mass_kg) and np.all(np.isfinite(cal.payload.com_sensor_m))


def _cli_run_vme(wrist: str, gec: str) -> None:
    # nothing listens on the discard port: a run whose calibrations both load stops at the link, exit 2 too
    assert_cli_error(["run", "exploratory", "--robot", "vme", "--link", "tcp://127.0.0.1:9", "--wrist", wrist,
                      "--gec", gec, "--allow-sim-calibration", "--json"])


def check_cli_gec(data: bytes) -> None:
    with input_file(data, "gec.json") as p, unchanged(p):
        wrist = p.parent / "sub" / "wrist.json"
        wrist.parent.mkdir()
        wrist.write_text(json.dumps(wrist_seed()))
        _cli_run_vme(str(wrist), str(p))


def check_cli_wrist(data: bytes) -> None:
    with input_file(data, "wrist.json") as p, unchanged(p):
        gec = p.parent / "sub" / "gec.json"
        gec.parent.mkdir()
        gec.write_text(json.dumps(gec_seed()))
        _cli_run_vme(str(p), str(gec))


FUZZ = [
    Fuzz("GEC calibration JSON", "GECModel.load", lambda: json_bytes(gec_seed()), check_gec),
    Fuzz("GEC calibration JSON", "cli run --robot vme --gec", lambda: json_bytes(gec_seed()), check_cli_gec),
    Fuzz("wrist calibration JSON", "WristCalibration.load", lambda: json_bytes(wrist_seed()), check_wrist),
    Fuzz("wrist calibration JSON", "cli run --robot vme --wrist", lambda: json_bytes(wrist_seed()), check_cli_wrist),
]


@given(json_bytes(gec_seed()))
def test_fuzz_gec_load(data):
    check_gec(data)


@given(json_bytes(gec_seed()))
def test_fuzz_cli_gec(data):
    check_cli_gec(data)


@given(json_bytes(wrist_seed()))
def test_fuzz_wrist_load(data):
    check_wrist(data)


@given(json_bytes(wrist_seed()))
def test_fuzz_cli_wrist(data):
    check_cli_wrist(data)


def test_seed_calibrations_are_valid():
    with input_file(json.dumps(gec_seed()).encode(), "g.json") as p:
        assert GECModel.load(p).corrects_orientation
    with input_file(json.dumps(wrist_seed()).encode(), "w.json") as p:
        assert WristCalibration.load(p).payload.name == "plate"
    # both valid: the run gets as far as the link, where nothing answers
    with input_file(json.dumps(gec_seed()).encode(), "g.json") as g:
        check_cli_gec(g.read_bytes())


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
import copy  # noqa: E402

import pytest  # noqa: E402

from fuzzlib import assert_sentence  # noqa: E402


def _gec_with(edit) -> bytes:
    doc = copy.deepcopy(gec_seed())
    edit(doc)
    return json.dumps(doc).encode()


@pytest.mark.parametrize("edit", [
    lambda d: d["terms"][0].update(frame="j7"),  # ValueError from tuple.index
    lambda d: d["terms"][0].pop("feature"),  # KeyError
    lambda d: d["terms"].insert(0, "j1 dx q"),  # TypeError: string indices
    lambda d: d["terms"][0].update(value="0.1"),  # a string where a number goes
    lambda d: d["terms"][0].update(value=float("nan")),  # a NaN coefficient was accepted
    lambda d: d.update(terms={"a": 1}),
    lambda d: d.update(order="1"),
    lambda d: d["fit"].pop("rank"),  # TypeError from FitReport(**fit)
    lambda d: d["fit"].update(targets="3"),  # accepted, then corrects_orientation raised TypeError
], ids=["frame", "missing-feature", "term-not-object", "value-text", "value-nan", "terms-object", "order-text",
        "fit-missing", "targets-text"])
def test_defect_gec_malformed_file_raises_gec_error(edit):
    """GECModel.load indexed the file's terms and fit without checking them: KeyError, ValueError, TypeError,
    or a model that accepted a NaN coefficient."""
    with input_file(_gec_with(edit), "gec.json") as p:
        with pytest.raises(GECError) as exc:
            GECModel.load(p)
        assert_sentence(exc.value, names=str(p))


@pytest.mark.parametrize("data", [b"[" * 100000 + b"]" * 100000, b'{"format": "\xff"}',
                                  b'{"order": 1' + b"0" * 5000 + b"}"], ids=["nested", "not-utf8", "5000-digits"])
def test_defect_calibration_json_unreadable(data):
    """JSON nested past the parser's depth (RecursionError), bytes that are not UTF-8 (UnicodeDecodeError) and an
    integer of 5000 digits (ValueError) escaped both calibration loaders."""
    with input_file(data, "cal.json") as p:
        with pytest.raises(GECError) as exc:
            GECModel.load(p)
        assert_sentence(exc.value, names=str(p))
        with pytest.raises(WristCalibrationError) as exc:
            WristCalibration.load(p)
        assert_sentence(exc.value, names=str(p))


def test_defect_wrist_matrix_error_names_the_file():
    """A 7x6 matrix was refused by a message that did not say which file."""
    doc = copy.deepcopy(wrist_seed())
    doc["matrix"].append([0.0] * 6)
    with input_file(json.dumps(doc).encode(), "wrist.json") as p:
        with pytest.raises(WristCalibrationError) as exc:
            WristCalibration.load(p)
        assert_sentence(exc.value, names=str(p))


def test_defect_wrist_huge_matrix_warns():
    """A matrix of huge entries made ``np.linalg.det`` print an overflow warning (a second stderr line in the
    CLI) and then passed as not singular; now refused, without a warning."""
    import warnings

    doc = copy.deepcopy(wrist_seed())
    doc["matrix"] = [[1e300 if i == j else 0.0 for j in range(6)] for i in range(6)]
    with input_file(json.dumps(doc).encode(), "wrist.json") as p:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(WristCalibrationError) as exc:
                WristCalibration.load(p)
        assert_sentence(exc.value, names=str(p))


@pytest.mark.parametrize("edit", [
    lambda d: d.update(fit=None),  # AttributeError: 'NoneType' object has no attribute 'items'
    lambda d: d.update(fit="ok"),
    lambda d: d["noise_std_per_reading"].append(0.01),  # seven values were accepted
    lambda d: d.update(noise_std_per_reading="abcdef"),  # six letters were accepted
], ids=["fit-null", "fit-text", "noise-seven", "noise-text"])
def test_defect_wrist_malformed_fit_or_noise(edit):
    """``fit`` that is not an object raised AttributeError; a noise figure list that is not six numbers was
    accepted as it was."""
    doc = copy.deepcopy(wrist_seed())
    edit(doc)
    with input_file(json.dumps(doc).encode(), "wrist.json") as p:
        with pytest.raises(WristCalibrationError) as exc:
            WristCalibration.load(p)
        assert_sentence(exc.value, names=str(p))


@pytest.mark.parametrize("edit", [
    lambda d: d["zero_offset_v"].__setitem__(0, 1e308),
    lambda d: d["zero_offset_v"].__setitem__(5, -1e308),
], ids=["zero-1e308", "zero-minus-1e308"])
def test_defect_wrist_zero_offset_overflows(edit):
    """A zero offset of 1e308 V passed the finite-number check, but the calibrated wrench of every reading, the
    unloaded one too, overflowed to inf (with a numpy overflow warning); now refused, without a warning."""
    import warnings

    doc = copy.deepcopy(wrist_seed())
    edit(doc)
    with input_file(json.dumps(doc).encode(), "wrist.json") as p:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(WristCalibrationError, match="zero_v: out of range") as exc:
                WristCalibration.load(p)
        assert_sentence(exc.value, names=str(p))
