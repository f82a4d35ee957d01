"""Campaign progress on stderr: a redrawn bar with rate and ETA on a terminal, plain lines otherwise.

The rate is of this run's trials (resumed ones are counted as done from the
start but not in the rate).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``"1:02:03"``, ``"2:03"`` or ``"--:--"`` for unknown."""
    if not (seconds >= 0) or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Counts finished trials and shows it.

    ``tty`` defaults to whether ``stream`` is a terminal. On a terminal the bar
    is redrawn at most every ``min_interval_s``; otherwise a line is printed
    every ``line_interval_s`` seconds and at every tenth of the way.
    ``enabled=False`` shows nothing.
    """

    def __init__(self, total: int, *, done: int = 0, stream: TextIO | None = None, tty: bool | None = None,
                 enabled: bool = True, label: str = "trials", width: int = 28, min_interval_s: float = 0.1,
                 line_interval_s: float = 10.0, clock=time.monotonic) -> None:
        self.total = total
        self.done = done
        self.start_done = done
        self.failed = 0
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.enabled = enabled
        self.label = label
        self.width = width
        self.min_interval_s = min_interval_s
        self.line_interval_s = line_interval_s
        self._clock = clock
        self._t0 = clock()
        self._last_draw = -float("inf")
        self._last_decile = (10 * done) // total if total else 10
        self._drawn = False
        self._t_first: float | None = None  # first trial of this run finished (pool start-up excluded)
        self._shown_done = -1

    # -- numbers ---------------------------------------------------------------------------------------------
    @property
    def elapsed_s(self) -> float:
        return self._clock() - self._t0

    @property
    def rate(self) -> float:
        """Trials per second in this run, counted from its first finished trial (start-up excluded)."""
        ran = self.done - self.start_done
        if ran < 2 or self._t_first is None:
            el = self.elapsed_s
            return ran / el if el > 0 else 0.0
        el = self._clock() - self._t_first
        return (ran - 1) / el if el > 0 else 0.0

    @property
    def eta_s(self) -> float:
        r = self.rate
        return (self.total - self.done) / r if r > 0 else float("inf")

    # -- updates ---------------------------------------------------------------------------------------------
    def start(self, message: str | None = None) -> None:
        """Say what is starting (one plain line) and draw the empty bar."""
        if not self.enabled:
            return
        if message:
            self._line(message)
        self._show(force=True)

    def advance(self, success: bool = True) -> None:
        """One more trial finished."""
        self.done += 1
        if self._t_first is None:
            self._t_first = self._clock()
        if not success:
            self.failed += 1
        self._show()

    def tick(self) -> None:
        """Redraw if due (keeps the ETA moving while nothing finishes)."""
        self._show()

    def note(self, text: str) -> None:
        """A message on its own line (the bar is redrawn after it)."""
        if self.enabled:
            self._line(text)
            if self.tty:
                self._show(force=True)

    def finish(self, message: str | None = None) -> None:
        """Final state, then ``message`` on its own line."""
        if not self.enabled:
            return
        self._show(force=True)
        if self.tty and self._drawn:
            self.stream.write("\n")
            self._drawn = False
        if message:
            self._line(message)
        self.stream.flush()

    # -- drawing ---------------------------------------------------------------------------------------------
    def _text(self) -> str:
        pct = 100.0 * self.done / self.total if self.total else 100.0
        ok = self.done - self.failed - self.start_done
        return (f"{self.label} {self.done}/{self.total} ({pct:.0f}%), {self.rate:.1f}/s, "
                f"ETA {format_duration(self.eta_s) if self.done < self.total else '0:00'}, "
                f"this run {ok} ok / {self.failed} failed, {format_duration(self.elapsed_s)} elapsed")

    def _line(self, text: str) -> None:
        if self.tty and self._drawn:
            self.stream.write("\r\x1b[2K")
            self._drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def _show(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = self._clock()
        if self.tty:
            if not force and now - self._last_draw < self.min_interval_s and self.done < self.total:
                return
            frac = self.done / self.total if self.total else 1.0
            filled = int(round(frac * self.width))
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r\x1b[2K[{bar}] {self._text()}")
            self.stream.flush()
            self._drawn = True
            self._last_draw = now
        else:
            decile = (10 * self.done) // self.total if self.total else 10
            if force and self._shown_done == self.done:
                return
            if force or decile > self._last_decile or now - self._last_draw >= self.line_interval_s:
                self._shown_done = self.done
                self._last_decile = max(decile, self._last_decile)
                self._last_draw = now
                self.stream.write(self._text() + "\n")
                self.stream.flush()
