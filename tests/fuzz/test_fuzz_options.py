"""Fuzzing the option grammars: ``run --misalign DX,...``, the number types (argtypes), ``trials --misalign
x=10mm,...``, ``--clearance-mm``, ``--sweep``, ``--config JSON``, ``calibrate wrist --masses`` and link URLs.
Each parser raises its documented error (argparse's ArgumentTypeError, or ValueError) with one sentence, and the
CLI exits 2 with one error line."""

from __future__ import annotations

import argparse
import math

from fuzzlib import WEIRD_NUMBERS, Fuzz, assert_cli_error, assert_sentence, bounded, documented
from hypothesis import given
from hypothesis import strategies as st

from autoinsert import argtypes
from autoinsert.cli import MAX_MISALIGN_DEG, MAX_MISALIGN_M, UserError, _check_start, _misalign
from autoinsert.perception.commands import _masses
from autoinsert.robot.vme.connect import link_kind
from autoinsert.robot.vme.tcp import parse_tcp_url
from autoinsert.trials.campaign import CampaignConfig
from autoinsert.trials.spec import AXES, parse_clearances, parse_misalign, parse_sweep

NUMBER_TEXT = st.sampled_from(WEIRD_NUMBERS) | st.floats().map(repr) | st.integers(-10 ** 6, 10 ** 6).map(str) | \
    st.floats(-100, 100).map(lambda v: f"{v:.3g}") | st.text(max_size=6)


def comma_lists(item: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    seps = st.sampled_from((",", ", ", " ,", ",,", ";", " "))
    return st.tuples(st.lists(item, min_size=0, max_size=8), seps).map(lambda t: t[1].join(t[0]))


# -- run --misalign DX,DY,DZ,DROLL,DPITCH,DYAW ------------------------------------------------------------
def misalign_texts() -> st.SearchStrategy[str]:
    return st.one_of(st.text(max_size=40), comma_lists(NUMBER_TEXT),
                     st.lists(st.floats(-200, 200).map(lambda v: f"{v:g}"), min_size=6, max_size=6).map(",".join))


def check_run_misalign(text: str) -> None:
    with bounded():
        with documented(argparse.ArgumentTypeError, echo=text) as err:
            vals = _misalign(text)
        if not err:
            assert len(vals) == 6 and all(math.isfinite(v) for v in vals)
            with documented(UserError) as err:
                _check_start(vals)
            if not err:
                assert all(abs(v) <= MAX_MISALIGN_M for v in vals[:3])
                assert all(abs(math.degrees(v)) <= MAX_MISALIGN_DEG + 1e-9 for v in vals[3:])
                return  # a misalignment the arm starts over: the CLI would run the insertion
    assert_cli_error(["run", "exploratory", "--misalign", text], echo=text)


# -- the number types -----------------------------------------------------------------------------------
TYPES = (argtypes.finite_float, argtypes.positive_float, argtypes.count, argtypes.positive_int)


def check_number_types(text: str) -> None:
    with bounded():
        for parse in TYPES:
            with documented(argparse.ArgumentTypeError, echo=text) as err:
                v = parse(text)
            if not err:
                assert isinstance(v, int) if parse in (argtypes.count, argtypes.positive_int) else math.isfinite(v)
    # robot fk takes six finite floats: a bad one is refused, a good one gives a pose or an out-of-range joint
    assert_cli_error(["robot", "fk", "0", "0", "0", "0", "0", text, "--json"], allowed=(0,), echo=text)


# -- trials: --misalign x=10mm,..., --clearance-mm, --sweep, --config ---------------------------------------
TOKENS = st.tuples(st.sampled_from(AXES + ("X", "q", "", "yaw ", "x=")), st.sampled_from(("=", " = ", ":", "")),
                   NUMBER_TEXT, st.sampled_from(("m", "cm", "mm", "um", "rad", "mrad", "deg", "", "MM", "in", "°"))
                   ).map("".join)


def trial_misalign_texts() -> st.SearchStrategy[str]:
    return st.one_of(st.text(max_size=30), comma_lists(TOKENS))


def sweep_texts() -> st.SearchStrategy[str]:
    return st.one_of(st.text(max_size=30),
                     st.tuples(st.sampled_from(("roll_deg", "max_attempts", "", "x", "contact_sensing")),
                               st.sampled_from(("=", "", "==")), comma_lists(NUMBER_TEXT | st.sampled_from(
                                   ('"a"', "[1]", "{}", "null", "true", "[" * 2000 + "]" * 2000)))).map("".join))


def config_texts() -> st.SearchStrategy[str]:
    return st.one_of(st.just("{").flatmap(lambda b: st.text(max_size=30).map(lambda t: b + t)),
                     st.sampled_from(("{}", '{"roll_deg": 2}', '{"roll_deg": NaN}', '{"x": 1}', "{" * 3000,
                                      '{"a":' * 3000 + "1" + "}" * 3000, '{"max_attempts": 1e999}',
                                      '{"roll_deg": ' + "9" * 5000 + "}", '{"roll_deg": [1, 2]}')))


def check_trials_options(case: tuple[str, str, str, str]) -> None:
    misalign, clearance, sweep, config = case
    with bounded():
        with documented(ValueError, echo=misalign):
            parse_misalign(misalign)
        with documented(ValueError, echo=clearance) as err:
            values = parse_clearances(clearance)
        if not err:
            assert values and all(0.0 <= v <= 0.05 for v in values)
        with documented(ValueError, echo=sweep):
            parse_sweep(sweep)
        with documented(ValueError, echo=config):
            CampaignConfig(tree="exploratory", config_json=config)
    # whatever the values, the store's folder does not exist: no campaign runs, exit 2
    assert_cli_error(["trials", "exploratory", "--n", "1", "--no-progress", "--misalign", misalign,
                      "--clearance-mm", clearance, "--sweep", sweep, "--config", config,
                      "--store", "/nonexistent-autoinsert-fuzz/t.db"], echo=max(case, key=len))


def trials_cases() -> st.SearchStrategy[tuple[str, str, str, str]]:
    return st.tuples(trial_misalign_texts() | st.just("x=1mm"), comma_lists(NUMBER_TEXT) | st.just("1"),
                     sweep_texts() | st.just("roll_deg=1,2"), config_texts() | st.just("{}"))


# -- calibrate wrist --masses -----------------------------------------------------------------------------
def check_masses(text: str) -> None:
    with bounded():
        with documented(argparse.ArgumentTypeError, echo=text) as err:
            masses = _masses(text)
        if not err:
            assert masses and all(0 < m <= 100 for m in masses)
            return  # good masses: the CLI would run the hung-mass experiment
    assert_cli_error(["calibrate", "wrist", "--masses", text, "-o", "/nonexistent-autoinsert-fuzz/w.json"], echo=text)


# -- link URLs ---------------------------------------------------------------------------------------------
def url_texts() -> st.SearchStrategy[str]:
    parts = st.tuples(
        st.sampled_from(("tcp://", "vme://", "http://", "tcp:", "", "TCP://", "vme:")),
        st.sampled_from(("127.0.0.1", "localhost", "[::1]", "[::1", "", "host:", "::", "256.1.1.1"))
        | st.text(max_size=8),
        st.sampled_from((":7600", ":0", ":65536", ":-1", ":x", "", ":99999999999999999999", ":7600:1")),
        st.sampled_from(("", "/dev/bus/vme", "/")),
        st.sampled_from(("", "?timeout_ms=5", "?timeout_ms=x", "?rt=0", "?fifo=", "?bad=1", "?pmac=0x", "?&&", "?=")),
    ).map("".join)
    return st.one_of(st.text(max_size=30), parts)


def check_url(text: str) -> None:
    with bounded():
        with documented(ValueError, echo=text) as err_kind:
            link_kind(text)
        with documented(ValueError, echo=text) as err:
            host, port = parse_tcp_url(text)
        if not err:
            assert isinstance(host, str) and 0 < port < 65536
    if err_kind:  # only a URL the CLI refuses before connecting anywhere
        assert_cli_error(["hw", "probe", "--link", text], echo=text)


FUZZ = [
    Fuzz("option grammars", "run --misalign", misalign_texts, check_run_misalign),
    Fuzz("option grammars", "number types (robot fk)", lambda: NUMBER_TEXT, check_number_types),
    Fuzz("option grammars", "trials --misalign/--clearance-mm/--sweep/--config", trials_cases, check_trials_options),
    Fuzz("option grammars", "calibrate wrist --masses", lambda: comma_lists(NUMBER_TEXT) | st.text(max_size=20),
         check_masses),
    Fuzz("option grammars", "link URLs", url_texts, check_url),
]


@given(misalign_texts())
def test_fuzz_run_misalign(text):
    check_run_misalign(text)


@given(NUMBER_TEXT)
def test_fuzz_number_types(text):
    check_number_types(text)


@given(trials_cases())
def test_fuzz_trials_options(case):
    check_trials_options(case)


@given(comma_lists(NUMBER_TEXT) | st.text(max_size=20))
def test_fuzz_masses(text):
    check_masses(text)


@given(url_texts())
def test_fuzz_link_urls(text):
    check_url(text)


def test_a_good_misalignment_parses():
    assert _misalign("-3,1,0,0,0,0.5")[0] == -0.003
    assert_sentence(ValueError("x"))


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
import pytest  # noqa: E402


def test_defect_trials_config_nested_too_deeply():
    """``trials --config`` with JSON nested past the parser's depth raised RecursionError (CampaignConfig);
    so did a ``--sweep`` value (it is now taken as text, and refused as a tree parameter)."""
    deep = "{" + '"a":{' * 3000 + "}" * 3001
    with pytest.raises(ValueError, match="--config: expected a JSON object"):
        CampaignConfig(tree="exploratory", config_json=deep)
    assert parse_sweep("roll_deg=" + "[" * 3000 + "]" * 3000)[1][0].startswith("[[[")
    assert_cli_error(["trials", "exploratory", "--config", deep, "--store", "/nonexistent-autoinsert-fuzz/t.db"],
                     echo=deep)


def test_defect_fk_huge_angle_warns():
    """``robot fk ... 1e308``: numpy printed an overflow warning on stderr before the error, which said 'inf deg'."""
    code, _, err = assert_cli_error(["robot", "fk", "0", "0", "0", "0", "0", "1e308"])
    assert "RuntimeWarning" not in err and "1e+308 rad is outside its limits" in err
