"""``autoinsert report``: PNG plots of a trial store and an index.html that shows them.

Plots (one series per campaign):

- ``success_vs_misalignment.png``: success rate against the magnitude of the
  initial misalignment, one panel per axis, binned, with Wilson 95 % intervals;
- ``success_vs_clearance.png``: success rate against receptacle clearance;
- ``failure_modes.png``: failed trials counted by failure mode;
- ``insertion_time.png``: histogram of the simulated insertion time of the
  successful trials;
- ``peak_force.png``: distribution of the peak contact force, with the force
  limit marked.

``index.html`` is self-contained (inline style, images by relative path) and
holds the summary table comparing the campaigns (trees) in the store, and each
campaign's sweep points. matplotlib is imported only here, drawing through
its Agg canvas without pyplot, so no global backend is changed.
"""

from __future__ import annotations

import html
import json
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from .fault_table import fault_table
from .spec import AXES, FAILURE_MODES
from .stats import binned_success, summarize, wilson_interval
from .store import CampaignRow, StoreError, TrialRow, TrialStore

__all__ = ["PLOTS", "write_report"]

#: The PNG files a report holds, in the order index.html shows them, with captions.
PLOTS: tuple[tuple[str, str], ...] = (
    ("success_vs_misalignment.png", "Success rate against initial misalignment magnitude, per axis "
                                    "(binned; bars are Wilson 95 % intervals)"),
    ("success_vs_clearance.png", "Success rate against receptacle clearance (Wilson 95 % intervals)"),
    ("failure_modes.png", "Failed trials by failure mode"),
    ("insertion_time.png", "Simulated insertion time of the successful trials"),
    ("peak_force.png", "Peak contact force of all trials against the force limit"),
)
_UNIT = {"x": ("mm", 1e3), "y": ("mm", 1e3), "z": ("mm", 1e3),
         "roll": ("deg", 180 / math.pi), "pitch": ("deg", 180 / math.pi), "yaw": ("deg", 180 / math.pi)}


@dataclass
class _Campaign:
    row: CampaignRow
    trials: list[TrialRow]

    @property
    def label(self) -> str:
        return f"#{self.row.id} {self.row.tree} ({self.row.sim})"


def _figure(w: float, h: float):
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise ValueError("autoinsert report needs matplotlib: pip install matplotlib") from None
    return Figure(figsize=(w, h), dpi=100, layout="constrained")


def _errbars(rates: Sequence[float], los: Sequence[float], his: Sequence[float]) -> list[list[float]]:
    return [[max(0.0, r - lo) for r, lo in zip(rates, los)], [max(0.0, hi - r) for r, hi in zip(rates, his)]]


def _plot_misalignment(camps: list[_Campaign], bins: int, path: Path) -> None:
    fig = _figure(12, 7)
    axs = fig.subplots(2, 3, sharey=True)
    for j, axis in enumerate(AXES):
        ax = axs.flat[j]
        unit, scale = _UNIT[axis]
        values = {c.row.id: [abs(t.spec.misalign[j]) * scale for t in c.trials] for c in camps}
        top = max((max(v) for v in values.values() if v), default=0.0)
        if not top > 0:
            ax.text(0.5, 0.5, "not varied", ha="center", va="center", transform=ax.transAxes, color="grey")
        else:
            for k, c in enumerate(camps):
                b = [x for x in binned_success(values[c.row.id], [t.result.success for t in c.trials], bins, top)
                     if x["n"]]
                if not b:
                    continue
                offset = (k - (len(camps) - 1) / 2) * 0.12 * top / bins  # keep overlapping bars apart
                rates = [x["rate"] for x in b]
                ax.errorbar([x["centre"] + offset for x in b], rates,
                            yerr=_errbars(rates, [x["wilson_lo"] for x in b], [x["wilson_hi"] for x in b]),
                            marker="o", ms=4, capsize=3, label=c.label)
            ax.set_xlim(0, top * 1.02)
        ax.set_xlabel(f"|d{axis}| [{unit}]")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        if j % 3 == 0:
            ax.set_ylabel("success rate")
    axs.flat[0].legend(fontsize=8, loc="lower left")
    fig.suptitle("Success against initial misalignment")
    fig.savefig(path)


def _plot_clearance(camps: list[_Campaign], path: Path) -> None:
    fig = _figure(7, 4.5)
    ax = fig.subplots()
    for c in camps:
        by_c: dict[float, list[bool]] = defaultdict(list)
        for t in c.trials:
            by_c[round(t.spec.clearance_m * 1e3, 9)].append(t.result.success)
        xs = sorted(by_c)
        rates, los, his = [], [], []
        for x in xs:
            s, n = sum(by_c[x]), len(by_c[x])
            lo, hi = wilson_interval(s, n)
            rates.append(s / n)
            los.append(lo)
            his.append(hi)
        ax.errorbar(xs, rates, yerr=_errbars(rates, los, his), marker="o", capsize=4, label=c.label)
    ax.set_xlabel("clearance per axis [mm]")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Success against clearance")
    fig.savefig(path)


def _plot_failures(camps: list[_Campaign], path: Path) -> None:
    fig = _figure(8, 4.5)
    ax = fig.subplots()
    counts = {c.row.id: {m: sum(1 for t in c.trials if t.result.failure_mode == m) for m in FAILURE_MODES}
              for c in camps}
    modes = [m for m in FAILURE_MODES if any(counts[c.row.id][m] for c in camps)]
    if not modes:
        ax.text(0.5, 0.5, "no failed trials", ha="center", va="center", transform=ax.transAxes)
        ax.set_xticks([])
    else:
        w = 0.8 / len(camps)
        for k, c in enumerate(camps):
            xs = [i + (k - (len(camps) - 1) / 2) * w for i in range(len(modes))]
            ax.bar(xs, [counts[c.row.id][m] for m in modes], width=w, label=c.label)
        ax.set_xticks(range(len(modes)), modes)
        ax.legend(fontsize=8)
    ax.set_ylabel("failed trials")
    ax.set_title("Failure modes")
    ax.grid(axis="y", alpha=0.3)
    fig.savefig(path)


def _plot_hist(camps: list[_Campaign], path: Path, *, value, xlabel: str, title: str, only_success: bool,
               limits: bool) -> None:
    fig = _figure(7, 4.5)
    ax = fig.subplots()
    data = {c.row.id: [value(t) for t in c.trials if (t.result.success or not only_success)] for c in camps}
    allv = [v for vs in data.values() for v in vs]
    if not allv:
        ax.text(0.5, 0.5, "no successful trials" if only_success else "no trials", ha="center", va="center",
                transform=ax.transAxes)
    else:
        lo, hi = min(allv), max(allv)
        lim_vals = sorted({t.result.force_limit_n for c in camps for t in c.trials if t.result.force_limit_n > 0}) \
            if limits else []
        if lim_vals:
            hi = max(hi, max(lim_vals))
        if hi <= lo:
            hi = lo + 1.0
        edges = [lo + (hi - lo) * i / 30 for i in range(31)]
        for c in camps:
            if data[c.row.id]:
                ax.hist(data[c.row.id], bins=edges, histtype="step", linewidth=1.5, label=c.label)
        for L in lim_vals:
            ax.axvline(L, color="red", linestyle="--", linewidth=1.2, label=f"force limit {L:g} N")
        ax.legend(fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("trials")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.savefig(path)


def _fmt_rate(s: dict[str, Any]) -> str:
    if s["success_rate"] is None:
        return "n/a"
    lo, hi = s["wilson95"]
    return f"{100 * s['success_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def _fault_html(c: _Campaign) -> str:
    """The campaign's fault table: per kind, detected fraction, latency, peak true force after, unsafe."""
    e = html.escape
    out = [f"<h3>{e(c.label)}: injected faults</h3><table><tr><th>fault</th><th>trials</th><th>injected</th>"
           "<th>detected</th><th>latency p50 / p99 / max [ticks]</th><th>peak true force after [N]</th>"
           "<th>unsafe</th><th>endings</th><th>detected by</th></tr>"]
    for kind, f in fault_table(t.fault_json for t in c.trials).items():
        frac = "n/a" if f["detected_fraction"] is None else f"{f['detected']} ({100 * f['detected_fraction']:.0f} %)"
        lat = "-" if f["latency_ticks_p50"] is None else \
            f"{f['latency_ticks_p50']:g} / {f['latency_ticks_p99']:g} / {f['latency_ticks_max']}"
        out.append("<tr>" + "".join(f"<td>{e(str(v))}</td>" for v in (
            kind, f["trials"], f["injected"], frac, lat, f"{f['peak_force_after_n']:.0f}", f["unsafe"],
            ", ".join(f"{k} {n}" for k, n in f["endings"].items()),
            ", ".join(f"{k} {n}" for k, n in f["detected_by"].items()))) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _html(camps: list[_Campaign], summaries: dict[int, dict[str, Any]], store: Path) -> str:
    e = html.escape
    rows = []
    for c in camps:
        s = summaries[c.row.id]
        ident = json.loads(c.row.config_json)
        fm = ", ".join(f"{m} {n}" for m, n in s["failure_modes"].items()) or "none"
        t = "n/a" if s["sim_time_mean_s"] is None else f"{s['sim_time_mean_s']:.2f}"
        mis = ident.get("misalignment", {})
        bounds = mis.get("bounds", {})
        mis_txt = ", ".join(f"{a}={bounds[a] * _UNIT[a][1]:g}{_UNIT[a][0]}" for a in AXES if a in bounds)
        rows.append(
            "<tr>" + "".join(f"<td>{e(str(v))}</td>" for v in (
                c.row.id, c.row.tree, c.row.sim, f"{s['successes']} / {s['n']}", _fmt_rate(s), fm, t,
                f"{s['peak_force_max_n']:.0f} / {s['force_limit_n']:.0f}",
                "n/a" if s["trials_per_hour_per_core"] is None else f"{s['trials_per_hour_per_core']:.0f}",
                f"{mis.get('distribution', '?')}: {mis_txt}",
                json.dumps(ident.get("config", {}), sort_keys=True) + (
                    " sweep " + json.dumps(ident["sweep"]) if ident.get("sweep") else ""), c.row.seed, c.row.project_version, c.row.created,
                c.row.config_hash)) + "</tr>")
    points = []
    for c in camps:
        by_p: dict[int, list[TrialRow]] = defaultdict(list)
        for t in c.trials:
            by_p[t.point].append(t)
        if len(by_p) < 2:
            continue
        points.append(f"<h3>{e(c.label)}: sweep points</h3><table><tr><th>point</th><th>clearance [mm]</th>"
                      "<th>tree parameters</th><th>inserted</th><th>success (Wilson 95 %)</th></tr>")
        for k in sorted(by_p):
            s = summarize(t.result for t in by_p[k])
            first = by_p[k][0].spec
            points.append("<tr>" + "".join(f"<td>{e(str(v))}</td>" for v in (
                k, f"{first.clearance_m * 1e3:g}", first.config_json, f"{s['successes']} / {s['n']}",
                _fmt_rate(s))) + "</tr>")
        points.append("</table>")
    points.extend(_fault_html(c) for c in camps if any(t.fault_json for t in c.trials))
    figs = "\n".join(f'<figure><img src="{e(name)}" alt="{e(cap)}"><figcaption>{e(cap)}</figcaption></figure>'
                     for name, cap in PLOTS)
    head = ("<tr><th>campaign</th><th>tree</th><th>sim</th><th>inserted</th><th>success (Wilson 95 %)</th>"
            "<th>failure modes</th><th>mean insertion time [s]</th><th>peak force max / limit [N]</th>"
            "<th>trials per hour per core</th>"
            "<th>misalignment</th><th>tree parameters</th><th>seed</th><th>version</th><th>created</th><th>config hash</th></tr>")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>autoinsert trials report</title>
<style>
body {{ font-family: sans-serif; margin: 2em; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }}
th, td {{ border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: left; }}
th {{ background: #eee; }}
figure {{ margin: 2em 0; }} img {{ max-width: 100%; border: 1px solid #ddd; }}
figcaption {{ color: #555; font-size: 0.9em; }}
</style></head><body>
<h1>Insertion trials</h1>
<p>Store <code>{e(str(store))}</code>: {len(camps)} campaign{'s' if len(camps) != 1 else ''},
{sum(len(c.trials) for c in camps)} finished trials.</p>
<h2>Summary</h2>
<table>{head}
{chr(10).join(rows)}
</table>
{''.join(points)}
<h2>Plots</h2>
{figs}
</body></html>
"""


def write_report(store_path: str | Path, output: str | Path, *, campaigns: Sequence[int] | None = None,
                 bins: int = 8) -> dict[str, Any]:
    """Write the plots and index.html of the store's campaigns (all, or ``campaigns``) into ``output``.

    Returns ``{"output", "index", "files", "campaigns": [summary per campaign]}``.
    The store is opened read-only.
    """
    store_p = Path(store_path)
    with TrialStore.open(store_p, readonly=True) as st:
        rows = st.campaigns()
        if campaigns:
            known = {r.id for r in rows}
            missing = [c for c in campaigns if c not in known]
            if missing:
                raise StoreError(f"store {str(store_p)!r} has no campaign {missing[0]} "
                                 f"(it has {', '.join(map(str, sorted(known))) or 'none'})")
            rows = [r for r in rows if r.id in set(campaigns)]
        camps = [_Campaign(r, list(st.trials(r.id))) for r in rows]
    camps = [c for c in camps if c.trials]
    if not camps:
        raise StoreError(f"store {str(store_p)!r} holds no finished trials to report")
    _figure(1, 1)  # matplotlib present, before any directory is made
    out = Path(output)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create report directory {str(out)!r}: {exc.strerror or exc}") from None
    _plot_misalignment(camps, bins, out / PLOTS[0][0])
    _plot_clearance(camps, out / PLOTS[1][0])
    _plot_failures(camps, out / PLOTS[2][0])
    _plot_hist(camps, out / PLOTS[3][0], value=lambda t: t.result.sim_time_s, xlabel="simulated insertion time [s]",
               title="Insertion time (successful trials)", only_success=True, limits=False)
    _plot_hist(camps, out / PLOTS[4][0], value=lambda t: t.result.peak_force_n, xlabel="peak contact force [N]",
               title="Peak force", only_success=False, limits=True)
    summaries = {c.row.id: summarize(t.result for t in c.trials) for c in camps}
    for c in camps:
        if any(t.fault_json for t in c.trials):
            summaries[c.row.id]["faults"] = fault_table(t.fault_json for t in c.trials)
    index = out / "index.html"
    index.write_text(_html(camps, summaries, store_p), encoding="utf-8")
    return {
        "output": str(out),
        "index": str(index),
        "files": [str(out / name) for name, _ in PLOTS] + [str(index)],
        "campaigns": [dict(summaries[c.row.id], campaign_id=c.row.id, tree=c.row.tree, sim=c.row.sim)
                      for c in camps],
    }
