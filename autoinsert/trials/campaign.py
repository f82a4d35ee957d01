"""Monte-Carlo insertion campaigns: build every trial's spec, skip the stored ones, run the rest, store each.

A campaign is a tree, a simulator, a trial function, sweep points (the
product of the clearances and of any swept tree parameters), a misalignment
distribution, a campaign seed and a trial count ``n`` per point. Its identity
(the configuration hash) is everything but ``n``: rerunning the same command
resumes it, and rerunning it with a larger ``n`` extends it, because trial
``i``'s seed and misalignment depend only on the campaign seed and ``i``
(:mod:`autoinsert.trials.seeds`).

Order of work, chosen so that bad input leaves the store untouched: validate
the configuration and the trial function, check the store read-only, start the
executor (a scheduler that cannot be reached fails here), and only then open
the store for writing. Each finished trial is committed as it arrives. Ctrl-C
(or SIGTERM) stops submitting, cancels what has not started, waits up to
``grace_s`` for running trials and stores them (a second Ctrl-C stops at once).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import signal
import sqlite3
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, TextIO

from .executors import CampaignError, TrialExecutor, make_executor
from .progress import Progress
from .seeds import check_campaign_seed, misalign_rng, trial_seed
from .spec import SIMS, Misalignment, TrialResult, TrialSpec, canonical_json, parse_misalign
from .fault_table import fault_table
from .stats import summarize
from .store import StoreError, TrialStore, check_store
from .worker import canonical_trial_path, resolve, run_one

__all__ = [
    "DEFAULT_MISALIGN",
    "DEFAULT_TRIAL_FN",
    "CampaignConfig",
    "CampaignError",
    "CampaignRun",
    "Point",
    "campaign_summary",
    "rerun_trial",
    "run_campaign",
]

#: The lead's trial function: runs a tree on a simulator.
DEFAULT_TRIAL_FN = "autoinsert.runner:run_trial"
#: ``--misalign`` when none is given.
DEFAULT_MISALIGN = "x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg"


def _project_version() -> str:
    from autoinsert import __version__

    return __version__


@dataclass(frozen=True)
class Point:
    """One sweep point: a clearance and the tree parameters (canonical JSON)."""

    clearance_m: float
    config_json: str

    @property
    def config(self) -> dict[str, Any]:
        return json.loads(self.config_json)


@dataclass(frozen=True)
class CampaignConfig:
    """Everything that defines a campaign. ``n`` is the number of trials per sweep point."""

    tree: str
    sim: str = "kinematic"
    n: int = 1000
    clearances_m: tuple[float, ...] = (0.001,)
    misalignment: Misalignment = field(default_factory=lambda: Misalignment(parse_misalign(DEFAULT_MISALIGN)))
    seed: int = 0
    config_json: str = "{}"
    sweep: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    trial_fn: str = DEFAULT_TRIAL_FN
    faults: tuple[str, ...] = ()  # fault kinds to inject, one per trial (autoinsert.faults); () for none

    def __post_init__(self) -> None:
        if self.sim not in SIMS:
            raise ValueError(f"--sim: expected one of {', '.join(SIMS)}, got {self.sim!r}")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"--n: expected a positive number of trials, got {self.n!r}")
        check_campaign_seed(self.seed)
        if not isinstance(self.clearances_m, tuple) or not self.clearances_m:
            raise ValueError(f"CampaignConfig.clearances_m: expected a non-empty tuple, got {self.clearances_m!r}")
        if not isinstance(self.misalignment, Misalignment):
            raise ValueError(f"CampaignConfig.misalignment: expected a Misalignment, got {self.misalignment!r}")
        try:
            base = json.loads(self.config_json)
        except (TypeError, ValueError, RecursionError):
            raise ValueError(f"--config: expected a JSON object of tree parameters, got {self.config_json!r}") from None
        if not isinstance(base, dict):
            raise ValueError(f"--config: expected a JSON object of tree parameters, got {self.config_json!r}")
        object.__setattr__(self, "config_json", canonical_json(base))
        keys = [k for k, _ in self.sweep]
        if len(set(keys)) != len(keys):
            raise ValueError(f"--sweep: a parameter is swept twice ({', '.join(keys)})")
        for k, vals in self.sweep:
            if not vals:
                raise ValueError(f"--sweep {k}: no values")
        object.__setattr__(self, "trial_fn", canonical_trial_path(self.trial_fn))
        if self.faults:
            from autoinsert.faults import parse_faults

            object.__setattr__(self, "faults", parse_faults(",".join(self.faults), self.sim))
        for p in self.points():  # every point makes a valid spec (tree name, clearance range)
            TrialSpec(self.tree, self.sim, p.clearance_m, (0.0,) * 6, 0, p.config_json)

    def points(self) -> list[Point]:
        """The sweep points: clearances (outer) times each swept parameter's values."""
        base = json.loads(self.config_json)
        out = []
        for c in self.clearances_m:
            for combo in itertools.product(*(vals for _, vals in self.sweep)):
                cfg = dict(base)
                cfg.update({k: v for (k, _), v in zip(self.sweep, combo)})
                out.append(Point(c, canonical_json(cfg)))
        return out

    def identity(self) -> dict[str, Any]:
        """What makes two runs the same campaign (all but ``n``)."""
        out = {
            "tree": self.tree,
            "sim": self.sim,
            "trial_fn": self.trial_fn,
            "clearances_m": list(self.clearances_m),
            "config": json.loads(self.config_json),
            "sweep": [[k, list(v)] for k, v in self.sweep],
            "misalignment": self.misalignment.as_dict(),
            "seed": self.seed,
        }
        if self.faults:  # (absent without: the campaigns stored before faults keep their identity)
            out["faults"] = list(self.faults)
        if self.tree.endswith(".xml"):  # a tree file: its content is part of what the campaign is
            try:
                out["tree_sha256"] = hashlib.sha256(Path(self.tree).read_bytes()).hexdigest()
            except OSError:
                pass  # refused with a sentence by the validation before anything runs
        return out

    def identity_json(self) -> str:
        return canonical_json(self.identity())

    def config_hash(self) -> str:
        """SHA-256 (hex, 16 characters) of :meth:`identity_json`."""
        return hashlib.sha256(self.identity_json().encode()).hexdigest()[:16]

    def spec(self, point: int | Point, index: int) -> TrialSpec:
        """Trial ``index`` at sweep point ``point``: a pure function of the configuration, ``point`` and ``index``."""
        p = self.points()[point] if isinstance(point, int) else point
        seed = trial_seed(self.seed, index)
        fault = ""
        if self.faults:
            from autoinsert.faults import draw_fault

            fault = draw_fault(self.faults, self.sim, seed, index).to_json()
        return TrialSpec(tree=self.tree, sim=self.sim, clearance_m=p.clearance_m,
                         misalign=self.misalignment.draw(misalign_rng(self.seed, index)),
                         seed=seed, config_json=p.config_json, fault_json=fault)


@dataclass
class CampaignRun:
    """What one :func:`run_campaign` call did."""

    campaign_id: int | None
    config_hash: str
    total: int
    skipped: int = 0
    ran: int = 0
    errors: int = 0
    first_error: str | None = None
    interrupted: bool = False
    wall_s: float = 0.0
    executor: str = ""
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.summary.get("n") == self.total


def _validate_with_trial_module(cfg: CampaignConfig) -> None:
    """Refuse a campaign whose trials would all fail on bad input, before anything runs.

    If the trial function's module has ``validate_spec(spec)``, it is called on
    each point's first spec. Otherwise, for the default trial function, the
    tree registry checks the tree name and each point's tree parameters.
    """
    fn = resolve(cfg.trial_fn)
    module = sys.modules.get(getattr(fn, "__module__", "") or "")
    validate = getattr(module, "validate_spec", None)
    if callable(validate):
        for k, _ in enumerate(cfg.points()):
            validate(cfg.spec(k, 0))
        return
    if cfg.trial_fn != DEFAULT_TRIAL_FN:
        return
    try:
        from autoinsert.skills import InsertionParams
        from autoinsert.trees.registry import tree_names
    except ImportError:  # no registry to ask
        return
    names = tree_names()
    if cfg.tree.endswith(".xml"):
        from autoinsert.robot.model import ModelError
        from autoinsert.trees.registry import build_tree

        try:
            build_tree(cfg.tree)
        except ModelError as exc:
            raise ValueError(str(exc)) from None
    elif cfg.tree not in names:
        raise ValueError(f"unknown tree {cfg.tree!r}; known trees: {', '.join(names)}")
    for p in cfg.points():
        try:
            InsertionParams.from_mapping(p.config or None)
        except (ValueError, TypeError) as exc:
            shown = p.config_json if len(p.config_json) <= 200 else p.config_json[:200] + "..."
            raise ValueError(f"tree parameters {shown}: {exc}") from None


#: A run whose first this-many trials all raise stops (the trial function is broken, not the trials).
FAIL_FAST_TRIALS = 5


def campaign_summary(store: TrialStore, campaign_id: int, n: int | None = None,
                     points: list[Point] | None = None) -> dict[str, Any]:
    """Summary of a stored campaign's trials (``trial_index < n`` if given), overall and per sweep point."""
    rows = list(store.trials(campaign_id, max_index=n))
    out = summarize(r.result for r in rows)
    by_point: dict[int, list[TrialResult]] = {}
    for r in rows:
        by_point.setdefault(r.point, []).append(r.result)
    pts = []
    for k in sorted(set(by_point) | set(range(len(points or [])))):
        s = summarize(by_point.get(k, []))
        entry: dict[str, Any] = {"point": k}
        if points is not None and k < len(points):
            entry.update(clearance_mm=points[k].clearance_m * 1e3, config=points[k].config)
        else:
            first = next((r for r in rows if r.point == k), None)
            if first is not None:
                entry.update(clearance_mm=first.spec.clearance_m * 1e3, config=first.spec.config)
        entry.update({key: s[key] for key in ("n", "successes", "success_rate", "wilson95", "failure_modes",
                                              "peak_force_max_n")})
        pts.append(entry)
    out["points"] = pts
    out["errors"] = sum(1 for r in rows if r.error is not None)
    if any(r.fault_json for r in rows):
        out["faults"] = fault_table(r.fault_json for r in rows)
    return out


class _StopRequest:
    """While a campaign runs (main thread only): the first SIGINT/SIGTERM asks it to stop, the next one aborts.

    The first signal only sets :attr:`requested`, so it never lands between
    receiving a trial and storing it; the second raises ``KeyboardInterrupt``.
    Outside the main thread a plain ``KeyboardInterrupt`` still works.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()


def run_campaign(cfg: CampaignConfig, store_path: str | Path, *, executor: str = "local", workers: int | None = None,
                 scheduler: str | None = None, connect_timeout_s: float = 5.0, progress: bool | Progress = True,
                 retry_errors: bool = False, grace_s: float = 30.0, stream: TextIO | None = None,
                 on_result: Callable[[int, int, TrialResult], None] | None = None) -> CampaignRun:
    """Run (or resume) the campaign ``cfg`` into the store at ``store_path``.

    Raises ``ValueError`` for bad input (trial function, store, scheduler)
    before anything is written, and :class:`CampaignError` if the machinery
    fails midway (what finished is stored). Returns a :class:`CampaignRun`;
    ``interrupted`` is true after a Ctrl-C.
    """
    t0 = time.perf_counter()
    err = stream if stream is not None else sys.stderr
    resolve(cfg.trial_fn)
    _validate_with_trial_module(cfg)
    points = cfg.points()
    total = cfg.n * len(points)
    chash = cfg.config_hash()
    version = _project_version()

    # Read-only look at the store first: nothing is created or written before the executor is up.
    done: set[tuple[int, int]] = set()
    existing = None
    parent = Path(store_path).resolve().parent
    if not parent.is_dir():
        raise ValueError(f"--store {str(store_path)!r}: directory {str(parent)!r} does not exist")
    if check_store(store_path):
        with TrialStore.open(store_path, readonly=True) as ro:
            existing = ro.campaign_by_hash(chash)
            if existing is not None:
                done = {k for k in ro.done_keys(existing.id) if k[1] < cfg.n}
                if retry_errors:
                    done -= {(r.point, r.trial_index) for r in ro.trials(existing.id, max_index=cfg.n)
                             if r.error is not None}
    run = CampaignRun(campaign_id=existing.id if existing else None, config_hash=chash, total=total)
    if existing is not None and existing.project_version != version:
        print(f"note: campaign {existing.id} was started by autoinsert {existing.project_version}; "
              f"this is {version}", file=err)

    if existing is not None and len(done) == total:
        run.skipped = total
        with TrialStore.open(store_path, readonly=True) as ro:
            run.summary = campaign_summary(ro, existing.id, cfg.n, points)  # type: ignore[union-attr]
        run.wall_s = time.perf_counter() - t0
        return run

    ex: TrialExecutor = make_executor(executor, cfg.trial_fn, workers=workers, scheduler=scheduler,
                                      connect_timeout_s=connect_timeout_s)
    run.executor = ex.describe()
    store = None
    abort = True
    try:
        store = TrialStore.open(store_path, project_version=version)
        camp, _ = store.ensure_campaign(config_hash=chash, tree=cfg.tree, sim=cfg.sim, trial_fn=cfg.trial_fn,
                                        config_json=cfg.identity_json(), seed=cfg.seed, n=cfg.n,
                                        n_points=len(points), project_version=version)
        run.campaign_id = camp.id
        if retry_errors:
            store.delete_errored(camp.id)
        done = {k for k in store.done_keys(camp.id) if k[1] < cfg.n}
        run.skipped = len(done)
        bar = progress if isinstance(progress, Progress) else Progress(total, done=len(done), stream=err,
                                                                      enabled=bool(progress))
        bar.total, bar.done, bar.start_done = total, len(done), len(done)
        todo: Iterator[tuple[int, int]] = ((k, i) for i in range(cfg.n) for k in range(len(points))
                                           if (k, i) not in done)
        window = ex.window
        in_flight: dict[Any, tuple[int, int, TrialSpec]] = {}
        shown_errors = 0

        def store_done(futs: set[Any]) -> None:
            nonlocal shown_errors
            for f in futs:
                k, i, spec = in_flight.pop(f)
                result, error = ex.result(f)
                try:
                    added = store.add_trial(camp.id, k, i, spec, result, error,  # type: ignore[union-attr]
                                            fault_json=result.fault_json)
                except sqlite3.Error as exc:
                    raise CampaignError(f"cannot write trial {i} to the store {store_path}: {exc}") from exc
                except StoreError:  # the disk is full: end the bar's line, so the sentence stands on its own
                    bar.finish()
                    raise
                if added:
                    run.ran += 1
                    if error is not None:
                        run.errors += 1
                        run.first_error = run.first_error or error
                        if run.errors == run.ran == FAIL_FAST_TRIALS:
                            raise CampaignError(
                                f"the first {FAIL_FAST_TRIALS} trials all raised, so the campaign stopped: "
                                f"{run.first_error}; fix the trial function, then rerun the same command with "
                                "--retry-errors")
                        if shown_errors < 3:
                            shown_errors += 1
                            bar.note(f"trial {i} (point {k}) raised: {error}")
                    if on_result is not None:
                        on_result(k, i, result)
                    bar.advance(result.success)

        resumed = f", resuming: {len(done)} of {total} already stored" if done else ""
        bar.start(f"campaign {camp.id} ({cfg.tree} on {cfg.sim}, {len(points)} point"
                  f"{'s' if len(points) != 1 else ''} x {cfg.n} trials) on {run.executor}{resumed}")
        with _StopRequest() as stop:
            hard = False
            exhausted = False
            try:
                while not stop.requested:
                    while not exhausted and len(in_flight) < window:
                        nxt = next(todo, None)
                        if nxt is None:
                            exhausted = True
                            break
                        spec = cfg.spec(points[nxt[0]], nxt[1])
                        in_flight[ex.submit(spec)] = (nxt[0], nxt[1], spec)
                    if not in_flight:
                        break
                    finished, _ = ex.wait(set(in_flight), timeout=0.5)
                    store_done(finished)
                    bar.tick()
            except KeyboardInterrupt:  # a second signal, or Ctrl-C outside the main thread
                stop.requested = True
                hard = threading.current_thread() is threading.main_thread()
            if stop.requested and (in_flight or not exhausted):
                run.interrupted = True
                running = ex.cancel(list(in_flight))  # not cancelled: running, or finished but not stored
                for f in [f for f in in_flight if f not in running]:
                    in_flight.pop(f)
                if running and not hard:
                    bar.note(f"stopping: saving {len(running)} running trial{'s' if len(running) != 1 else ''} "
                             f"(up to {grace_s:g} s; Ctrl-C again to stop now)")
                    deadline = time.monotonic() + grace_s
                    try:
                        while running and time.monotonic() < deadline:
                            finished, running = ex.wait(running, timeout=0.5)
                            store_done(finished)
                    except KeyboardInterrupt:
                        pass
                abort = bool(running)
            else:
                abort = False
        run.summary = campaign_summary(store, camp.id, cfg.n, points)
        run.wall_s = time.perf_counter() - t0
        if run.interrupted:
            bar.finish(f"interrupted: {run.summary['n']} of {total} trials stored in {store_path}; "
                       "rerun the same command to resume")
        else:
            bar.finish(f"done: {run.summary['n']} of {total} trials stored in {store_path} "
                       f"({run.ran} run now, {run.skipped} already there) in {run.wall_s:.1f} s")
        return run
    finally:
        ex.close(abort=abort)
        if store is not None:
            store.close()


def rerun_trial(cfg: CampaignConfig, index: int, store_path: str | Path | None = None) -> list[dict[str, Any]]:
    """Run trial ``index`` of every sweep point alone, in this process; compare with the store if it has it.

    Each entry: ``point``, ``index``, ``spec`` and ``result`` (dicts), ``error``,
    and ``matches_store`` (``None`` if not stored): the outcome (all but wall
    time) equals the stored one.
    """
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"--rerun: expected a non-negative trial index, got {index!r}")
    resolve(cfg.trial_fn)
    stored: dict[int, TrialResult] = {}
    if store_path is not None and check_store(store_path):
        with TrialStore.open(store_path, readonly=True) as ro:
            camp = ro.campaign_by_hash(cfg.config_hash())
            if camp is not None:
                stored = {r.point: r.result for r in ro.trials(camp.id) if r.trial_index == index}
    out = []
    for k, p in enumerate(cfg.points()):
        spec = cfg.spec(p, index)
        result, error = run_one(cfg.trial_fn, spec)
        prev = stored.get(k)
        out.append({"point": k, "index": index, "spec": spec.__dict__ | {"misalign": list(spec.misalign)},
                    "result": dict(result.__dict__), "error": error,
                    "matches_store": None if prev is None else prev.outcome() == result.outcome()})
    return out

