"""trials --trace-failures: the failed trials of a campaign are re-run with a trace each."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from autoinsert.review.commands import add_trials_trace, trace_campaign_failures
from autoinsert.review.failures import write_failure_traces
from autoinsert.review.trace import read_trace
from autoinsert.trials.campaign import CampaignConfig, run_campaign
from autoinsert.trials.spec import Misalignment, parse_misalign


def _cfg(**kw) -> CampaignConfig:
    # a total timeout of 1.5 s fails every trial quickly ("timeout"), which is what is to be traced
    return CampaignConfig(tree="direct", sim="kinematic", n=2, seed=5,
                          misalignment=Misalignment(parse_misalign("x=2mm,y=2mm"), "uniform"),
                          config_json='{"total_timeout_s":1.5}', **kw)


def test_failed_trials_are_traced(tmp_path: Path) -> None:
    cfg = _cfg()
    store = tmp_path / "t.db"
    run = run_campaign(cfg, store, workers=1, progress=False)
    assert run.summary["n"] == 2 and run.summary["successes"] == 0
    written = write_failure_traces(store, cfg, tmp_path / "traces")
    assert len(written) == 2
    for w in written:
        assert w["reproduced"], w
        tr = read_trace(w["path"])
        assert tr.complete and tr.ticks and tr.end["outcome"]["failure_mode"] == w["failure_mode"]
        assert tr.header["meta"]["index"] == w["index"] and tr.header["meta"]["sim"] == "kinematic"
    assert len(write_failure_traces(store, cfg, tmp_path / "one", limit=1)) == 1

    p = argparse.ArgumentParser()
    p.add_argument("--store")
    add_trials_trace(p)
    args = p.parse_args(["--store", str(store), "--trace-failures", str(tmp_path / "cli"), "--trace-max", "1"])
    assert len(trace_campaign_failures(args, cfg)) == 1
    assert trace_campaign_failures(p.parse_args(["--store", str(store)]), cfg) == []


def test_only_the_builtin_trial_function(tmp_path: Path) -> None:
    cfg = _cfg(trial_fn="somewhere.py:trial")
    with pytest.raises(ValueError, match="built-in trial function"):
        write_failure_traces(tmp_path / "t.db", cfg, tmp_path / "x")
