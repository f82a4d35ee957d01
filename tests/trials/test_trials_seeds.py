"""Reproducibility: seeds are spawned from the campaign seed, a trial rerun alone gives the same outcome,
and trials leak no state into each other (py_trees' global blackboard)."""

import numpy as np
import py_trees
import pytest
from trials_helpers import DOUBLE, make_cfg, outcomes

from autoinsert.trials.campaign import rerun_trial, run_campaign
from autoinsert.trials.seeds import misalign_rng, trial_seed
from autoinsert.trials.worker import resolve, run_one


def test_trial_seeds_are_the_spawned_children_of_the_campaign_seed():
    children = np.random.SeedSequence(12345).spawn(20)
    for i in (0, 7, 19):
        draw_ss, seed_ss = children[i].spawn(2)
        hi, lo = seed_ss.generate_state(2, np.uint32)
        assert trial_seed(12345, i) == ((int(hi) << 32) | int(lo)) & (2**63 - 1)
        a = misalign_rng(12345, i).random(3)
        b = np.random.default_rng(draw_ss).random(3)
        np.testing.assert_array_equal(a, b)
    seeds = [trial_seed(12345, i) for i in range(1000)]
    assert len(set(seeds)) == 1000 and all(0 <= s < 2**63 for s in seeds)
    assert trial_seed(12346, 0) != trial_seed(12345, 0)


def test_a_spec_is_a_pure_function_of_config_point_and_index():
    a = make_cfg(n=10, clearances_m=(0.0005, 0.002))
    b = make_cfg(n=5000, clearances_m=(0.0005, 0.002))  # n does not change any trial
    assert a.spec(1, 3) == b.spec(1, 3)
    assert a.config_hash() == b.config_hash()
    # common random numbers: the same trial starts from the same misalignment at every point
    assert a.spec(0, 3).misalign == a.spec(1, 3).misalign and a.spec(0, 3).seed == a.spec(1, 3).seed
    assert a.spec(0, 3).clearance_m != a.spec(1, 3).clearance_m
    assert a.spec(0, 3) != a.spec(0, 4)
    assert make_cfg(seed=8).config_hash() != a.config_hash()


def test_a_trial_rerun_alone_gives_the_stored_outcome(tmp_path):
    cfg = make_cfg(n=30)
    run = run_campaign(cfg, tmp_path / "t.db", workers=2, progress=False)
    assert run.complete and run.ran == 30
    stored = outcomes(tmp_path / "t.db")
    for i in (0, 17, 29):
        [entry] = rerun_trial(cfg, i, tmp_path / "t.db")
        assert entry["matches_store"] is True
        result, error = run_one(cfg.trial_fn, cfg.spec(0, i))  # here, in this process
        assert error is None and result.outcome() == stored[(0, i)][2]
    [entry] = rerun_trial(cfg, 31, tmp_path / "t.db")
    assert entry["matches_store"] is None


def test_trials_leak_no_blackboard_state():
    cfg = make_cfg(n=2)
    fn = resolve(DOUBLE)
    py_trees.blackboard.Blackboard.clear()
    fn(cfg.spec(0, 0))  # a bare call leaves its key on the global blackboard...
    with pytest.raises(RuntimeError, match="blackboard leak"):
        fn(cfg.spec(0, 1))  # ...which the next bare call would see
    for i in range(3):  # the worker wrapper gives every trial a clean blackboard
        result, error = run_one(DOUBLE, cfg.spec(0, i))
        assert error is None, error
    assert not py_trees.blackboard.Blackboard.storage and not py_trees.blackboard.Blackboard.clients


def test_worker_seeds_the_legacy_global_generators():
    import random

    cfg = make_cfg(n=1)
    run_one(DOUBLE, cfg.spec(0, 0))
    # after a trial the global generators are back at a fixed state, whatever the trial drew
    assert random.random() == pytest.approx(__import__("random").Random(0).random())
