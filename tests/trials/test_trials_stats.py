"""Wilson intervals against published values, summaries, binning, and the progress display."""

import io

import pytest
from scipy.stats import binomtest

from autoinsert.trials.progress import Progress, format_duration
from autoinsert.trials.spec import TrialResult
from autoinsert.trials.stats import binned_success, summarize, wilson_interval


@pytest.mark.parametrize(
    "k, n, lo, hi",
    [  # Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (score interval without correction)
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0000, 0.1611),
        (1, 29, 0.0061, 0.1718),
        # symmetric cases
        (5, 10, 0.2366, 0.7634),
        (10, 10, 0.7225, 1.0000),
    ],
)
def test_wilson_interval_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


@pytest.mark.parametrize("k, n", [(0, 1), (3, 7), (50, 100), (999, 1000), (412, 1000)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-9)


def test_wilson_edge_cases():
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="0 <= successes <= n"):
        wilson_interval(3, 2)


def _r(ok, mode=None, peak=100.0, t=5.0):
    return TrialResult(ok, mode, t, 0.01, peak, 500.0, 500, 0.1)


def test_summary_counts_failed_trials_by_mode():
    s = summarize([_r(True), _r(True, peak=620.0, t=7.0), _r(False, "jammed"), _r(False, "jammed"),
                   _r(False, "timeout")])
    assert (s["n"], s["successes"], s["success_rate"]) == (5, 2, 0.4)
    assert s["failure_modes"] == {"jammed": 2, "timeout": 1}
    assert s["wilson95"] == list(wilson_interval(2, 5))
    assert s["peak_force_max_n"] == 620.0 and s["force_limit_n"] == 500.0 and s["sim_time_mean_s"] == 6.0
    assert s["trials_per_hour_per_core"] == pytest.approx(3600 * 5 / 0.05)  # 0.01 s of wall time each
    empty = summarize([])
    assert empty["n"] == 0 and empty["success_rate"] is None and empty["wilson95"] == [0.0, 1.0]
    assert empty["trials_per_hour_per_core"] is None


def test_binned_success():
    bins = binned_success([0.1, 0.2, 0.9, 1.0, 0.55], [True, True, False, False, True], bins=2, upper=1.0)
    assert [(b["n"], b["successes"]) for b in bins] == [(2, 2), (3, 1)]
    assert bins[1]["rate"] == pytest.approx(1 / 3)
    assert (bins[1]["wilson_lo"], bins[1]["wilson_hi"]) == wilson_interval(1, 3)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_plain_lines_when_not_a_terminal():
    out, clock = io.StringIO(), _Clock()
    p = Progress(100, done=20, stream=out, clock=clock)
    assert not p.tty
    p.start("campaign 1")
    for _ in range(80):
        clock.t += 0.5
        p.advance(True)
    p.finish("done")
    text = out.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert lines[0] == "campaign 1" and lines[-1] == "done"
    assert "trials 100/100 (100%), 2.0/s" in text and "ETA 0:00" in text
    assert "trials 60/100 (60%)" in text and "ETA 0:20" in text  # 40 left at 2 per second
    assert len(lines) < 15  # a line per tenth, not per trial


def test_progress_bar_on_a_terminal():
    out, clock = io.StringIO(), _Clock()
    p = Progress(10, stream=out, tty=True, clock=clock)
    p.start()
    for _ in range(5):
        clock.t += 1.0
        p.advance(False)
    text = out.getvalue()
    assert "\r\x1b[2K[##############..............] trials 5/10 (50%)" in text
    assert "1.0/s, ETA 0:05" in text and "0 ok / 5 failed" in text
    p.finish("bye")
    assert out.getvalue().endswith("\nbye\n")
    assert format_duration(3725) == "1:02:05" and format_duration(float("inf")) == "--:--"
