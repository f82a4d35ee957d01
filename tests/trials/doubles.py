"""Test doubles of the trial function (``autoinsert.runner:run_trial``): deterministic in the spec and its seed.

Pass them to the campaign machinery by path, e.g.
``--trial tests/trials/doubles.py:scripted_trial``.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import py_trees

from autoinsert.trials.spec import TrialResult, TrialSpec

__all__ = ["blackboard_key", "broken_trial", "faulty_trial", "scripted_trial"]

_FAIL_MODES = ("jammed", "wedged", "hung", "force_limit", "timeout", "lost_contact")
blackboard_key = "/double/trial_seed"


def scripted_trial(spec: TrialSpec) -> TrialResult:
    """A plausible outcome as a pure function of the spec: larger misalignment vs clearance fails more often.

    Uses py_trees' global blackboard as a real tree would, and raises if a previous trial left its key there
    (state leaking between trials). Tree parameters (``spec.config``): ``sleep_s`` (default 0.002, to be
    realistic), ``force_limit_n`` (default 500), ``difficulty`` (default 1.0).
    """
    cfg = spec.config
    if py_trees.blackboard.Blackboard.exists(blackboard_key):
        raise RuntimeError(f"blackboard leak: {blackboard_key} = {py_trees.blackboard.Blackboard.get(blackboard_key)}")
    bb = py_trees.blackboard.Client(name="scripted_trial")
    bb.register_key(key=blackboard_key, access=py_trees.common.Access.WRITE)
    bb.set(blackboard_key, spec.seed)
    t0 = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    dx, dy, dz, droll, dpitch, dyaw = spec.misalign
    c = max(spec.clearance_m, 1e-4)
    lateral = math.hypot(dx, dy) / (12.0 * c)
    angular = abs(dyaw) / math.radians(2.5) + 0.5 * (abs(droll) + abs(dpitch)) / math.radians(1.5)
    score = float(cfg.get("difficulty", 1.0)) * (0.6 * lateral + 0.5 * angular) + 0.35 * rng.random()
    success = score < 1.0
    limit = float(cfg.get("force_limit_n", 500.0))
    peak = limit * min(1.2, 0.25 + 0.6 * score * rng.uniform(0.7, 1.1))
    mode = None
    if not success:
        mode = "force_limit" if peak > limit else _FAIL_MODES[int(rng.integers(len(_FAIL_MODES)))]
    sim_time = 4.0 + 12.0 * score + rng.random()
    ticks = int(sim_time / 0.01)
    path = 0.1 + math.hypot(dx, dy, dz) * 3 + 0.02 * rng.random()
    time.sleep(float(cfg.get("sleep_s", 0.002)))
    return TrialResult(success=success, failure_mode=mode, sim_time_s=sim_time,
                       wall_time_s=time.perf_counter() - t0, peak_force_n=peak, force_limit_n=limit, ticks=ticks,
                       path_length_m=path)


def faulty_trial(spec: TrialSpec) -> TrialResult:
    """:func:`scripted_trial`, except that it raises for every seed divisible by 5
    (unless the environment has ``AUTOINSERT_TEST_FAULTS=0``: the "fixed" trial function)."""
    if spec.seed % 5 == 0 and os.environ.get("AUTOINSERT_TEST_FAULTS", "1") != "0":
        raise ZeroDivisionError(f"scripted fault for seed {spec.seed}")
    return scripted_trial(spec)


def broken_trial(spec: TrialSpec) -> TrialResult:
    """Always raises, as a trial function with a bug would."""
    raise KeyError("plate_pose")
