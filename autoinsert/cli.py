"""The ``autoinsert`` command line.

Every user error (bad file, unknown name, value out of range) prints one clear
sentence to stderr and exits with code 2; no traceback for bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Callable, Sequence

__all__ = ["main", "UserError"]


class UserError(Exception):
    """A problem with what the user asked for; printed without a traceback, exit code 2."""


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def _cmd_robot_fk(args: argparse.Namespace) -> int:
    import numpy as np

    from .robot.kinematics import Kinematics, check_joint_vector
    from .robot.model import load_model

    model = load_model(args.model)
    q = check_joint_vector(model, np.array(args.q, dtype=float))
    kin = Kinematics(model, payload=args.payload)
    pose = kin.frame_pose(q, "tool")
    out = {"tool_position_m": pose.position_m.tolist(), "tool_rotation": pose.rotation.tolist()}
    if args.json:
        print(json.dumps(out))
    else:
        p = pose.position_m
        print(f"tool position [m]: {p[0]:.6f} {p[1]:.6f} {p[2]:.6f}")
        for row in pose.rotation:
            print("  " + " ".join(f"{v: .6f}" for v in row))
    return 0


def _cmd_drop(args: argparse.Namespace) -> int:
    from sims.testbed import PybulletTestbed, TestbedConfig

    from .drop_job import run_drop
    from .fixture import ReceptacleGeometry

    if not (0.0 <= args.clearance_mm <= 50.0):
        raise UserError(f"--clearance-mm must be between 0 and 50 mm, got {args.clearance_mm:g}")
    rec = ReceptacleGeometry(clearance_m=args.clearance_mm / 1000.0)
    with PybulletTestbed(TestbedConfig(receptacle=rec, seed=args.seed)) as tb:
        tb.configure()
        tb.activate()
        outcome = run_drop(tb, rec, tb.truth)
    d = outcome.as_dict()
    if args.json:
        print(json.dumps(d))
    else:
        print(f"plate drop under legacy PI position control, {args.clearance_mm:g} mm clearance (pybullet testbed)")
        print(f"  outcome: {d['outcome']} ({d['detail']})")
        print(f"  lower face height above floor: {d['lower_face_height_mm']:.2f} mm, plate yaw {d['plate_yaw_mrad']:.2f} mrad")
        print(f"  peak contact force: {d['peak_contact_force_n']:.0f} N; {d['sim_time_s']:.2f} s simulated in {d['wall_time_s']:.2f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="autoinsert", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = p.add_subparsers(dest="command", required=True)

    robot = sub.add_parser("robot", help="the Titan II model")
    rsub = robot.add_subparsers(dest="robot_command", required=True)
    fk = rsub.add_parser("fk", help="forward kinematics of the tool frame")
    fk.add_argument("q", nargs=6, type=_finite, metavar="Q", help="joint angles q1..q6 [rad]")
    fk.add_argument("--json", action="store_true", help="print JSON")
    fk.add_argument("--model", default=None, help="model YAML (default: the embedded nominal model)")
    fk.add_argument("--payload", default=None, help="payload name (does not change the pose)")
    fk.set_defaults(func=_cmd_robot_fk)

    drop = sub.add_parser("drop", help="lower the plate into the receptacle under position control (pybullet)")
    drop.add_argument("--clearance-mm", type=_finite, default=1.0, help="total clearance per axis [mm]")
    drop.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    drop.add_argument("--json", action="store_true", help="print JSON")
    drop.set_defaults(func=_cmd_drop)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        return func(args)
    except UserError as exc:
        print(f"autoinsert: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, KeyError, OSError) as exc:
        # Validation errors of models and configs name the field and the value.
        print(f"autoinsert: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
