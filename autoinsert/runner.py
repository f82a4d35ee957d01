"""Run one insertion: a tree on a Cartesian arm, ticked until it ends, judged by the simulator's truth.

:func:`run_insertion` is backend-free: it gets a :class:`CartesianArm`, the
receptacle as the planner is told it is, and a ``judge`` that says whether
the plate is truly seated (simulation truth; on hardware a person). The tree
never sees the judge. The arm runs under the fault monitors
(:class:`~autoinsert.robot.monitored_arm.MonitoredArm`): the first fault they
see stops the arm and ends the insertion (``fault``). :func:`run_trial` builds a simulated world for one
campaign trial on a simulated backend (:mod:`autoinsert.backends`) and runs it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import py_trees
from py_trees.common import Status

from . import backends
from .blas import one_blas_thread
from .faults import FaultSpec, judge_fault
from .fixture import ReceptacleGeometry, SeatCheck
from .robot.arm import CartesianArm
from .robot.monitored_arm import MonitoredArm
from .skills.context import KEYS, NAMESPACE, InsertionParams
from .trees.guards import BACKING_OFF
from .trees.registry import build_tree
from .trees.sensing import Sensing
from .trials.spec import FAILURE_MODES

__all__ = ["InsertionOutcome", "run_insertion", "run_trial", "FAILURE_MODES", "Judge"]

Judge = Callable[[], SeatCheck]
TickObserver = Callable[[py_trees.behaviour.Behaviour, Sensing, int], None]


@dataclass(frozen=True)
class InsertionOutcome:
    success: bool
    failure_mode: str | None
    tree_status: str
    sim_time_s: float
    wall_time_s: float
    peak_force_n: float
    force_limit_n: float
    ticks: int
    path_length_m: float
    detail: str
    faults: tuple[str, ...] = ()  # what the fault monitors saw (empty: none), which ended the run
    fault_tick: int | None = None  # the arm's tick they saw it at
    backed_off: bool = False  # the tree's back-off ran
    fault: dict[str, object] | None = None  # an injected fault's record (autoinsert.faults.judge_fault)

    def as_json(self) -> dict[str, object]:
        keys = ("success", "failure_mode", "sim_time_s", "peak_force_n", "force_limit_n", "ticks")
        out: dict[str, object] = {k: getattr(self, k) for k in keys}
        out.update(tree_status=self.tree_status, wall_time_s=self.wall_time_s, path_length_m=self.path_length_m,
                   detail=self.detail)
        if self.faults:
            out.update(faults=list(self.faults), fault_tick=self.fault_tick)
        if self.fault is not None:
            out["injected_fault"] = self.fault
        return out


def _failure_word(tree_ok: bool, left: str | None, check: SeatCheck) -> str | None:
    if tree_ok and check.seated:
        return None
    if left in FAILURE_MODES:
        return left
    if check.max_height_above_floor_m > 0.002 and check.max_xy_outside_m > 0:
        return "hung"
    return "wedged" if check.max_height_above_floor_m > 0.0005 else "jammed"


def run_insertion(
    tree_name: str,
    arm: CartesianArm,
    receptacle: ReceptacleGeometry,
    judge: Judge,
    params: InsertionParams | None = None,
    *,
    max_time_s: float | None = None,
    observers: tuple[TickObserver, ...] = (),
) -> InsertionOutcome:
    """Tick ``tree_name`` on ``arm`` until it succeeds or fails, then judge the plate."""
    params = params or InsertionParams()
    arm = MonitoredArm(arm)
    wall0 = time.perf_counter()
    py_trees.blackboard.Blackboard.clear()  # the blackboard is global: nothing leaks between insertions
    root = build_tree(tree_name, params)
    nominal = receptacle.nominal()
    sensing = Sensing(params, nominal.pose_in_base(), receptacle=nominal)
    sample = arm.start()
    sensing.ingest(sample)
    py_trees.trees.setup(root, arm=arm, receptacle=receptacle.nominal(), params=params)
    limit_s = max_time_s if max_time_s is not None else params.total_timeout_s + 30.0
    path = 0.0
    last = sample.tool_pose[:3, 3].copy()
    ticks = 0
    phase_slot = f"{NAMESPACE}/{KEYS.PHASE}"
    backed_off, backing_off = False, f": {BACKING_OFF}"  # the tree's BackOff phase, whatever its name
    while True:
        root.tick_once()
        for obs in observers:
            obs(root, sensing, ticks)
        backed_off = backed_off or str(py_trees.blackboard.Blackboard.storage.get(phase_slot)).endswith(backing_off)
        if root.status is not Status.RUNNING or sample.t_s > limit_s or arm.faults:
            break
        sample = arm.tick()
        sensing.ingest(sample)
        path += float(np.linalg.norm(sample.tool_pose[:3, 3] - last))
        last = sample.tool_pose[:3, 3].copy()
        ticks += 1
    if root.status is Status.RUNNING:
        root.stop(Status.INVALID)
    arm.hold()
    check = judge()
    left = py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/{KEYS.FAILURE}")
    tree_ok = root.status is Status.SUCCESS and not arm.faults
    mode = _failure_word(tree_ok, left, check)
    if sample.t_s > limit_s and not tree_ok:
        mode = "timeout"
    if arm.faults:
        mode, left = "fault", "fault: " + "; ".join(arm.faults)
    return InsertionOutcome(
        success=tree_ok and check.seated,
        failure_mode=mode,
        tree_status=root.status.value,
        sim_time_s=float(sample.t_s),
        wall_time_s=time.perf_counter() - wall0,
        peak_force_n=sensing.peak_force_n,
        force_limit_n=params.force_limit_n,
        ticks=ticks,
        path_length_m=path,
        detail=check.detail if tree_ok else f"tree failed ({left or root.status.value}); truth: {check.detail}",
        faults=arm.faults,
        fault_tick=arm.fault_tick,
        backed_off=backed_off,
    )


def _params_from_json(config_json: str, sim: str | None = None) -> InsertionParams:
    """The trial's tree parameters: its config over the defaults of backend ``sim``."""
    return backends.tree_params(sim, json.loads(config_json) or None)


def run_trial(spec: "TrialSpecLike") -> "TrialResultLike":  # type: ignore[name-defined]  # noqa: F821
    """One campaign trial: a fresh simulated world for ``spec`` (see autoinsert.trials.spec)."""
    from .trials.spec import TrialResult

    params = _params_from_json(spec.config_json, spec.sim)
    rec = ReceptacleGeometry(clearance_m=spec.clearance_m, misalign=tuple(spec.misalign))
    fault = FaultSpec.from_json(spec.fault_json) if spec.fault_json else None
    out = simulate(spec.tree, spec.sim, rec, params, seed=spec.seed, fault=fault)
    return TrialResult(
        success=out.success,
        failure_mode=out.failure_mode,
        sim_time_s=out.sim_time_s,
        wall_time_s=out.wall_time_s,
        peak_force_n=out.peak_force_n,
        force_limit_n=out.force_limit_n,
        ticks=out.ticks,
        path_length_m=out.path_length_m,
        fault_json=None if out.fault is None else json.dumps(out.fault, sort_keys=True, separators=(",", ":")),
    )


def simulate(tree: str, sim: str, receptacle: ReceptacleGeometry, params: InsertionParams | None = None, *,
             seed: int = 0, observers: tuple[TickObserver, ...] = (),
             fault: FaultSpec | None = None) -> InsertionOutcome:
    """Open the simulated backend ``sim`` (:mod:`autoinsert.backends`) around the true ``receptacle`` and run
    ``tree`` on it, on one BLAS thread (:mod:`autoinsert.blas`: the same numbers in any process).

    ``params`` None: that backend's defaults (:func:`autoinsert.backends.tree_params`). ``fault``: one to
    inject (:mod:`autoinsert.faults`); the outcome's ``fault`` is then its record.
    """
    if sim not in backends.sim_names():
        raise backends.BackendError(f"unknown simulator {sim!r}; known: {', '.join(backends.sim_names())}")
    if params is None:
        params = backends.tree_params(sim)
    options = {} if fault is None else {"fault": fault}
    with one_blas_thread(), backends.open_world(sim, receptacle, seed=seed, **options) as world:
        if world.truth is not None:
            for obs in observers:  # trace recorders may record the true plate pose (evaluation only)
                getattr(obs, "bind_truth", lambda truth: None)(world.truth)
        out = run_insertion(tree, world.arm, receptacle, world.judge, params, observers=observers)
        if fault is None or world.probe is None:
            return out
        record = judge_fault(fault, world.probe, detected_tick=world.probe.detection_tick(out.faults, out.fault_tick),
                             detected_by=out.faults[0] if out.faults else "", success=out.success,
                             failure_mode=out.failure_mode, backed_off=out.backed_off,
                             force_limit_n=params.force_limit_n, window=params.average_window,
                             period_s=world.arm.period_s)
        return replace(out, fault=record)


__all__ += ["simulate"]
