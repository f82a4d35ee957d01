"""Campaign statistics: Wilson score intervals, summaries, binned success rates."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Iterable, Sequence

from .spec import FAILURE_MODES, TrialResult

__all__ = ["Z95", "binned_success", "summarize", "wilson_interval"]

#: Two-sided 95 % standard normal quantile.
Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; ``(0, 1)`` for ``n == 0``."""
    if isinstance(n, bool) or n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson_interval: expected 0 <= successes <= n, got successes={successes!r}, n={n!r}")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    if successes == 0:
        lo = 0.0
    if successes == n:
        hi = 1.0
    return (lo, hi)


def summarize(results: Iterable[TrialResult]) -> dict[str, Any]:
    """``n``, ``successes``, ``success_rate``, ``wilson95``, ``failure_modes`` (failed trials by mode),
    ``peak_force_max_n``, ``force_limit_n`` (largest limit seen), ``sim_time_mean_s`` of the successes,
    ``trial_wall_s`` (the trials' own wall time, summed) and ``trials_per_hour_per_core`` (a trial runs on one
    core for its wall time: what one core of the machines that ran them gives, to size a cluster by; None
    without trials)."""
    n = succ = 0
    modes: Counter[str] = Counter()
    peak = limit = wall = 0.0
    t_ok: list[float] = []
    for r in results:
        n += 1
        if r.success:
            succ += 1
            t_ok.append(r.sim_time_s)
        else:
            modes[r.failure_mode or "fault"] += 1
        peak = max(peak, r.peak_force_n)
        limit = max(limit, r.force_limit_n)
        wall += r.wall_time_s
    lo, hi = wilson_interval(succ, n)
    return {
        "n": n,
        "successes": succ,
        "success_rate": succ / n if n else None,
        "wilson95": [lo, hi],
        "failure_modes": {m: modes[m] for m in FAILURE_MODES if modes[m]},
        "peak_force_max_n": peak,
        "force_limit_n": limit,
        "sim_time_mean_s": sum(t_ok) / len(t_ok) if t_ok else None,
        "trial_wall_s": wall,
        "trials_per_hour_per_core": 3600.0 * n / wall if wall > 0 else None,
    }


def binned_success(values: Sequence[float], successes: Sequence[bool], bins: int = 8,
                   upper: float | None = None) -> list[dict[str, float]]:
    """Success rate of ``successes`` binned on ``values`` (equal-width bins from 0 to ``upper``).

    Each bin: ``lo``, ``hi``, ``centre``, ``n``, ``successes``, ``rate`` (NaN when empty),
    ``wilson_lo``, ``wilson_hi``. The last bin includes ``upper``.
    """
    if len(values) != len(successes):
        raise ValueError("binned_success: values and successes differ in length")
    if bins < 1:
        raise ValueError(f"binned_success: expected at least one bin, got {bins}")
    top = upper if upper is not None else (max(values) if len(values) else 0.0)
    if not (top > 0):
        top = 1.0
    width = top / bins
    counts = [[0, 0] for _ in range(bins)]
    for v, s in zip(values, successes):
        k = min(bins - 1, max(0, int(v / width)))
        counts[k][0] += 1
        counts[k][1] += int(bool(s))
    out = []
    for k, (m, s) in enumerate(counts):
        lo, hi = wilson_interval(s, m)
        out.append({"lo": k * width, "hi": (k + 1) * width, "centre": (k + 0.5) * width, "n": m, "successes": s,
                    "rate": s / m if m else float("nan"), "wilson_lo": lo, "wilson_hi": hi})
    return out
