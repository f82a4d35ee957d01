"""Where trials run: a local process pool, or a Dask ``distributed`` cluster.

Both expose the same small interface to the campaign loop (:class:`TrialExecutor`):
submit one spec, wait for whichever finishes first, fetch a result, cancel,
close. The loop keeps only a window of trials in flight, so a campaign of a
million trials does not queue a million futures, and a Ctrl-C has little to
cancel.

- :class:`LocalExecutor`: ``concurrent.futures.ProcessPoolExecutor`` with
  ``spawn`` processes (fresh interpreters, nothing inherited from the parent)
  that ignore SIGINT (the parent handles Ctrl-C).
- :class:`DaskExecutor`: ``distributed.Client(scheduler)`` with a short
  connect timeout; without a scheduler address it starts its own
  ``LocalCluster``. The trial function is checked on every worker before the
  campaign starts. ``distributed`` is imported only here, only when used
  (``pip install 'autoinsert[dask]'``).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import queue
import signal
import threading
from abc import ABC, abstractmethod
from typing import Any, Iterable, Iterator

from .spec import TrialResult, TrialSpec
from .worker import ignore_sigint, resolve, run_one

__all__ = ["EXECUTORS", "CampaignError", "DaskExecutor", "LocalExecutor", "TrialExecutor", "default_workers",
           "make_executor"]

#: ``--executor`` choices.
EXECUTORS: tuple[str, ...] = ("local", "dask")


class CampaignError(RuntimeError):
    """The machinery failed during a campaign (a worker died, a cluster went away); finished trials are stored."""


@contextlib.contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ignore Ctrl-C while child processes start, so they inherit SIG_IGN (the parent handles Ctrl-C)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


class TrialExecutor(ABC):
    """The campaign loop's view of an execution engine."""

    #: trials that can run at the same time
    capacity: int = 1

    @property
    def window(self) -> int:
        """Trials to keep in flight: enough to keep every worker busy while results travel back."""
        return max(4, 2 * self.capacity)

    @abstractmethod
    def submit(self, spec: TrialSpec) -> Any:
        """Start a trial; a future."""

    @abstractmethod
    def wait(self, futures: set[Any], timeout: float) -> tuple[set[Any], set[Any]]:
        """``(done, not_done)`` once at least one is done or ``timeout`` s passed."""

    @abstractmethod
    def result(self, future: Any) -> tuple[TrialResult, str | None]:
        """A done future's result and error text; :class:`CampaignError` if the machinery failed."""

    @abstractmethod
    def cancel(self, futures: Iterable[Any]) -> set[Any]:
        """Cancel those not started; the ones still running."""

    @abstractmethod
    def close(self, *, abort: bool = False) -> None:
        """Release the engine; ``abort`` stops running trials too."""

    @abstractmethod
    def describe(self) -> str:
        """One line for the user."""

    def __enter__(self) -> TrialExecutor:
        return self

    def __exit__(self, exc_type: object, *rest: object) -> None:
        self.close(abort=exc_type is not None)


class LocalExecutor(TrialExecutor):
    """A pool of ``workers`` fresh local processes."""

    def __init__(self, trial_fn: str, workers: int) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"--workers: expected a positive integer, got {workers!r}")
        resolve(trial_fn)  # a missing trial function is a clear error now, not in every worker
        self.trial_fn = trial_fn
        self.capacity = workers
        self._pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=ignore_sigint)

    def submit(self, spec: TrialSpec) -> cf.Future[tuple[TrialResult, str | None]]:
        with sigint_ignored():  # the pool may start a worker process here
            return self._pool.submit(run_one, self.trial_fn, spec)

    def wait(self, futures: set[Any], timeout: float) -> tuple[set[Any], set[Any]]:
        done, not_done = cf.wait(futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return set(done), set(not_done)

    def result(self, future: Any) -> tuple[TrialResult, str | None]:
        try:
            return future.result()  # type: ignore[no-any-return]
        except cf.process.BrokenProcessPool as exc:
            raise CampaignError(f"a worker process died ({exc}); the finished trials are stored, "
                                "rerun the same command to resume") from exc

    def cancel(self, futures: Iterable[Any]) -> set[Any]:
        return {f for f in futures if not f.cancel()}

    def close(self, *, abort: bool = False) -> None:
        if abort:
            procs = list(getattr(self._pool, "_processes", {}).values())  # CPython's pool keeps them here
            self._pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(5.0)
        else:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"local process pool, {self.capacity} worker{'s' if self.capacity != 1 else ''}"


def iter_nowait(q: queue.Queue[Any]) -> list[Any]:
    """Everything queued now, without waiting."""
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


def _check_worker(trial_fn: str) -> str:
    """Run on each Dask worker: the trial function imports there."""
    resolve(trial_fn)
    return "ok"


class DaskExecutor(TrialExecutor):
    """Trials as tasks on a Dask ``distributed`` cluster (``scheduler``), or on a LocalCluster of ``workers``."""

    def __init__(self, trial_fn: str, scheduler: str | None, *, workers: int | None = None,
                 connect_timeout_s: float = 5.0) -> None:
        try:
            import distributed
        except ImportError:
            raise ValueError("--executor dask needs Dask's distributed scheduler: "
                             "pip install 'autoinsert[dask]'") from None
        if not (connect_timeout_s > 0):
            raise ValueError(f"--connect-timeout: expected a positive number of seconds, got {connect_timeout_s!r}")
        self._distributed = distributed
        self.trial_fn = trial_fn
        self.scheduler = scheduler
        self._cluster = None
        self._done: queue.Queue[Any] = queue.Queue()
        self.threads_per_worker = 1
        resolve(trial_fn)
        if scheduler is None:
            n = default_workers() if workers is None else workers
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ValueError(f"--workers: expected a positive integer, got {workers!r}")
            # Its worker processes share our terminal; the preload makes them leave Ctrl-C to us. The HTTP
            # server goes on a free loopback port (None still takes the default 8787 in current distributed).
            self._cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                     dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                                                     preload=["autoinsert.trials.worker"])
            self.client = distributed.Client(self._cluster, set_as_default=False)
        else:
            if not isinstance(scheduler, str) or "://" not in scheduler and ":" not in scheduler:
                raise ValueError(f"--scheduler: expected an address such as tcp://HOST:8786, got {scheduler!r}")
            try:
                self.client = distributed.Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
            except Exception as exc:  # OSError, TimeoutError, ValueError of a malformed address
                raise ValueError(f"cannot reach the Dask scheduler at {scheduler} within {connect_timeout_s:g} s "
                                 f"({type(exc).__name__}: {exc}); start it (`dask scheduler`, then "
                                 f"`dask worker {scheduler} --nthreads 1`) or use --executor local") from None
        try:
            try:
                self.client.wait_for_workers(1, timeout=max(connect_timeout_s, 10.0 if self._cluster else 0.0))
            except Exception:
                raise ValueError(f"the Dask scheduler at {scheduler} has no workers; start some with "
                                 f"`dask worker {scheduler} --nthreads 1`") from None
            try:
                self.client.run(_check_worker, trial_fn)
            except Exception as exc:
                raise ValueError(f"the Dask workers cannot load the trial function {trial_fn!r} "
                                 f"({type(exc).__name__}: {exc}); install autoinsert (and the trial code) "
                                 "on every worker") from None
            nthreads = self.client.nthreads()
            self.threads_per_worker = max(nthreads.values(), default=1)
            self.capacity = max(1, len(nthreads))  # one trial at a time per worker process (worker.run_one)
        except BaseException:
            self.close(abort=True)
            raise

    @property
    def window(self) -> int:
        return max(32, 8 * self.capacity)  # a scheduler round trip is milliseconds: queue more per worker

    def submit(self, spec: TrialSpec) -> Any:
        fut = self.client.submit(run_one, self.trial_fn, spec, pure=False)
        fut.add_done_callback(self._done.put)  # results stream back as they finish
        return fut

    def wait(self, futures: set[Any], timeout: float) -> tuple[set[Any], set[Any]]:
        done: set[Any] = set()
        try:
            first = self._done.get(timeout=timeout)
        except queue.Empty:
            return done, set(futures)
        for f in [first, *iter_nowait(self._done)]:
            if f in futures:
                done.add(f)
        return done, set(futures) - done

    def result(self, future: Any) -> tuple[TrialResult, str | None]:
        try:
            return future.result()  # type: ignore[no-any-return]
        except Exception as exc:
            raise CampaignError(f"a Dask task failed ({type(exc).__name__}: {exc}); the finished trials are "
                                "stored, rerun the same command to resume") from exc

    def cancel(self, futures: Iterable[Any]) -> set[Any]:
        fs = list(futures)
        finished = {f for f in fs if f.done()}
        rest = [f for f in fs if f not in finished]
        if rest:
            self.client.cancel(rest)
        return finished

    def close(self, *, abort: bool = False) -> None:
        try:
            self.client.close(timeout=10)
        except Exception:
            pass
        if self._cluster is not None:
            try:
                self._cluster.close(timeout=10)
            except Exception:
                pass
            self._cluster = None

    def describe(self) -> str:
        where = self.scheduler or "a LocalCluster"
        text = f"Dask on {where}, {self.capacity} worker process{'es' if self.capacity != 1 else ''}"
        if self.threads_per_worker > 1:
            text += (f" (workers have {self.threads_per_worker} threads but run one trial at a time; "
                     "start them with --nthreads 1 and --nworkers per core)")
        return text


def make_executor(kind: str, trial_fn: str, *, workers: int | None = None, scheduler: str | None = None,
                  connect_timeout_s: float = 5.0) -> TrialExecutor:
    """The executor ``kind`` (``local`` or ``dask``)."""
    if kind == "local":
        if scheduler is not None:
            raise ValueError("--scheduler is for --executor dask")
        return LocalExecutor(trial_fn, default_workers() if workers is None else workers)
    if kind == "dask":
        return DaskExecutor(trial_fn, scheduler, workers=workers, connect_timeout_s=connect_timeout_s)
    raise ValueError(f"--executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")
