"""``autoinsert hw ...``: the VME link's commands, added to the main parser by :func:`add_hw`.

- ``hw emulate`` is the emulator's own command, added by the pybullet backend
  (``sims/commands.py``): it serves the register map of the pybullet testbed on
  127.0.0.1, prints the link URL on stdout and runs until interrupted.
- ``hw probe --link URL [--ticks N] [--json]``: configure a :class:`VmeRobot` on
  the link, read ``N`` ticks with the valves closed and the solenoid off, and
  print the readings and the link figures (bring-up check of a real rack).

- ``hw theodolite --link URL -o LOG [-n 80] [--targets 3] [--seed N] [--payloads empty,heavy]``:
  drive the arm through a seeded design of configurations and sight the tool
  at each (:mod:`autoinsert.robot.theodolite`): on the emulator its observer
  role plays the theodolites, on hardware the operator types the three sighted
  points. The pose log it writes says where it was measured, and
  ``calibrate gec`` fits the arm's own GEC to it.

User errors raise ``ValueError`` with one sentence (the main CLI prints it, exit code 2).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

__all__ = ["add_hw"]


def _cmd_probe(args: argparse.Namespace) -> int:
    import numpy as np

    from .connect import open_robot

    if args.ticks < 1:
        raise ValueError(f"--ticks must be at least 1, got {args.ticks}")
    robot = open_robot(args.link)
    try:
        robot.configure()
        robot.set_hydraulics(False)
        states = [robot.read() for _ in range(args.ticks)]
        report = robot.report()
    finally:
        robot.shutdown()
    last = states[-1]
    out: dict[str, Any] = {
        "link": args.link,
        "q_deg": np.degrees(last.q_rad).round(4).tolist(),
        "base_wrench": last.base_wrench.round(3).tolist(),
        "wrist_bridges_v": last.wrist_bridges_v.round(5).tolist(),
        "faults": list(last.faults),
        **{k: report[k] for k in ("transfers_per_tick_max", "transfers_per_tick_mean", "io_ms_p99", "deadline_misses")},
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"VME link {args.link}: {args.ticks} ticks, {out['transfers_per_tick_max']} transfers per tick at most, "
              f"I/O {out['io_ms_p99']:.2f} ms (p99), faults: {', '.join(out['faults']) or 'none'}")
        print("  joints [deg]:   " + " ".join(f"{v:9.3f}" for v in out["q_deg"]))
        print("  base wrench:    " + " ".join(f"{v:9.2f}" for v in out["base_wrench"]))
        print("  wrist bridges:  " + " ".join(f"{v:8.4f}" for v in out["wrist_bridges_v"]))
    return 0 if not last.faults else 1


def _operator_sighter(targets: int) -> list[list[float]]:
    """The operator reads the theodolites: ``targets`` points, ``x y z`` in metres in the base frame."""
    import sys

    if not sys.stdin.isatty():
        raise ValueError("hw theodolite on hardware needs an operator at a terminal to enter the sightings")
    out = []
    for k in range(targets):
        text = input(f"  target {k + 1}: x y z [m, base frame]: ")
        try:
            out.append([float(v) for v in text.replace(",", " ").split()])
        except ValueError:
            raise ValueError(f"target {k + 1}: expected three numbers, got {text!r}") from None
    return out


def _cmd_theodolite(args: argparse.Namespace) -> int:
    import sys

    import numpy as np

    from ...measurement_logs import write_pose_log
    from ..model import default_model
    from ..theodolite import arm_configurations, measure_on_arm
    from .connect import link_kind, open_robot
    from .observer import stage

    if args.n < 1:
        raise ValueError(f"-n must be at least 1, got {args.n}")
    kind = link_kind(args.link)
    payloads = [t.strip() for t in args.payloads.split(",") if t.strip()]
    if kind == "emulator":
        def load(payload: str) -> None:
            spec = default_model().payload(payload)
            stage(args.link, {"op": "hang", "mass_kg": spec.mass_kg, "point_tool_m": list(spec.com_in_tool_m)})

        def sight(targets: int) -> list[list[float]]:
            return stage(args.link, {"op": "sight", "targets": targets})["points_m"]  # type: ignore[no-any-return]
    else:
        if not sys.stdin.isatty():
            raise ValueError("hw theodolite on hardware needs an operator at a terminal to enter the sightings")

        def load(payload: str) -> None:
            spec = default_model().payload(payload)
            input(f"Put the {payload} payload in the jaws ({spec.mass_kg:g} kg); press Enter when done ")

        sight = _operator_sighter
    q = arm_configurations(args.n, np.random.default_rng(args.seed))
    robot = open_robot(args.link)
    try:
        robot.configure()
        robot.activate()

        def progress(i: int, n: int) -> None:
            print(f"\r  pose {i + 1}/{n}", end="" if i + 1 < n else "\n", file=sys.stderr, flush=True)

        log = measure_on_arm(robot, sight, q, payloads=payloads, load=load, targets=args.targets, source=kind,
                             progress=progress)
    finally:
        robot.shutdown()
    write_pose_log(args.output, log)
    print(f"wrote {len(log)} poses measured through {args.link} ({kind}, {args.targets} target"
          f"{'s' if args.targets > 1 else ''} each) to {args.output}", file=sys.stderr)
    return 0


def add_hw(subparsers: Any) -> Any:
    """Add ``hw probe`` to the main parser's subcommands; returns the ``hw`` sub-parsers (backends add to them)."""
    hw = subparsers.add_parser("hw", help="the VME hardware link (PMAC DPRAM, Data Translation ADC) and its emulator")
    hsub = hw.add_subparsers(dest="hw_command", required=True)
    probe = hsub.add_parser("probe", help="read a few ticks through a VME link with the valves closed (bring-up check)")
    probe.add_argument("--link", required=True, help="link URL: tcp://127.0.0.1:7600 or vme:///dev/bus/vme")
    probe.add_argument("--ticks", type=int, default=10)
    probe.add_argument("--json", action="store_true")
    probe.set_defaults(func=_cmd_probe)
    theo = hsub.add_parser("theodolite", help="measure a pose log on the arm through the link (for calibrate gec)")
    theo.add_argument("--link", required=True, help="link URL: tcp://127.0.0.1:7600 or vme:///dev/bus/vme")
    theo.add_argument("-n", type=int, default=80, help="number of poses (an order-2 GEC needs 60 to fit, after its hold-out)")
    theo.add_argument("--targets", type=int, choices=(1, 3), default=3, help="points sighted per pose")
    theo.add_argument("--payloads", default="empty,heavy",
                      help="what the jaws hold, in turn over the poses (payloads of the model; default empty,heavy: "
                           "compact loads, the poses span the workspace)")
    theo.add_argument("--seed", type=int, default=0, help="seed of the pose design")
    theo.add_argument("-o", "--output", required=True, help="pose log CSV to write")
    theo.set_defaults(func=_cmd_theodolite)
    return hsub
