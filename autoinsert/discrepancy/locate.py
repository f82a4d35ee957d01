"""Where a residual concentrates, in the user's terms: which joint angles, payload, workspace region, channels.

For every candidate feature the rows are split into bins (five quantile bins
of a continuous feature, or one per payload) and a one-way analysis of
variance of each row's whitened RMS residual tells how much of its spread the
feature explains (eta squared) and whether that is more than chance (F-test).
Significant features are described with their bins' RMS residuals against the
noise floor, in millimetres for pose logs and in sigmas for wrench logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import stats

__all__ = ["Feature", "locate", "channel_summary", "mean_summary"]


@dataclass(frozen=True)
class Feature:
    name: str  # "q3", "payload", "reach", ...
    label: str  # "q3 (elbow pitch)"
    values: np.ndarray  # (N,) numbers or strings
    categorical: bool = False
    fmt: Callable[[float], str] = lambda v: f"{v:.3g}"


def _bins(f: Feature, nbins: int) -> list[np.ndarray]:
    if f.categorical:
        return [np.flatnonzero(f.values == c) for c in sorted(set(f.values.tolist()))]
    v = np.asarray(f.values, dtype=float)
    if np.ptp(v) <= 1e-12:
        return [np.arange(len(v))]
    order = np.argsort(v, kind="stable")
    return [b for b in np.array_split(order, nbins) if len(b)]


def _anova(score: np.ndarray, groups: list[np.ndarray]) -> tuple[float, float]:
    groups = [g for g in groups if len(g)]
    if len(groups) < 2:
        return 0.0, 1.0
    mean = score.mean()
    ss_tot = float(((score - mean) ** 2).sum())
    ss_b = float(sum(len(g) * (score[g].mean() - mean) ** 2 for g in groups))
    if ss_tot <= 0:
        return 0.0, 1.0
    k, n = len(groups), len(score)
    F = (ss_b / (k - 1)) / max((ss_tot - ss_b) / max(n - k, 1), 1e-300)
    return ss_b / ss_tot, float(stats.f.sf(F, k - 1, max(n - k, 1)))


def locate(features: Sequence[Feature], score: np.ndarray, magnitude: np.ndarray, floor_sq: np.ndarray,
           unit: Callable[[float], str], *, nbins: int = 5, p_max: float = 1e-3, min_eta2: float = 0.05,
           min_spread: float = 1.5, limit: int = 4) -> list[dict]:
    """Features along which the residual concentrates, most telling first.

    ``score`` (N,) each row's whitened RMS residual (about 1 under noise), ``magnitude`` (N,) the row's
    squared residual in report units, ``floor_sq`` (N,) its expected value under noise, ``unit``
    formats an RMS in report units.
    """
    found = []
    for f in features:
        groups = _bins(f, nbins)
        eta2, p = _anova(score, groups)
        if p > p_max or eta2 < min_eta2:
            continue
        rms = [float(np.sqrt(magnitude[g].mean())) for g in groups]
        flo = [float(np.sqrt(floor_sq[g].mean())) for g in groups]
        # the excess over the floor must differ between bins, not just be significant
        excess = [math.sqrt(max(r * r - fl * fl, 0.0)) for r, fl in zip(rms, flo)]
        if max(excess) < min_spread * max(min(excess), 1e-300) and max(excess) - min(excess) < 0.5 * float(np.mean(flo)):
            continue
        found.append((eta2, p, f, groups, rms, flo))
    found.sort(key=lambda t: -t[0])
    out = []
    for eta2, p, f, groups, rms, flo in found[:limit]:
        out.append({
            "feature": f.name,
            "statistic": f"eta^2 = {eta2:.2f} (ANOVA over {len(groups)} {'groups' if f.categorical else 'quantile bins'}, p = {p:.1e})",
            "detail": _describe(f, groups, rms, flo, unit),
        })
    return out


def _describe(f: Feature, groups: list[np.ndarray], rms: list[float], flo: list[float], unit: Callable[[float], str]) -> str:
    if f.categorical:
        cats = [str(f.values[g[0]]) for g in groups]
        order = np.argsort(rms)[::-1]
        parts = [f"{cats[i]} {unit(rms[i])}" for i in order]
        worst = cats[order[0]]
        return f"residual depends on the {f.label}: largest with {worst} (" + ", ".join(parts) + f"; noise floor {unit(float(np.mean(flo)))})"
    v = np.asarray(f.values, dtype=float)
    centre = [float(np.median(v[g])) for g in groups]
    lo_edge, hi_edge = float(v[groups[0]].min()), float(v[groups[-1]].max())
    imax, imin = int(np.argmax(rms)), int(np.argmin(rms))
    at = lambda i: f"{unit(rms[i])} at {f.name} ≈ {f.fmt(centre[i])}"  # noqa: E731
    floor = f"noise floor {unit(float(np.mean(flo)))}"
    span = f"{f.label} over {f.fmt(lo_edge)} to {f.fmt(hi_edge)}"
    last = len(rms) - 1
    if imax == last and imin == 0:
        return f"residual grows with {f.label}: {at(0)} to {at(imax)} ({floor}; {span})"
    if imax == 0 and imin == last:
        return f"residual largest at low {f.label}: {at(0)}, falling to {at(last)} ({floor}; {span})"
    if 0 < imin < last and imax in (0, last):
        return (f"residual smallest near {f.name} ≈ {f.fmt(centre[imin])} ({unit(rms[imin])}) and larger towards both ends "
                f"({at(0)}, {at(last)}; {floor})")
    return f"residual peaks at {f.name} ≈ {f.fmt(centre[imax])} ({unit(rms[imax])}; ends {unit(rms[0])} and {unit(rms[-1])}; {floor})"


def channel_summary(names: Sequence[str], r: np.ndarray, var: np.ndarray, unit: Callable[[float], str], what: str,
                    plural: str, z_min: float = 5.0) -> dict | None:
    """Which axes or channels carry the disagreement: chi-square excess per component (z > ``z_min``).

    ``r`` (N, d) residuals and ``var`` (N, d) their noise variances, in display units.
    """
    n = r.shape[0]
    rms = np.sqrt(np.mean(r**2, axis=0))
    floor = np.sqrt(np.mean(var, axis=0))
    z = (np.sum(r**2 / var, axis=0) - n) / math.sqrt(2.0 * n)
    ratio = rms / np.maximum(floor, 1e-300)
    hot = [int(i) for i in np.argsort(ratio)[::-1] if z[i] > z_min]
    if not hot:
        return None
    cold = [i for i in range(len(names)) if i not in hot]
    parts = ", ".join(f"{names[i]} {unit(rms[i])} (floor {unit(floor[i])})" for i in hot)
    if not cold:
        detail = f"every {what} is above its noise floor: {parts}"
    else:
        rest = ", ".join(f"{names[i]} {unit(rms[i])} (floor {unit(floor[i])})" for i in cold)
        detail = (f"mostly in {plural if len(hot) > 1 else 'the ' + what} {', '.join(names[i] for i in hot)}: {parts}; "
                  f"the others are at their floors: {rest}")
    return {"feature": what, "statistic": "RMS / floor: " + ", ".join(f"{nm} {q:.2f}" for nm, q in zip(names, ratio)),
            "detail": detail, "hot": [names[i] for i in hot]}


def mean_summary(names: Sequence[str], r: np.ndarray, var: np.ndarray, value: Callable[[int, float], str],
                 sentence: Callable[[str, str], str], what: str, z_min: float = 5.0) -> dict | None:
    """Components whose residual has a non-zero mean (a constant offset), |z| > ``z_min``."""
    n = r.shape[0]
    mean = r.mean(axis=0)
    z = mean / np.sqrt(np.mean(var, axis=0) / n)
    hot = [int(i) for i in np.argsort(-np.abs(z)) if abs(z[i]) > z_min]
    if not hot:
        return None
    return {"feature": what, "statistic": "mean / its standard error: " + ", ".join(f"{nm} {q:+.1f}" for nm, q in zip(names, z)),
            "detail": "; ".join(sentence(names[i], value(i, float(mean[i]))) for i in hot)}
