"""The fixed-period control loop: absolute deadlines on the monotonic clock, no GC inside, statistics.

The thesis ran its controller from a 2 kHz-divided ISA timer interrupt
(IRQ7); here :meth:`RtLoop.wait` sleeps until the next release time
``t0 + k * period`` (absolute, so errors never accumulate), sleeping coarse
and spinning the last ``spin_s`` for a precise wake-up.

- *Garbage collection* is kept out of the loop: at :meth:`RtLoop.start` the
  heap is collected and frozen and the automatic collector disabled; with
  ``gc_mode="slack"`` a young-generation collection runs only when a tick
  ends with at least ``gc_slack_s`` to spare, every ``gc_every`` ticks. The
  previous collector state is restored by :meth:`RtLoop.stop`.
- *SCHED_FIFO*: with ``fifo_priority`` the loop's thread asks for the
  real-time FIFO policy; where that is not permitted (no CAP_SYS_NICE, no
  RLIMIT_RTPRIO) it runs on, and :attr:`LoopStats.sched` says so.
- *Statistics* (:class:`LoopStats`): wake-up jitter (wake minus release
  time), busy time per tick (wake to the next :meth:`wait`), deadline misses
  (count and worst lateness). A tick *misses* its deadline when it starts more
  than ``late_limit_s`` after its release time (default half the period:
  the previous tick's valve command has then run 50 % longer than meant);
  releases that passed entirely are skipped (the grid stays) and counted in
  :attr:`LoopStats.skipped`.
"""

from __future__ import annotations

import gc
import math
import os
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["RtLoop", "LoopStats", "TickTiming", "percentile_ms"]


@dataclass(frozen=True)
class TickTiming:
    """One release of the loop."""

    index: int  # release number since start (skipped releases count)
    release_s: float  # the release time this tick belongs to (monotonic clock)
    woke_s: float
    late_s: float  # woke - release
    missed: bool  # started later than the limit


@dataclass(frozen=True)
class LoopStats:
    period_s: float
    ticks: int
    deadline_misses: int
    skipped: int
    worst_late_s: float
    jitter_p50_s: float
    jitter_p99_s: float
    jitter_max_s: float
    busy_p50_s: float
    busy_p99_s: float
    busy_max_s: float
    sched: str
    gc: str

    def as_dict(self) -> dict[str, object]:
        ms = lambda v: round(v * 1e3, 4)  # noqa: E731
        return {
            "period_ms": ms(self.period_s),
            "ticks": self.ticks,
            "deadline_misses": self.deadline_misses,
            "skipped_releases": self.skipped,
            "worst_late_ms": ms(self.worst_late_s),
            "jitter_ms_p50": ms(self.jitter_p50_s),
            "jitter_ms_p99": ms(self.jitter_p99_s),
            "jitter_ms_max": ms(self.jitter_max_s),
            "busy_ms_p50": ms(self.busy_p50_s),
            "busy_ms_p99": ms(self.busy_p99_s),
            "busy_ms_max": ms(self.busy_max_s),
            "sched": self.sched,
            "gc": self.gc,
        }


def percentile_ms(samples: np.ndarray, q: float) -> float:
    return float(np.percentile(samples, q)) * 1e3 if samples.size else 0.0


class _Ring:
    """A fixed-size sample buffer (no allocation per tick); keeps the last ``n`` samples."""

    def __init__(self, n: int) -> None:
        self.buf = np.zeros(n)
        self.i = 0
        self.count = 0
        self.max = 0.0

    def push(self, v: float) -> None:
        self.buf[self.i] = v
        self.i = (self.i + 1) % self.buf.size
        self.count += 1
        if v > self.max:
            self.max = v

    def values(self) -> np.ndarray:
        return self.buf[: min(self.count, self.buf.size)]

    def pct(self, q: float) -> float:
        v = self.values()
        return float(np.percentile(v, q)) if v.size else 0.0

    def clear(self) -> None:
        self.i = self.count = 0
        self.max = 0.0


class RtLoop:
    """Fixed-period releases on ``time.monotonic`` with absolute deadlines."""

    def __init__(
        self,
        period_s: float = 0.01,
        *,
        late_limit_s: float | None = None,
        spin_s: float = 2e-4,
        gc_mode: str = "slack",
        gc_slack_s: float = 4e-3,
        gc_every: int = 50,
        fifo_priority: int | None = None,
        history: int = 1 << 16,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"RtLoop.period_s: expected a period > 0 s, got {period_s!r}")
        if gc_mode not in ("slack", "off", "normal"):
            raise ValueError(f"RtLoop.gc_mode: expected 'slack', 'off' or 'normal', got {gc_mode!r}")
        self.period_s = float(period_s)
        self.late_limit_s = float(late_limit_s) if late_limit_s is not None else 0.5 * self.period_s
        if not 0 <= self.late_limit_s < self.period_s:
            raise ValueError(f"RtLoop.late_limit_s: expected 0 <= limit < the period, got {late_limit_s!r}")
        self.spin_s = float(spin_s)
        self.gc_mode = gc_mode
        self.gc_slack_s = float(gc_slack_s)
        self.gc_every = int(gc_every)
        self.fifo_priority = fifo_priority
        self._clock = clock
        self._sleep = sleep
        self._jitter = _Ring(history)
        self._busy = _Ring(history)
        self.running = False
        self.sched = "SCHED_OTHER"
        self._gc_was_enabled: bool | None = None
        self._old_sched: tuple[int, int] | None = None
        self._reset_counts()

    def _reset_counts(self) -> None:
        self.ticks = 0
        self.misses = 0
        self.skipped = 0
        self.worst_late_s = 0.0
        self._jitter.clear()
        self._busy.clear()
        self._since_gc = 0
        self.gc_runs = 0

    # -- lifecycle --------------------------------------------------------------------------
    def start(self) -> TickTiming:
        """Arm the loop: release 0 is now. GC frozen and disabled, SCHED_FIFO asked for if configured."""
        if not self.running:
            self._enter_rt()
        self.running = True
        self._reset_counts()
        now = self._clock()
        self._t0 = now
        self._index = 0
        self._woke = now
        return TickTiming(0, now, now, 0.0, False)

    def rearm(self) -> TickTiming:
        """Restart the release grid at now (after a deliberate pause); statistics are kept."""
        if not self.running:
            return self.start()
        now = self._clock()
        self._t0 = now
        self._index = 0
        self._woke = now
        return TickTiming(0, now, now, 0.0, False)

    def stop(self) -> None:
        if self.running:
            self._leave_rt()
        self.running = False

    def _enter_rt(self) -> None:
        if self.gc_mode != "normal":
            self._gc_was_enabled = gc.isenabled()
            gc.collect()
            gc.freeze()
            gc.disable()
        if self.fifo_priority is not None:
            try:
                self._old_sched = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
                prio = min(max(int(self.fifo_priority), os.sched_get_priority_min(os.SCHED_FIFO)),
                           os.sched_get_priority_max(os.SCHED_FIFO))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
                self.sched = f"SCHED_FIFO {prio}"
            except (AttributeError, PermissionError, OSError) as exc:
                self._old_sched = None
                reason = "not permitted" if isinstance(exc, PermissionError) else str(exc)
                self.sched = f"SCHED_OTHER (SCHED_FIFO {reason})"

    def _leave_rt(self) -> None:
        if self._gc_was_enabled is not None:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_was_enabled = None
        if self._old_sched is not None:
            try:
                policy, prio = self._old_sched
                os.sched_setscheduler(0, policy, os.sched_param(prio))
            except OSError:
                pass
            self._old_sched = None
            self.sched = "SCHED_OTHER"

    # -- the loop ---------------------------------------------------------------------------
    def wait(self) -> TickTiming:
        """Sleep until the next release and return its timing (starts the loop on first use)."""
        if not self.running:
            return self.start()
        clock = self._clock
        entry = clock()
        self._busy.push(entry - self._woke)
        self._index += 1
        release = self._t0 + self._index * self.period_s
        if entry < release and self.gc_mode == "slack":
            self._since_gc += 1
            if self._since_gc >= self.gc_every and release - entry > self.gc_slack_s:
                gc.collect(0)
                self._since_gc = 0
                self.gc_runs += 1
                entry = clock()
        remaining = release - entry
        if remaining > self.spin_s:
            self._sleep(remaining - self.spin_s)
        now = clock()
        while now < release:
            now = clock()
        late = now - release
        missed = late > self.late_limit_s
        timing = TickTiming(self._index, release, now, late, missed)
        if missed:
            self.misses += 1
            self.worst_late_s = max(self.worst_late_s, late)
            skip = int(late // self.period_s)
            if skip:
                self.skipped += skip
                self._index += skip  # the grid stays: the next release is the next future one
        self._jitter.push(late)
        self.ticks += 1
        self._woke = now
        return timing

    @property
    def stats(self) -> LoopStats:
        gc_desc = {"slack": f"disabled in the loop; gen-0 collections in slack ({self.gc_runs})",
                   "off": "disabled in the loop", "normal": "automatic"}[self.gc_mode]
        return LoopStats(
            period_s=self.period_s,
            ticks=self.ticks,
            deadline_misses=self.misses,
            skipped=self.skipped,
            worst_late_s=self.worst_late_s,
            jitter_p50_s=self._jitter.pct(50),
            jitter_p99_s=self._jitter.pct(99),
            jitter_max_s=self._jitter.max,
            busy_p50_s=self._busy.pct(50),
            busy_p99_s=self._busy.pct(99),
            busy_max_s=self._busy.max,
            sched=self.sched,
            gc=gc_desc,
        )

    def __enter__(self) -> "RtLoop":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
