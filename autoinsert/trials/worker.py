"""What runs inside a worker (a local process or a Dask worker): one trial, in fresh state.

The trial function travels as an import path string, ``"package.module:func"``
or ``"path/to/file.py:func"``, so that only a string and a
:class:`~autoinsert.trials.spec.TrialSpec` are pickled; each worker imports the
function once and caches it.

Before every trial :func:`run_one` resets the process-global state that could
carry one trial's doings into the next: py_trees' blackboard (storage,
metadata, clients, activity stream; ``py_trees.blackboard.Blackboard.clear()``),
and the legacy global ``random``/``numpy.random`` generators (seeded from the
trial's seed, so even a trial function that draws from them is reproducible).
Trials in one process run one at a time (a lock), so a Dask worker started
with several threads cannot run two trials against one blackboard; start
Dask workers with ``--nthreads 1`` and as many processes as cores
(``dask worker SCHEDULER --nworkers N --nthreads 1``). The trial function itself must still build its own tree, blackboard clients
and simulator in each call and share nothing between calls.

A trial function that raises does not stop the campaign: the trial is recorded
as failure mode ``fault`` with the exception text.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import random
import signal
import sys
import threading
import time
import traceback
import zlib
from pathlib import Path
from typing import Callable

from .spec import TrialResult, TrialSpec

__all__ = ["TrialFunction", "canonical_trial_path", "dask_setup", "ignore_sigint", "reset_global_state", "resolve", "run_one"]

TrialFunction = Callable[[TrialSpec], TrialResult]


def canonical_trial_path(path: str) -> str:
    """``path`` with a file part made absolute (the same function whatever the working directory)."""
    if not isinstance(path, str) or path.count(":") < 1:
        raise ValueError(f"--trial: expected 'package.module:function' or 'path/to/file.py:function', got {path!r}")
    target, _, name = path.rpartition(":")
    if target.endswith(".py"):
        target = str(Path(target).resolve())
    return f"{target}:{name}"


@functools.lru_cache(maxsize=16)
def resolve(path: str) -> TrialFunction:
    """The callable named by a trial function path; ``ValueError`` saying what is missing."""
    target, _, name = canonical_trial_path(path).rpartition(":")
    if not target or not name.isidentifier():
        raise ValueError(f"--trial: expected 'package.module:function' or 'path/to/file.py:function', got {path!r}")
    if target.endswith(".py"):
        file = Path(target)
        if not file.is_file():
            raise ValueError(f"--trial {path!r}: no such file {target!r}")
        mod_name = "_autoinsert_trial_" + file.stem + "_" + format(zlib.crc32(target.encode()), "08x")
        module = sys.modules.get(mod_name)
        if module is None:
            spec = importlib.util.spec_from_file_location(mod_name, file)
            if spec is None or spec.loader is None:
                raise ValueError(f"--trial {path!r}: cannot load {target!r} as Python")
            module = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = module
            try:
                spec.loader.exec_module(module)
            except Exception as exc:
                del sys.modules[mod_name]
                raise ValueError(f"--trial {path!r}: importing {target!r} failed: {type(exc).__name__}: {exc}") from exc
    else:
        try:
            module = importlib.import_module(target)
        except ModuleNotFoundError as exc:
            raise ValueError(f"--trial {path!r}: cannot import module {target!r} ({exc})") from exc
        except Exception as exc:
            raise ValueError(f"--trial {path!r}: importing {target!r} failed: {type(exc).__name__}: {exc}") from exc
    fn = getattr(module, name, None)
    if not callable(fn):
        raise ValueError(f"--trial {path!r}: {target!r} has no function {name!r}")
    return fn  # type: ignore[no-any-return]


def reset_global_state(seed: int = 0) -> None:
    """Clear py_trees' global blackboard (if py_trees is loaded) and seed the legacy global generators."""
    bb = sys.modules.get("py_trees.blackboard")
    if bb is not None:
        bb.Blackboard.clear()
    random.seed(seed)
    np = sys.modules.get("numpy")
    if np is not None:
        np.random.seed(seed % 2**32)


def ignore_sigint() -> None:
    """Worker-process initializer: Ctrl-C is the parent's to handle (it saves what is done, then stops us)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def dask_setup(worker: object) -> None:
    """Dask preload hook (``--preload autoinsert.trials.worker``): the worker leaves Ctrl-C to the campaign."""
    import threading as _t

    if _t.current_thread() is _t.main_thread():
        ignore_sigint()


def _fault(wall_s: float) -> TrialResult:
    return TrialResult(success=False, failure_mode="fault", sim_time_s=0.0, wall_time_s=wall_s, peak_force_n=0.0,
                       force_limit_n=0.0, ticks=0, path_length_m=0.0)


#: One trial at a time per process: the global state above is per process, so a Dask worker with
#: several threads runs its trials one after another rather than letting them share a blackboard.
_ONE_AT_A_TIME = threading.Lock()


def run_one(trial_fn: str, spec: TrialSpec) -> tuple[TrialResult, str | None]:
    """Run ``spec`` with the trial function at ``trial_fn`` in fresh state; the result and an error text or None."""
    fn = resolve(trial_fn)
    with _ONE_AT_A_TIME:
        return _run_locked(fn, spec)


def _run_locked(fn: TrialFunction, spec: TrialSpec) -> tuple[TrialResult, str | None]:
    reset_global_state(spec.seed)
    t0 = time.perf_counter()
    try:
        result = fn(spec)
        if not isinstance(result, TrialResult):
            raise TypeError(f"the trial function returned {type(result).__name__}, not a TrialResult")
        return result, None
    except Exception as exc:  # a fault of this trial, not of the campaign
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        return _fault(time.perf_counter() - t0), f"{type(exc).__name__}: {exc}{where}"
    finally:
        reset_global_state(0)
