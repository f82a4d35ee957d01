"""``autoinsert hw ...``: the VME link's commands, added to the main parser by :func:`add_hw`.

- ``hw emulate [--port 7600] [--clock lockstep|realtime] ...``: serve the
  register map of the pybullet testbed on 127.0.0.1 (``sims/vme_emulator.py``);
  prints the link URL on stdout, runs until interrupted (or, with ``--once``,
  until its first controller disconnects).
- ``hw probe --link URL [--ticks N] [--json]``: configure a :class:`VmeRobot` on
  the link, read ``N`` ticks with the valves closed and the solenoid off, and
  print the readings and the link figures (bring-up check of a real rack).

User errors raise ``ValueError`` with one sentence (the main CLI prints it, exit code 2).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

__all__ = ["add_hw"]


def _cmd_emulate(args: argparse.Namespace) -> int:
    from sims.vme_emulator import serve

    return serve(args)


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


def add_hw(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``hw emulate`` and ``hw probe`` to the main parser's subcommands."""
    from sims.vme_emulator import add_arguments

    hw = subparsers.add_parser("hw", help="the VME hardware link (PMAC DPRAM, Data Translation ADC) and its emulator")
    hsub = hw.add_subparsers(dest="hw_command", required=True)
    em = hsub.add_parser("emulate", help="serve the testbed's VME register map over TCP (loopback) for hardware-in-the-loop runs")
    add_arguments(em)
    em.set_defaults(func=_cmd_emulate)
    probe = hsub.add_parser("probe", help="read a few ticks through a VME link with the valves closed (bring-up check)")
    probe.add_argument("--link", required=True, help="link URL: tcp://127.0.0.1:7600 or vme:///dev/bus/vme")
    probe.add_argument("--ticks", type=int, default=10)
    probe.add_argument("--json", action="store_true")
    probe.set_defaults(func=_cmd_probe)
    return hw
