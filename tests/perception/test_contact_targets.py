"""The contact-estimation targets of docs/benchmarks.md, on the benchmark's own smaller seeded set, in every test run.

The full benchmark (``autoinsert bench contact``: 93 single and 60 multi-contact
cases, 5 forces x 5 windows) takes 75-90 s; this runs ``BenchConfig.quick()``
(30 single, 20 multi-contact cases, seed 0) with the benchmark's own hung-mass
calibration and the default belief, about 30 s on one core, and checks each
target at the reference condition (100 N, 100 readings):

- median point error <= 5 mm,
- correct face >= 99 %,
- multi-contact flagged >= 95 %,
- false multi-contact flags <= 1 %.
"""

import pytest

from sims.contact_bench import BenchConfig, run_benchmark

TARGETS = {"median_point_error_mm": 5.0, "face_accuracy": 0.99, "multi_contact_recall": 0.95,
           "multi_contact_false_rate": 0.01}


@pytest.fixture(scope="module")
def quick_run():
    cfg = BenchConfig.quick()
    assert cfg.seed == 0 and cfg.belief == "gec"
    return run_benchmark(cfg)


def test_the_quick_set_is_the_one_the_targets_are_checked_on(quick_run):
    r = quick_run
    assert r["targets"] == TARGETS  # the benchmark states the same targets as docs/benchmarks.md
    assert r["reference_condition"] == {"force_n": 100.0, "window": 100}
    assert r["cases"]["single"] == 30 and r["cases"]["multi"] == 20
    assert r["reference"]["n_single"] == 30 and r["reference"]["n_multi"] == 20


def test_median_point_error_is_within_5_mm(quick_run):
    assert quick_run["median_point_error_mm"] <= TARGETS["median_point_error_mm"]  # seed 0: 2.15 mm


def test_the_face_is_identified_in_99_percent(quick_run):
    assert quick_run["face_accuracy"] >= TARGETS["face_accuracy"]  # seed 0: 30 of 30


def test_multi_contacts_are_flagged_in_95_percent(quick_run):
    assert quick_run["multi_contact_recall"] >= TARGETS["multi_contact_recall"]  # seed 0: 19 of 20


def test_false_multi_contact_flags_are_under_1_percent(quick_run):
    assert quick_run["multi_contact_false_rate"] <= TARGETS["multi_contact_false_rate"]  # seed 0: 0 of 30
