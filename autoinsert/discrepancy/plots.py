"""PNG figures of a discrepancy analysis (matplotlib, Agg backend).

- ``residual_vs_features.png``: each row's residual against the features
  where the disagreement lived, before and after the named effects, with the
  noise floor;
- ``residual_histogram.png``: whitened residuals before and after, against the
  standard normal density the noise model predicts;
- ``residual_per_axis.png`` / ``residual_per_channel.png``: RMS per axis or
  channel before and after, against each one's floor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_plots"]


def _save(fig: Any, path: Path) -> str:
    """Lay out, write (90 dpi) and close ``fig``; returns the path written."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def write_plots(directory: str | Path, data: dict[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(directory)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--plots {str(out_dir)!r} is a file, not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create the plot directory {str(out_dir)!r}: {exc.strerror}") from None
    kind = data["kind"]
    pose = kind == "pose"
    ylab = "3-D position residual [mm]" if pose else "RMS over channels of residual / σ"
    tounit = (lambda v: v * 1e3) if pose else (lambda v: v)
    written = []

    feats = {f.name: f for f in data["features"]}
    names = [n for n in data["located"] if n in feats]
    for n in data.get("located_after", []):
        if n in feats and n not in names:
            names.append(n)
    if not names:
        names = [f.name for f in data["features"][:3]]
    names = names[:4]
    mag_b = tounit(np.sqrt(data["row_mag"](data["r_before"])))
    mag_a = tounit(np.sqrt(data["row_mag"](data["r_after"])))
    floor_row = tounit(np.sqrt(data["row_floor"]))
    fig, axes = plt.subplots(len(names), 1, figsize=(7.5, 2.6 * len(names)), squeeze=False)
    for ax, n in zip(axes[:, 0], names):
        f = feats[n]
        if f.categorical:
            cats = sorted(set(f.values.tolist()))
            x = np.array([cats.index(v) for v in f.values], dtype=float)
            x = x + np.random.default_rng(0).uniform(-0.25, 0.25, len(x))
            ax.set_xticks(range(len(cats)), cats)
        else:
            x = np.asarray(f.values, dtype=float)
        ax.scatter(x, mag_b, s=5, color="tab:red", alpha=0.35, label="before (rows)")
        ax.scatter(x, mag_a, s=5, color="tab:blue", alpha=0.45, label=f"after: {data['after_label']} (rows)")
        if f.categorical:
            groups = [np.flatnonzero(np.round(x) == c) for c in range(len(cats))]
        else:
            groups = [g for g in np.array_split(np.argsort(x), 8) if len(g)]
        cx = [float(np.round(np.median(x[g]))) if f.categorical else float(np.median(x[g])) for g in groups]
        rms = lambda v, g: float(np.sqrt(np.mean(v[g] ** 2)))  # noqa: E731
        ax.plot(cx, [rms(mag_b, g) for g in groups], "o-", color="darkred", lw=1.5, ms=4, label="before, binned RMS")
        ax.plot(cx, [rms(mag_a, g) for g in groups], "o-", color="navy", lw=1.5, ms=4, label="after, binned RMS")
        ax.plot(cx, [rms(floor_row, g) for g in groups], "k--", lw=1.2, label="noise floor (RMS)")
        ax.set_xlabel(f.label)
        ax.set_ylabel(ylab, fontsize=8)
        ax.legend(fontsize=6, loc="upper right", ncol=2)
    axes[0, 0].set_title(f"{kind} log: residual where the disagreement lived (verdict: {data['verdict']})", fontsize=9)
    written.append(_save(fig, out_dir / "residual_vs_features.png"))

    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    wb, wa = data["w_before"].reshape(-1), data["w_after"].reshape(-1)
    lim = float(min(max(np.percentile(np.abs(wb), 99.5), 4.0), 50.0))
    bins = np.linspace(-lim, lim, 61)
    ax.hist(np.clip(wb, -lim, lim), bins=bins, density=True, alpha=0.45, color="tab:red", label="before")
    ax.hist(np.clip(wa, -lim, lim), bins=bins, density=True, alpha=0.55, color="tab:blue", label="after")
    xs = np.linspace(-lim, lim, 400)
    ax.plot(xs, np.exp(-xs**2 / 2) / np.sqrt(2 * np.pi), "k", lw=1.2, label="noise model N(0, 1)")
    ax.set_xlabel("whitened residual (residual / noise model)")
    ax.set_ylabel("density")
    ax.set_title(f"{kind} log: residuals against the noise model", fontsize=9)
    ax.legend(fontsize=7)
    written.append(_save(fig, out_dir / "residual_histogram.png"))

    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    ch = list(data["channel_names"])
    x = np.arange(len(ch))
    ax.bar(x - 0.2, tounit(np.asarray(data["per_ch_before"])), 0.4, color="tab:red", alpha=0.7, label="before")
    ax.bar(x + 0.2, tounit(np.asarray(data["per_ch_after"])), 0.4, color="tab:blue", alpha=0.7, label="after")
    ax.scatter(x, tounit(np.asarray(data["per_ch_floor"])), marker="_", s=400, color="k", label="noise floor")
    ax.set_xticks(x, ch)
    ax.set_ylabel("held-out RMS [mm]" if pose else "held-out RMS / σ")
    ax.set_title(f"{kind} log: held-out RMS per {'axis' if pose else 'channel'}", fontsize=9)
    ax.legend(fontsize=7)
    written.append(_save(fig, out_dir / f"residual_per_{'axis' if pose else 'channel'}.png"))
    return written
