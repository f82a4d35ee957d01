"""``autoinsert discrepancy LOG.csv --report REPORT.json [--plots DIR] [--model OVERLAY] [--write-model NEW_OVERLAY]``.

:func:`add_discrepancy` adds the sub-command to the CLI's sub-parsers; its
``func(args)`` returns 0 and raises :class:`ValueError` (a one-sentence
message) for every bad input, which ``autoinsert.cli.main`` prints and turns
into exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..argtypes import finite_float

__all__ = ["add_discrepancy", "run_discrepancy", "DiscrepancyError", "MIN_ROWS", "load_inputs"]

MIN_ROWS = 30
_POSE = ("q1", "q2", "q3", "q4", "q5", "q6", "payload", "x", "y", "z")
_WRENCH = ("q1", "q2", "q3", "q4", "q5", "q6", "payload", "fx", "fy", "fz", "tx", "ty", "tz")
_UNDERSTOOD = set(_POSE) | set(_WRENCH) | {"set", "t", "source"}



class DiscrepancyError(ValueError):
    """Bad input to the discrepancy workflow; the message says what and where."""


_fraction = finite_float


def add_discrepancy(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``discrepancy`` sub-command to ``subparsers`` (from ``ArgumentParser.add_subparsers``)."""
    p = subparsers.add_parser(
        "discrepancy",
        help="find where the model and a measurement log disagree, name the missing effect, add it to the model",
        description="Compare a pose or wrench log (docs/measurement_logs.md) with the nominal model plus an "
                    "optional overlay, locate the disagreement, name the missing effects and write the report.",
    )
    p.add_argument("log", help="pose or wrench log CSV (docs/measurement_logs.md)")
    p.add_argument("--report", required=True, help="discrepancy report JSON to write")
    p.add_argument("--plots", default=None, metavar="DIR", help="directory for the PNG figures")
    p.add_argument("--model", default=None, metavar="OVERLAY",
                   help="model overlay YAML of effects found before (a full model YAML replaces the nominal model)")
    p.add_argument("--write-model", default=None, metavar="NEW_OVERLAY",
                   help="write the overlay with the newly named effects added")
    p.add_argument("--kind", choices=("auto", "pose", "wrench"), default="auto",
                   help="log kind (default: from the columns)")
    p.add_argument("--seed", type=int, default=0, help="seed of the held-out split and the bootstrap")
    p.add_argument("--holdout-fraction", type=_fraction, default=0.25,
                   help="share of rows held out when the log has no 'set' column")
    p.add_argument("--bootstrap", type=int, default=100, help="bootstrap resamples for the stability check")
    p.add_argument("--json", action="store_true", help="print the report JSON on stdout")
    p.set_defaults(func=run_discrepancy)
    return p


def load_inputs(log_path: str, model_path: str | None = None, kind: str = "auto"):
    """Validate and load (log, nominal model, overlay, notes) for the workflow; every problem is a ValueError."""
    from ..measurement_logs import LogError, column_names, log_kind, read_csv, read_pose_log, read_wrench_log
    from ..robot.model import default_model, load_model, parse_yaml
    from .overlay import Overlay, load_overlay

    nominal = default_model()
    overlay = None
    if model_path is not None:
        try:
            text = Path(model_path).read_text()
        except OSError as exc:
            raise DiscrepancyError(f"cannot read model overlay {model_path!r}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise DiscrepancyError(f"{model_path}: not valid YAML ({exc})") from None
        raw = parse_yaml(text, model_path, DiscrepancyError)
        if isinstance(raw, dict) and "joints" in raw:
            nominal = load_model(model_path)
        else:
            overlay = load_overlay(model_path, nominal)
    overlay = overlay or Overlay(nominal_model=nominal.name)

    header, _ = read_csv(log_path)
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise LogError(f"{log_path}: column{'s' if len(dup) > 1 else ''} {column_names(dup)} appear{'' if len(dup) > 1 else 's'} twice in the header")
    found = log_kind(header)
    unknown = [h for h in header if h not in _UNDERSTOOD]
    if found is None:
        missing_p = [c for c in _POSE if c not in header]
        missing_w = [c for c in _WRENCH if c not in header]
        closest = "pose" if len(missing_p) < len(missing_w) else "wrench" if len(missing_w) < len(missing_p) else None
        if kind != "auto":
            closest = kind
        if closest is not None and len(missing_p if closest == "pose" else missing_w) <= 3:
            found = closest  # nearly a log of that kind: say which columns it lacks
    if found is None:
        msg = (f"{log_path}: neither a pose log (missing {', '.join(missing_p)}) nor a wrench log "
               f"(missing {', '.join(missing_w)})")
        if unknown:
            msg += f"; unknown column{'s' if len(unknown) > 1 else ''}: {column_names(unknown)}"
        raise LogError(msg)
    want = found if kind == "auto" else kind
    required = _POSE if want == "pose" else _WRENCH
    missing = [c for c in required if c not in header]
    if missing and kind != "auto" and found != kind:
        raise LogError(f"{log_path}: this is a {found} log (columns {column_names(header)}), not a {kind} log")
    if missing:
        msg = f"{log_path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} (a {want} log needs {', '.join(required)})"
        if unknown:
            msg += f"; unknown column{'s' if len(unknown) > 1 else ''}: {column_names(unknown)}"
        raise LogError(msg)
    if kind != "auto" and kind != found:
        raise LogError(f"{log_path}: this is a {found} log (columns {column_names(header)}), not a {kind} log")
    reader = read_pose_log if want == "pose" else read_wrench_log
    log = reader(log_path, nominal, min_rows=MIN_ROWS)
    _check_angles(log_path, log.q_rad, nominal)
    if want == "wrench" and all(nominal.payload(p).mass_kg == 0 for p in log.payloads) and np.allclose(log.wrench, 0, atol=0):
        raise LogError(f"{log_path}: every row is an unloaded payload with an all-zero wrench; there is nothing to compare")
    notes = []
    ignored = [h for h in header if h not in required and h not in ("set", "source")]  # source: metadata
    if ignored:
        notes.append(f"ignored column{'s' if len(ignored) > 1 else ''}: {column_names(ignored)}")
    return log, nominal, overlay, notes


def _check_angles(path: str, q: np.ndarray, model) -> None:
    """Resolver readings far outside a joint's range mean wrong units or columns, not a discrepancy."""
    from ..measurement_logs import LogError

    margin = math.radians(5.0)
    for j, spec in enumerate(model.joints):
        lo, hi = spec.lower_rad - margin, spec.upper_rad + margin
        bad = np.flatnonzero((q[:, j] < lo) | (q[:, j] > hi))
        if bad.size:
            i = int(bad[0])
            hint = " (are the angles in degrees? the log needs radians)" if abs(q[i, j]) > 2 * math.pi else ""
            raise LogError(
                f"{path}: line {i + 2}: q{j + 1} = {q[i, j]:g} rad is outside joint {spec.name}'s range "
                f"[{math.degrees(spec.lower_rad):g}, {math.degrees(spec.upper_rad):g}] deg{hint}"
            )


def _write_json(path: str, obj: Any) -> None:
    try:
        Path(path).write_text(json.dumps(obj, indent=1, allow_nan=False, default=_json_default) + "\n")
    except OSError as exc:
        raise DiscrepancyError(f"cannot write {path!r}: {exc.strerror}") from None


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def run_discrepancy(args: argparse.Namespace) -> int:
    from .overlay import save_overlay
    from .select import SelectionConfig
    from .workflow import analyze

    if args.bootstrap < 0 or args.bootstrap > 10000:
        raise DiscrepancyError(f"--bootstrap must be between 0 and 10000, got {args.bootstrap}")
    if not (0.05 <= args.holdout_fraction <= 0.5):
        raise DiscrepancyError(f"--holdout-fraction must be between 0.05 and 0.5, got {args.holdout_fraction:g}")
    for opt, path in (("--report", args.report), ("--write-model", args.write_model)):
        if path is not None:
            parent = Path(path).resolve().parent
            if not parent.is_dir():
                raise DiscrepancyError(f"{opt} {path!r}: directory {str(parent)!r} does not exist")
            if Path(path).is_dir():
                raise DiscrepancyError(f"{opt} {path!r} is a directory, not a file")
    if args.plots is not None and Path(args.plots).exists() and not Path(args.plots).is_dir():
        raise DiscrepancyError(f"--plots {args.plots!r} is a file, not a directory")
    log, nominal, overlay, notes = load_inputs(args.log, args.model, args.kind)
    res = analyze(log, nominal, overlay, seed=args.seed, holdout_fraction=args.holdout_fraction,
                  config=SelectionConfig(bootstrap=args.bootstrap), source=Path(args.log).name)
    report = res.report
    report["log"] = str(args.log)
    if notes:
        report["input_notes"] = notes
    if args.plots is not None:
        from .plots import write_plots

        report["plots"] = write_plots(args.plots, res.plot_data)
    if args.write_model is not None:
        try:
            save_overlay(args.write_model, res.overlay)
        except OSError as exc:
            raise DiscrepancyError(f"cannot write {args.write_model!r}: {exc.strerror}") from None
        report["model_written"] = str(args.write_model)
    _write_json(args.report, report)
    if args.json:
        print(json.dumps(report, default=_json_default))
    else:
        _print_summary(report, args)
    for n in notes:
        print(f"autoinsert: note: {n}", file=sys.stderr)
    return 0


def _print_summary(r: dict, args: argparse.Namespace) -> None:
    pose = r["kind"] == "pose"
    u = (lambda v: f"{v * 1e3:.2f} mm") if pose else (lambda v: f"{v:.2f} σ")
    print(f"discrepancy ({r['kind']} log, {r['n_samples']} rows: {r['n_fit']} fit, {r['n_holdout']} held out): {r['verdict']}")
    print(f"  held-out RMS {u(r['rms_before'])} -> {u(r['rms_after'])}; noise floor {u(r['noise_floor_rms'])}")
    for e in r["effects"]:
        pl = f" ({e['payload']})" if e.get("payload") else ""
        print(f"  named: {e['id']} {e['where']}{pl} = {e['value']:.4g} ± {e['stderr']:.2g} {e['unit']}")
    for e in r["partial_effects"]:
        print(f"  helped (not named): {e['id']} {e['where']} = {e['value']:.4g} {e['unit']}")
    for w in r["where"]:
        print(f"  where [{w['stage']}] {w['feature']}: {w['detail']}")
    print(f"  report: {args.report}" + (f"; plots: {args.plots}" if args.plots else "")
          + (f"; model overlay: {args.write_model}" if args.write_model else ""))
