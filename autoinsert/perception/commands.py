"""Command-line entry points of perception, for ``autoinsert.cli`` to wire in.

- ``autoinsert calibrate wrist -o wrist.json [--robot sim|vme --link URL] [--masses KG,...] [--json] [--seed N]
  [--readings N] [--no-payload]``: the hung-mass experiment (zero, eq. 2-4 fit, payload identification),
  written as a versioned calibration file that records where it was identified. ``--robot sim`` (default)
  poses the pybullet testbed directly (the pybullet backend's ``calibrate_wrist`` entry point);
  ``--robot vme`` runs :func:`autoinsert.perception.hung_mass.calibrate_on_arm` through the link: on
  the emulator its observer role hangs the masses, on hardware the operator is asked to.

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

__all__ = ["add_calibrate_wrist", "cmd_calibrate_wrist"]


def add_calibrate_wrist(subparsers: Any) -> argparse.ArgumentParser:
    """``calibrate wrist``: add to the ``calibrate`` command's sub-parsers."""
    p = subparsers.add_parser("wrist", help="calibrate the wrist F/T sensor by hung masses (eq. 2-4)")
    p.add_argument("-o", "--output", required=True, help="calibration JSON to write")
    p.add_argument("--robot", choices=("sim", "vme"), default="sim",
                   help="sim: the pybullet testbed, posed directly; vme: the arm (or its emulator) through --link")
    p.add_argument("--link", default=None, help="with --robot vme: the VME link URL")
    p.add_argument("--orientations", type=positive_int, default=None, metavar="N",
                   help="with --robot vme: only the first N of the eight wrist orientations (quicker, less accurate)")
    p.add_argument("--masses", type=_masses, default=None, metavar="KG,...",
                   help="the masses hung [kg], each at every hanging point (default: 10,25,45 on the testbed; on the arm "
                        "10 kg near joint 6's axis and 2 kg at the long levers)")
    p.add_argument("--readings", type=positive_int, default=None,
                   help="bridge readings averaged per hung-mass sample (default 60)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed of the experiment")
    p.add_argument("--no-payload", action="store_true", help="skip the identification of the gripped plate")
    p.add_argument("--no-refine", action="store_true",
                   help="use the nominal kinematics' gravity directions as they are (thesis eq. 2-4 only)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_calibrate_wrist)
    return p


def _masses(text: str) -> tuple[float, ...]:
    try:
        out = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected masses in kg separated by commas, got {text!r}") from None
    if not out or any(not (math.isfinite(m) and 0 < m <= 100) for m in out):
        raise argparse.ArgumentTypeError(f"expected masses between 0 and 100 kg, got {text!r}")
    return out


class _PromptOperator:
    """The operator at the rig, asked on the terminal (the arm is locked while they work)."""

    def _wait(self, what: str) -> None:
        if not sys.stdin.isatty():
            raise ValueError("the hung-mass calibration on hardware needs an operator at a terminal")
        input(f"{what}; press Enter when done ")

    def hang(self, mass_kg: float, point_tool_m: tuple[float, float, float]) -> None:
        x, y, z = (v * 1e3 for v in point_tool_m)
        self._wait(f"Hang {mass_kg:g} kg from the bar in the jaws at ({x:.0f}, {y:.0f}, {z:.0f}) mm (tool frame)")

    def clear(self) -> None:
        self._wait("Empty the jaws")

    def grip(self, payload: str) -> None:
        self._wait(f"Put the {payload} back in the jaws")


class _EmulatorOperator:
    """The emulator's observer role does the operator's part."""

    def __init__(self, link: str) -> None:
        self.link = link

    def hang(self, mass_kg: float, point_tool_m: tuple[float, float, float]) -> None:
        self._stage({"op": "hang", "mass_kg": mass_kg, "point_tool_m": list(point_tool_m)})

    def clear(self) -> None:
        self._stage({"op": "hang", "mass_kg": 0.0})

    def grip(self, payload: str) -> None:
        self._stage({"op": "grip", "payload": payload})

    def _stage(self, command: dict[str, Any]) -> None:
        from ..robot.vme.observer import stage

        stage(self.link, command)


def _calibrate_through_link(args: argparse.Namespace, design: Any) -> Any:
    from ..robot.kinematics import Kinematics
    from ..robot.vme.connect import link_kind, open_robot
    from .hung_mass import calibrate_on_arm, check_design_torques

    if not args.link:
        raise ValueError("calibrate wrist --robot vme needs --link (tcp://127.0.0.1:7600 for the emulator, "
                         "vme:///dev/bus/vme for hardware)")
    kind = link_kind(args.link)
    check_design_torques(design, Kinematics())  # before connecting: nothing moves for a design the wrist cannot hold
    operator = _EmulatorOperator(args.link) if kind == "emulator" else _PromptOperator()
    robot = open_robot(args.link)
    try:
        robot.configure()
        robot.activate()
        return calibrate_on_arm(robot, operator, design, payload=None if args.no_payload else "plate", source=kind,
                                detail=f"hung-mass procedure through {args.link}", refine_gravity=not args.no_refine,
                                progress=None if args.json else lambda text: print(f"  {text}", file=sys.stderr))
    finally:
        robot.shutdown()


def cmd_calibrate_wrist(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .hung_mass import HungMassDesign, commissioning_design

    if args.robot == "vme":
        design = commissioning_design(args.masses)
        if args.orientations is not None:
            design = replace(design, orientations_deg=design.orientations_deg[:args.orientations])
    else:
        if args.orientations is not None:
            raise ValueError("--orientations is for --robot vme; the testbed's experiment uses its 18 orientations")
        design = HungMassDesign() if args.masses is None else HungMassDesign(masses_kg=args.masses)
    if args.readings is not None:
        design = replace(design, readings_per_sample=args.readings)
    if args.robot == "vme":
        cal = _calibrate_through_link(args, design)
    else:
        if args.link:
            raise ValueError("--link is for --robot vme; --robot sim calibrates the pybullet testbed directly")
        from .. import backends

        calibrate_wrist = backends.load("pybullet", "calibrate_wrist")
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
        "provenance": cal.provenance.to_json(),
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"wrist calibration from {fit.n_samples} hung-mass samples in {fit.n_poses} orientations "
          f"({cal.provenance.describe()}), condition number {fit.condition_number:.3g}")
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
