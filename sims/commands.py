"""The simulators' own commands, added to the ``autoinsert`` CLI through the pybullet backend's ``commands`` entry
point (:mod:`autoinsert.backends`): nothing in :mod:`autoinsert` imports this module.

- ``drop``: lower the plate into the receptacle under legacy PI position control;
- ``theodolite``: write a simulated theodolite pose log of the testbed arm;
- ``robot move``: move the testbed's tool to a pose with the position layer;
- ``bench accuracy``: the chapter-3 figures (repeatability, absolute accuracy, the plane test);
- ``bench contact``: the contact-estimation benchmark;
- ``hw emulate``: serve the testbed's VME register map over TCP.

Heavy modules (pybullet) are imported inside the commands, so building the parser costs nothing.
User errors raise :class:`autoinsert.cli.UserError` or ``ValueError`` with one sentence (exit code 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Mapping

from autoinsert.argtypes import finite_float as _finite
from autoinsert.cli import UserError

__all__ = ["add_commands"]


def _cmd_drop(args: argparse.Namespace) -> int:
    from .testbed import PybulletTestbed, TestbedConfig

    from autoinsert.drop_job import run_drop
    from autoinsert.fixture import ReceptacleGeometry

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


def _cmd_theodolite(args: argparse.Namespace) -> int:
    import numpy as np

    from .theodolite import sample_configurations, theodolite_log

    from autoinsert.measurement_logs import write_pose_log

    names = [n.strip() for n in args.payloads.split(",") if n.strip()]
    if args.n < 1:
        raise UserError(f"-n must be at least 1, got {args.n}")
    from autoinsert.robot.model import default_model

    for n in names:
        default_model().payload(n)
    rng = np.random.default_rng(args.seed)
    q = sample_configurations(args.n, rng)
    payloads = [names[i % len(names)] for i in rng.permutation(args.n)]
    log = theodolite_log(q, payloads, seed=args.seed, targets=args.targets)
    write_pose_log(args.output, log)
    print(f"wrote {args.n} simulated theodolite poses ({args.targets} target{'s' if args.targets > 1 else ''} each) "
          f"to {args.output}", file=sys.stderr)
    return 0


def _default_gec(order: int = 2):
    """Calibrate the default testbed from a simulated 400-pose theodolite log (about a second)."""
    import numpy as np

    from .theodolite import sample_configurations, theodolite_log

    from autoinsert.robot.gec import fit_gec

    rng = np.random.default_rng(2024)
    q = sample_configurations(400, rng)
    payloads = [("empty", "plate", "heavy")[i % 3] for i in range(400)]
    log = theodolite_log(q, payloads, seed=2024, targets=3)
    return fit_gec(log.subset(np.arange(350)), order, holdout=log.subset(np.arange(350, 400)))


def _cmd_robot_move(args: argparse.Namespace) -> int:
    import numpy as np

    from .testbed import PybulletTestbed, TestbedConfig

    from autoinsert.robot.cartesian import PositionLayer
    from autoinsert.robot.gec import GECModel
    from autoinsert.robot.ik import rpy_matrix

    gec = None
    if args.controller == "bsc+gec":
        if args.gec:
            gec = GECModel.load(args.gec)
        else:
            print("autoinsert: no --gec calibration given; calibrating on a simulated theodolite log first",
                  file=sys.stderr)
            gec = _default_gec()
    target = np.eye(4)
    target[:3, :3] = rpy_matrix(*np.radians([args.roll, args.pitch, args.yaw]))
    target[:3, 3] = [args.x, args.y, args.z]
    with PybulletTestbed(TestbedConfig(receptacle=None, payload=args.payload, seed=args.seed)) as tb:
        tb.configure()
        tb.activate()
        layer = PositionLayer(tb, args.controller, gec=gec, payload=args.payload)
        layer.start()
        layer.check_target(target)  # refuse before any motion
        state = layer.move(target, settle_s=args.settle_s)
        true_pos = tb.truth().tool_pose[:3, 3]
        believed = layer.tool_pose()[:3, 3]
    out = {
        "controller": args.controller,
        "target_m": target[:3, 3].tolist(),
        "believed_position_m": believed.tolist(),
        "true_position_m": true_pos.tolist(),
        "position_error_mm": float(np.linalg.norm(true_pos - target[:3, 3]) * 1e3),
        "sim_time_s": state.t_s,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.controller}: tool at {np.round(true_pos, 4).tolist()} m (true), "
              f"{out['position_error_mm']:.2f} mm from the target after {state.t_s:.2f} s")
    return 0


def _cmd_bench_accuracy(args: argparse.Namespace) -> int:
    from .accuracy import accuracy_figures

    out = accuracy_figures(quick=args.quick, seed=args.seed)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v}")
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
    from autoinsert.perception.wrist import WristCalibration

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



def _cmd_emulate(args: argparse.Namespace) -> int:
    from .vme_emulator import serve

    return serve(args)


def add_emulator_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``hw emulate`` (and of ``python -m sims.vme_emulator``)."""
    p.add_argument("--port", type=int, default=7600, help="TCP port (0: any free port, printed on start)")
    p.add_argument("--host", default="127.0.0.1", help="listen address (loopback unless --allow-remote)")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --host")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: the world steps on the controller's SYNC; realtime: every 10 ms of wall time")
    p.add_argument("--clearance-mm", type=float, default=1.0, help="receptacle clearance per axis [mm]")
    p.add_argument("--payload", default="plate", help="payload in the jaws (plate, empty, heavy)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.add_argument("--once", action="store_true", help="exit when the first controller disconnects")


def add_commands(groups: Mapping[str, Any]) -> None:
    """Add the simulators' commands to the CLI's sub-parser ``groups`` (root, robot, calibrate, bench, hw)."""
    sub, rsub, bsub, hsub = groups["root"], groups["robot"], groups["bench"], groups["hw"]
    move = rsub.add_parser("move", help="move the testbed's tool to a pose with the position layer")
    for name, unit in (("x", "m"), ("y", "m"), ("z", "m"), ("roll", "deg"), ("pitch", "deg"), ("yaw", "deg")):
        move.add_argument(name, type=_finite, help=f"target {name} [{unit}]")
    move.add_argument("--controller", choices=("pi", "bsc", "bsc+gec"), default="bsc+gec")
    move.add_argument("--gec", default=None, help="GEC calibration JSON (bsc+gec)")
    move.add_argument("--payload", default="plate", help="payload carried (plate, empty, heavy)")
    move.add_argument("--settle-s", type=_finite, default=2.0, help="dwell after the set-point arrives [s]")
    move.add_argument("--seed", type=int, default=0)
    move.add_argument("--json", action="store_true")
    move.set_defaults(func=_cmd_robot_move)

    theo = sub.add_parser("theodolite", help="write a simulated theodolite pose log of the testbed arm")
    theo.add_argument("-n", type=int, default=400, help="number of poses")
    theo.add_argument("--payloads", default="empty,plate,heavy", help="comma-separated payload names")
    theo.add_argument("--seed", type=int, default=0)
    theo.add_argument("--targets", type=int, choices=(1, 3), default=3,
                      help="points sighted per pose: 1 (tool point, position only) or 3 (position and orientation)")
    theo.add_argument("-o", "--output", required=True, help="pose log CSV to write")
    theo.set_defaults(func=_cmd_theodolite)

    acc = bsub.add_parser("accuracy", help="repeatability, absolute accuracy and the plane test (thesis chapter 3)")
    acc.add_argument("--quick", action="store_true", help="a smaller version, under a minute")
    acc.add_argument("--seed", type=int, default=1)
    acc.add_argument("--json", action="store_true")
    acc.set_defaults(func=_cmd_bench_accuracy)

    drop = sub.add_parser("drop", help="lower the plate into the receptacle under position control (pybullet)")
    drop.add_argument("--clearance-mm", type=_finite, default=1.0, help="total clearance per axis [mm]")
    drop.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    drop.add_argument("--json", action="store_true", help="print JSON")
    drop.set_defaults(func=_cmd_drop)
    add_bench_contact(bsub)
    em = hsub.add_parser("emulate", help="serve the testbed's VME register map over TCP (loopback) for hardware-in-the-loop runs")
    add_emulator_arguments(em)
    em.set_defaults(func=_cmd_emulate)
