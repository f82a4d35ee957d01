"""Command-line entry points of perception, for ``autoinsert.cli`` to wire in.

- ``autoinsert calibrate wrist -o wrist.json [--json] [--seed N] [--readings N] [--no-payload]``:
  the hung-mass experiment on the testbed (zero, eq. 2-4 fit, payload
  identification), written as a versioned calibration file.
- ``autoinsert bench contact [--json] [--quick] [--seed N] [--calibration wrist.json] [--belief gec|nominal]``:
  the contact-estimation benchmark (docs/benchmarks.md).

Each ``add_*`` function adds one sub-parser to an ``argparse`` sub-parsers
object and sets ``func``; ``func(args)`` prints the result (JSON with
``--json``) and returns 0, or raises ``ValueError`` with one clear sentence
for bad input (the CLI turns it into exit code 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from ..argtypes import positive_int

__all__ = ["add_calibrate_wrist", "add_bench_contact", "cmd_calibrate_wrist", "cmd_bench_contact"]


def add_calibrate_wrist(subparsers: Any) -> argparse.ArgumentParser:
    """``calibrate wrist``: add to the ``calibrate`` command's sub-parsers."""
    p = subparsers.add_parser("wrist", help="calibrate the wrist F/T sensor by hung masses on the testbed (eq. 2-4)")
    p.add_argument("-o", "--output", required=True, help="calibration JSON to write")
    p.add_argument("--readings", type=positive_int, default=None,
                   help="bridge readings averaged per hung-mass sample (default 60)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed of the experiment")
    p.add_argument("--no-payload", action="store_true", help="skip the identification of the gripped plate")
    p.add_argument("--no-refine", action="store_true",
                   help="use the nominal kinematics' gravity directions as they are (thesis eq. 2-4 only)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_calibrate_wrist)
    return p


def cmd_calibrate_wrist(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .wrist_experiment import HungMassDesign, calibrate_wrist

    design = HungMassDesign()
    if args.readings is not None:
        design = replace(design, readings_per_sample=args.readings)
    cal = calibrate_wrist(design, payload=None if args.no_payload else "plate", refine_gravity=not args.no_refine,
                          seed=args.seed)
    cal.save(args.output)
    fit = cal.fit
    out: dict[str, Any] = {
        "output": args.output,
        "n_samples": fit.n_samples,
        "n_orientations": fit.n_poses,
        "condition_number": fit.condition_number,
        "residual_rms": dict(zip(("Fx_n", "Fy_n", "Fz_n", "Tx_nm", "Ty_nm", "Tz_nm"), fit.residual_rms)),
        "residual_rms_nominal_gravity": dict(zip(("Fx_n", "Fy_n", "Fz_n", "Tx_nm", "Ty_nm", "Tz_nm"),
                                                 fit.residual_rms_nominal_gravity)),
        "gravity_correction_max_deg": fit.gravity_correction_max_deg,
        "noise_std_per_reading": dict(zip(("Fx_n", "Fy_n", "Fz_n", "Tx_nm", "Ty_nm", "Tz_nm"), cal.noise_std)),
        "payload": None if cal.payload is None else cal.payload.to_json(),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"wrist calibration from {fit.n_samples} hung-mass samples in {fit.n_poses} orientations "
          f"(pybullet testbed), condition number {fit.condition_number:.3g}")
    res = fit.residual_rms
    print(f"  fit residual RMS: {res[0]:.2f} {res[1]:.2f} {res[2]:.2f} N, {res[3]:.3f} {res[4]:.3f} {res[5]:.3f} Nm")
    nom = fit.residual_rms_nominal_gravity
    print(f"  (with the nominal kinematics' gravity directions: {nom[0]:.2f} {nom[1]:.2f} {nom[2]:.2f} N, "
          f"{nom[3]:.3f} {nom[4]:.3f} {nom[5]:.3f} Nm; directions corrected by up to {fit.gravity_correction_max_deg:.2f} deg)")
    sd = cal.noise_std
    print(f"  unloaded noise per reading: {sd[0]:.2f} {sd[1]:.2f} {sd[2]:.2f} N, {sd[3]:.3f} {sd[4]:.3f} {sd[5]:.3f} Nm "
          "(thesis Table 2: 4.54 3.67 5.94 N, 0.264 0.333 0.157 Nm)")
    if cal.payload is not None:
        c = cal.payload.com_sensor_m
        print(f"  payload {cal.payload.name}: {cal.payload.mass_kg:.2f} kg, centre of mass "
              f"({c[0] * 1e3:.1f}, {c[1] * 1e3:.1f}, {c[2] * 1e3:.1f}) mm in the sensor frame")
    print(f"  written to {args.output}")
    return 0


def add_bench_contact(subparsers: Any) -> argparse.ArgumentParser:
    """``bench contact``: add to the ``bench`` command's sub-parsers."""
    p = subparsers.add_parser("contact", help="contact-point estimation benchmark on the testbed (docs/benchmarks.md)")
    p.add_argument("--json", action="store_true", help="print the full result as JSON")
    p.add_argument("--quick", action="store_true", help="fewer cases and conditions (about 15 s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the cases and of the sensor noise")
    p.add_argument("--calibration", default=None,
                   help="wrist calibration JSON (default: calibrate on the testbed first, a few seconds)")
    p.add_argument("--belief", choices=("gec", "nominal"), default="gec",
                   help="believed plate pose: GEC position + tilt from gravity (default), or nominal kinematics")
    p.set_defaults(func=cmd_bench_contact)
    return p


def cmd_bench_contact(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .contact_bench import BenchConfig, run_benchmark
    from .wrist import WristCalibration

    cal = None
    if args.calibration:
        cal = WristCalibration.load(args.calibration)
        if cal.payload is None:
            raise ValueError(f"{args.calibration}: the calibration has no payload model; "
                             "run 'autoinsert calibrate wrist' without --no-payload")
    cfg = BenchConfig.quick() if args.quick else BenchConfig()
    cfg = replace(cfg, seed=args.seed, belief=args.belief)

    def progress(i: int, n: int) -> None:
        if not args.json and sys.stderr.isatty():
            print(f"\r  case {i + 1}/{n}", end="", file=sys.stderr, flush=True)

    result = run_benchmark(cfg, calibration=cal, progress=progress)
    if not args.json and sys.stderr.isatty():
        print(file=sys.stderr)
    if args.json:
        print(json.dumps(result))
        return 0
    t = result["targets"]
    print(f"contact estimation, {result['cases']['single']} single and {result['cases']['multi']} multi-contact cases "
          f"({result['path']})")
    print(f"  at {result['reference_condition']['force_n']:g} N, {result['reference_condition']['window']} readings:")
    rows = [
        ("median point error", result["median_point_error_mm"], f"<= {t['median_point_error_mm']:g} mm", "mm"),
        ("correct face", result["face_accuracy"], f">= {t['face_accuracy'] * 100:g} %", "%"),
        ("multi-contact flagged", result["multi_contact_recall"], f">= {t['multi_contact_recall'] * 100:g} %", "%"),
        ("false multi-contact flags", result["multi_contact_false_rate"], f"<= {t['multi_contact_false_rate'] * 100:g} %", "%"),
    ]
    for name, value, target, unit in rows:
        text = "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else (
            f"{value:.2f} mm" if unit == "mm" else f"{value * 100:.1f} %")
        print(f"    {name:26s} {text:>10s}   target {target}")
    print("  sweep (force N, readings: median error mm, correct face, multi flagged, false flags, no-contact verdicts):")
    def pct(x: float | None) -> str:
        return "  n/a  " if x is None else f"{x * 100:5.1f} %"

    for r in result["sweep"]:
        med = "   n/a" if r["median_point_error_mm"] is None else f"{r['median_point_error_mm']:6.2f}"
        print(f"    {r['force_n']:5.0f} N {r['window']:4d}: {med}  {pct(r['face_accuracy'])}  "
              f"{pct(r['multi_contact_recall'])}  {pct(r['multi_contact_false_rate'])}  {pct(r['no_contact_rate'])}")
    print(f"  {result['wall_time_s']} s")
    return 0
