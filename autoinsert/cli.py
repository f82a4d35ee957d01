"""The ``autoinsert`` command line.

Every user error (bad file, unknown name, value out of range) prints one clear
sentence to stderr and exits with code 2; no traceback for bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING, Any, Callable, Sequence

from . import backends
from .argtypes import finite_float
from .robot.interface import ArmFault

if TYPE_CHECKING:
    from .fixture import ReceptacleGeometry
    from .perception.wrist import WristCalibration
    from .robot.gec import GECModel
    from .runner import InsertionOutcome
    from .skills.params import InsertionParams

__all__ = ["main", "UserError"]


class UserError(Exception):
    """A problem with what the user asked for; printed without a traceback, exit code 2."""


_finite = finite_float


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


def _cmd_robot_urdf(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .fixture import PlateGeometry
    from .robot.model import load_model
    from .robot.urdf import PYBULLET_FRAME_MASS_KG, payload_body, urdf_from_model

    model = load_model(args.model)
    body = None
    if args.payload == "plate":
        body = PlateGeometry().payload_body()  # the replica plate's boxes (visible with --visual)
    elif args.payload is not None:
        body = payload_body(model.payload(args.payload))  # unknown names fail here, with the list
    text = urdf_from_model(model, body, visual=args.visual, frame_mass_kg=PYBULLET_FRAME_MASS_KG)
    try:
        Path(args.output).write_text(text)
    except OSError as exc:
        raise UserError(f"cannot write {args.output!r}: {exc.strerror}") from None
    print(f"wrote the URDF of {model.name} ({'no payload' if body is None else 'payload ' + body.name}) to "
          f"{args.output}", file=sys.stderr)
    return 0


def _cmd_calibrate_gec(args: argparse.Namespace) -> int:
    import numpy as np

    from .measurement_logs import read_pose_log
    from .robot.gec import fit_gec
    from .robot.model import default_model

    model = default_model()
    log = read_pose_log(args.log, model)
    if log.split is not None:
        fit_idx = np.array([i for i, s in enumerate(log.split) if s == "fit"], dtype=int)
        hold_idx = np.array([i for i, s in enumerate(log.split) if s == "holdout"], dtype=int)
    else:
        n_hold = int(round(len(log) * args.holdout_fraction))
        perm = np.random.default_rng(args.seed).permutation(len(log))
        hold_idx, fit_idx = perm[:n_hold], perm[n_hold:]
    gec = fit_gec(log.subset(fit_idx), args.order, holdout=log.subset(hold_idx) if len(hold_idx) else None, model=model)
    gec.save(args.output)
    r = gec.report
    out = dict(r.__dict__, output=args.output, provenance=gec.provenance.to_json())
    if args.json:
        print(json.dumps(out))
    else:
        print(f"GEC order {r.order}: {r.n_fit} fit poses, {r.n_holdout} held out; rank {r.rank} of {r.n_parameters} "
              f"parameters, condition number {r.condition_number:.3g}")
        print(f"  fit RMS {r.rms_fit_before_m * 1e3:.2f} -> {r.rms_fit_after_m * 1e3:.2f} mm")
        if r.rms_holdout_before_m is not None and r.rms_holdout_after_m is not None and r.max_holdout_after_m is not None:
            print(f"  held-out RMS {r.rms_holdout_before_m * 1e3:.2f} -> {r.rms_holdout_after_m * 1e3:.2f} mm "
                  f"(max {r.max_holdout_after_m * 1e3:.2f} mm)")
        print(f"  {'position and orientation (3 targets per pose)' if r.targets > 1 else 'position only (1 target per pose)'}")
        print(f"  written to {args.output}")
    return 0


MAX_MISALIGN_M = 0.05
MAX_MISALIGN_DEG = 10.0


def _misalign(text: str) -> tuple[float, ...]:
    """DX,DY,DZ,DROLL,DPITCH,DYAW in mm and degrees -> metres and radians."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 comma-separated values DX,DY,DZ,DROLL,DPITCH,DYAW, got {text!r}")
    vals = [_finite(p) for p in parts]
    return tuple(v / 1000.0 for v in vals[:3]) + tuple(math.radians(v) for v in vals[3:])


def _check_start(misalign: tuple[float, ...]) -> None:
    names = ("DX", "DY", "DZ", "DROLL", "DPITCH", "DYAW")
    for name, v in zip(names[:3], misalign[:3]):
        if abs(v) > MAX_MISALIGN_M:
            raise UserError(f"--misalign {name} = {v * 1e3:g} mm: the arm cannot start that far off (at most "
                            f"{MAX_MISALIGN_M * 1e3:g} mm)")
    for name, v in zip(names[3:], misalign[3:]):
        if abs(math.degrees(v)) > MAX_MISALIGN_DEG:
            raise UserError(f"--misalign {name} = {math.degrees(v):g} deg: the arm cannot start that far off (at most "
                            f"{MAX_MISALIGN_DEG:g} deg)")


def _cmd_run(args: argparse.Namespace) -> int:
    from .fixture import ReceptacleGeometry
    from .runner import simulate
    from .trees.registry import build_tree, load_params

    params = load_params(args.config, backend=args.sim if args.robot == "sim" else "vme")
    build_tree(args.tree, params)  # unknown names fail here, listing the known trees
    if not (0.0 <= args.clearance_mm <= 50.0):
        raise UserError(f"--clearance-mm must be between 0 and 50 mm, got {args.clearance_mm:g}")
    _check_start(args.misalign)
    rec = ReceptacleGeometry(clearance_m=args.clearance_mm / 1000.0, misalign=args.misalign)
    from .review.commands import run_trace

    extra: dict[str, Any] = {}
    fault = _fault(args)
    with run_trace(args, rec) as trace:
        if args.robot == "vme":
            out, extra = _run_vme(args, rec, params, trace.observers, fault)
        else:
            out = simulate(args.tree, args.sim, rec, params, seed=args.seed, observers=trace.observers, fault=fault)
        trace.outcome = out
    result = out.as_json() | extra
    if args.json:
        print(json.dumps(result))
    else:
        verdict = "inserted" if out.success else f"failed ({out.failure_mode})"
        where = args.sim if args.robot == "sim" else f"the VME link {args.link}"
        print(f"{args.tree} on {where}: {verdict} after {out.sim_time_s:.1f} s, {out.ticks} ticks; "
              f"peak force {out.peak_force_n:.0f} N (limit {out.force_limit_n:.0f} N)")
        print(f"  {out.detail}")
        if extra.get("fault"):
            print(f"  fault: {extra['fault']}")
        if "verified_by" in extra:
            print(f"  seat verified by: {', '.join(extra['verified_by'])}")
    return 0


def _fault(args: argparse.Namespace) -> Any:
    """``--fault KIND``: the fault of that kind drawn from ``--seed`` for the backend (None without it)."""
    if args.fault is None:
        return None
    from .faults import draw_fault, parse_faults
    from .robot.vme.connect import link_kind

    backend = args.sim if args.robot == "sim" else "vme"
    if args.robot == "vme" and args.link and link_kind(args.link) == "hardware":
        raise UserError("--fault injects a fault into a simulator or the emulator, never into the real arm")
    try:
        kinds = parse_faults(args.fault, backend)
    except ValueError as exc:
        raise UserError(str(exc).replace("--faults", "--fault")) from None
    return draw_fault(kinds, backend, args.seed)


def _load_calibrations(args: argparse.Namespace, kind: str) -> tuple[WristCalibration, GECModel]:
    """The ``--wrist`` and ``--gec`` files of a VME run, each refused unless it was identified on this kind of arm."""
    from .perception.wrist import WristCalibration
    from .provenance import check_calibration
    from .robot.gec import GECModel

    missing = [opt for opt, v in (("--wrist FILE", args.wrist), ("--gec FILE", args.gec)) if not v]
    if missing:
        raise UserError(f"--robot vme needs the arm's own calibrations: {' and '.join(missing)} missing (identify them "
                        "with autoinsert calibrate wrist --robot vme --link URL and autoinsert calibrate gec LOG)")
    wrist = WristCalibration.load(args.wrist)
    gec = GECModel.load(args.gec)
    if wrist.payload is None:
        raise UserError(f"--wrist {args.wrist}: the calibration has no payload model (identify it with the plate in "
                        "the jaws: calibrate wrist without --no-payload)")
    check_calibration("wrist", args.wrist, wrist.provenance, kind, allow_sim_calibration=args.allow_sim_calibration)
    check_calibration("GEC", args.gec, gec.provenance, kind, allow_sim_calibration=args.allow_sim_calibration)
    return wrist, gec


def _ask(question: str) -> bool:
    """The operator's yes/no answer on the terminal (no terminal: no)."""
    if not sys.stdin.isatty():
        raise UserError("the operator's confirmation needs a terminal; pass --no-confirm to rely on the tree's "
                        "verification alone")
    return input(f"{question} [y/N] ").strip().lower() in ("y", "yes")


def _run_vme(args: argparse.Namespace, rec: ReceptacleGeometry, params: InsertionParams,
             observers: tuple[Any, ...], fault: Any = None) -> tuple[InsertionOutcome, dict[str, Any]]:
    """One insertion through the VME register path (emulator or hardware): the same layer and tree, the arm's own
    calibrations."""
    from .robot.vme.connect import link_kind
    from .runner import run_insertion

    if not args.link:
        raise UserError("--robot vme needs --link (tcp://127.0.0.1:7600 for the emulator, vme:///dev/bus/vme for hardware)")
    kind = link_kind(args.link)
    if kind == "hardware" and any(args.misalign):
        raise UserError("--misalign places a simulated receptacle; on hardware the receptacle is where it is")
    if kind == "hardware" and args.seed:
        raise UserError("--seed seeds a simulator's noise; the real arm's sensors have their own")
    wrist, gec = _load_calibrations(args, kind)
    confirm = None if args.no_confirm or kind == "emulator" else _ask
    options = {} if fault is None else {"fault": fault}
    with backends.open_world("vme", rec, seed=args.seed, link=args.link, wrist=wrist, gec=gec,
                             confirm=confirm, **options) as world:
        out = run_insertion(args.tree, world.arm, rec, world.judge, params, observers=observers)
        rep = world.arm.robot.report()  # type: ignore[attr-defined]  # the VME robot's link figures
    extra: dict[str, Any] = {k: rep[k] for k in ("transfers_per_tick_max", "deadline_misses", "compute_ms_p99")}
    extra["link"] = kind
    if fault is not None:
        extra["injected_fault"] = json.loads(fault.to_json())  # its truth stays in the emulator
    extra["sched"] = rep.get("sched", "lock-step emulator")
    extra["fault"] = "; ".join(rep["faults"]) + (f": {rep['fault_detail']}" if rep.get("fault_detail") else "") \
        if rep["faults"] else None
    extra["verified_by"] = (["the tree's VerifySeated", "the emulator's truth"] if kind == "emulator" else
                            ["the tree's VerifySeated"] + ([] if args.no_confirm else ["the operator"]))
    sched = str(extra["sched"])
    if not sched.startswith(("SCHED_FIFO", "lock-step")):
        print(f"autoinsert: warning: the control loop ran without real-time scheduling ({sched}); its ticks may "
              "be late under load (give the process CAP_SYS_NICE or an RLIMIT_RTPRIO)", file=sys.stderr)
    return out, extra


def _cmd_backends(args: argparse.Namespace) -> int:
    rows: list[dict[str, Any]] = [{"name": b.name, "simulated": b.simulated, "variants": {k: dict(v) for k, v in b.variants.items()},
             "senses_motion": b.senses_motion,
             "entry_points": dict(b.entry_points), "description": b.description}
            for b in map(backends.spec, backends.names())]
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        extra = f" (variants: {', '.join(f'{k} {v}' for k, v in r['variants'].items())})" if r["variants"] else ""
        kind = "simulator" if r["simulated"] else "hardware link"
        print(f"{r['name']:10s} {kind}: {r['description']}{extra}")
    return 0


def _cmd_faults(args: argparse.Namespace) -> int:
    from .faults import KINDS

    rows = [{"name": k.name, "description": k.description, "backends": list(k.backends)} for k in KINDS.values()]
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        print(f"{r['name']:17s} {r['description']} ({', '.join(r['backends'])})")
    return 0


def _cmd_tree_show(args: argparse.Namespace) -> int:
    import py_trees

    from .trees.registry import build_tree, load_params

    root = build_tree(args.tree, load_params(args.config))
    print(py_trees.display.unicode_tree(root, show_status=False))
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

    urdf = rsub.add_parser("urdf", help="write the generated URDF (for RViz, pybullet, pinocchio)")
    urdf.add_argument("--payload", default=None, help="payload fixed to the tool (plate, empty, heavy; default none)")
    urdf.add_argument("--visual", action="store_true", help="add visual elements for the payload's boxes")
    urdf.add_argument("--model", default=None, help="model YAML (default: the embedded nominal model)")
    urdf.add_argument("-o", "--output", required=True, help="URDF file to write")
    urdf.set_defaults(func=_cmd_robot_urdf)

    cal = sub.add_parser("calibrate", help="identify calibrations from measurements")
    csub = cal.add_subparsers(dest="calibrate_command", required=True)
    gec = csub.add_parser("gec", help="fit the generalized error model to a pose log")
    gec.add_argument("log", help="pose log CSV (docs/measurement_logs.md, section 1)")
    gec.add_argument("--order", type=int, choices=(0, 1, 2), default=2, help="polynomial order of the errors")
    gec.add_argument("-o", "--output", required=True, help="calibration JSON to write")
    gec.add_argument("--holdout-fraction", type=_finite, default=0.125, help="share held out when no 'set' column")
    gec.add_argument("--seed", type=int, default=0, help="seed of the held-out split")
    gec.add_argument("--json", action="store_true")
    gec.set_defaults(func=_cmd_calibrate_gec)

    bench = sub.add_parser("bench", help="measure the figures of docs/benchmarks.md")
    bsub = bench.add_subparsers(dest="bench_command", required=True)
    from .perception.commands import add_calibrate_wrist

    add_calibrate_wrist(csub)

    run = sub.add_parser("run", help="run one insertion on a simulator")
    run.add_argument("tree", help="tree name (exploratory, direct, compliant) or a BehaviorTree.CPP v4 XML file (Groot2)")
    run.add_argument("--sim", choices=backends.sim_names(), default="kinematic",
                     help="simulated backend (pybullet16: the testbed with 16-bit resolvers; *_compliant: with "
                          "the arm's structural compliance; `autoinsert backends` describes them)")
    run.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    run.add_argument("--clearance-mm", type=_finite, default=1.0, help="total clearance per axis [mm]")
    run.add_argument("--misalign", type=_misalign, default=(0.0,) * 6, metavar="DX,DY,DZ,DROLL,DPITCH,DYAW",
                     help="where the receptacle truly is vs. where the planner is told [mm, deg]")
    run.add_argument("--config", default=None, help="tree parameters (YAML)")
    run.add_argument("--robot", choices=("sim", "vme"), default="sim", help="a simulator, or the VME hardware link")
    run.add_argument("--link", default=None, help="VME link URL with --robot vme (tcp://127.0.0.1:7600: the emulator)")
    run.add_argument("--wrist", default=None, help="with --robot vme: the arm's wrist calibration (calibrate wrist)")
    run.add_argument("--gec", default=None, help="with --robot vme: the arm's GEC calibration (calibrate gec)")
    run.add_argument("--allow-sim-calibration", action="store_true",
                     help="emulator links only: accept calibrations identified on the simulator")
    run.add_argument("--no-confirm", action="store_true",
                     help="hardware: rely on the tree's verification, do not ask the operator to confirm the seat")
    run.add_argument("--fault", default=None, metavar="KIND",
                     help="inject one fault of KIND at a tick drawn from --seed (a simulator, or the emulator; "
                          "`autoinsert faults` lists them)")
    run.add_argument("--json", action="store_true")
    run.set_defaults(func=_cmd_run)

    bk = sub.add_parser("backends", help="list the backends an insertion can run on (autoinsert/backends.py)")
    bk.add_argument("--json", action="store_true")
    bk.set_defaults(func=_cmd_backends)

    fk = sub.add_parser("faults", help="list the faults `trials --faults` can inject (autoinsert/faults.py)")
    fk.add_argument("--json", action="store_true")
    fk.set_defaults(func=_cmd_faults)

    tree = sub.add_parser("tree", help="the insertion trees")
    tsub = tree.add_subparsers(dest="tree_command", required=True)
    show = tsub.add_parser("show", help="print a tree with its guards")
    show.add_argument("tree", help="tree name or a BehaviorTree.CPP v4 XML file (Groot2)")
    show.add_argument("--config", default=None)
    show.set_defaults(func=_cmd_tree_show)
    from .review.commands import (add_run_trace, add_trace, add_tree_show_formats, add_trials_trace,
                                  trace_campaign_failures)

    add_tree_show_formats(show)  # --format unicode|ascii|dot|svg|png|btcpp-xml, -o FILE
    add_trace(sub)  # trace view / export / check
    add_run_trace(run)  # run --trace FILE

    from .robot.vme.commands import add_hw

    hsub = add_hw(sub)

    from .discrepancy.commands import add_discrepancy
    from .trials.commands import add_report, add_trials

    add_discrepancy(sub)

    trials = add_trials(sub)
    add_trials_trace(trials)  # --trace-failures DIR: review re-runs the failed trials with a trace each
    trials.set_defaults(after_campaign=trace_campaign_failures)
    add_report(sub)
    backends.add_backend_commands({"root": sub, "robot": rsub, "calibrate": csub, "bench": bsub, "hw": hsub})

    return p


#: Options whose value may start with a minus sign (a negative first number): ``--misalign -3,1,0,0,0,0.5``.
NEGATIVE_VALUED = ("--misalign",)


def _join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--misalign -3,1,...`` as ``--misalign=-3,1,...``: argparse would read ``-3,1,...`` as an option."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in NEGATIVE_VALUED:
            value = next(it, None)
            out.append(arg if value is None else f"{arg}={value}")
        else:
            out.append(arg)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_negative_values(sys.argv[1:] if argv is None else argv))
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
    except ArmFault as exc:
        print(f"autoinsert: stopped: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("autoinsert: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
