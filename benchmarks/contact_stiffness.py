"""Contact stiffness of the testbed arm: how far the plate gives under a push, and the push a commanded
intrusion builds (issue 16).

Two figures per structure (``rigid``: the testbed's rigid links; ``compliant``:
the arm's structural compliance lumped at the grip, sims/structure.py), with
the plate held in free space 60 mm over the receptacle:

- **held arm**: a downward force of ``--forces-n`` on the plate's lower-face
  centre (``PybulletTestbed.push_payload``, a simulator-only load the sensors
  see as a contact), each held ``--hold-s`` while BSC+GEC holds the
  set-point; the plate's true vertical displacement at the end of each gives
  N/mm (the least-squares slope through the forces). With the joints stuck in
  their stiction this is the structure's stiffness; a joint that slips adds
  its slip.
- **locked joints**: the same with the hydraulics off (the check valves lock
  the joints): the structure alone.

And, as the force a position-held arm builds against a floor per millimetre of
commanded intrusion: the plate lowered level at 5 mm/s onto the tops of the
rails of a receptacle 4 mm smaller than the plate (a flat surface, as in
benchmarks/compliance.py) until the wrist's 10-reading average says 15 N, then
the set-point stepped ``--steps-mm`` below that touch, each held ``--hold-s``;
the true contact force over each step's last 0.5 s. A step whose force passes
``--stop-n`` ends the trial.

    python benchmarks/contact_stiffness.py [--seeds 2] [--forces-n 100,200,400] [--steps-mm 0.25,0.5,1,2]
                                           [--hold-s 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np

from compliance import lower_until_touch  # a sibling script: benchmarks/ is the script's directory

from autoinsert.fixture import ReceptacleGeometry

SETTLE_S = 1.0  # after the touch, before the first step


def give(seed: int, structure: str, forces_n: tuple[float, ...], hold_s: float, powered: bool) -> dict:
    """The plate's true vertical give under downward pushes on its lower-face centre."""
    from sims.testbed_arm import testbed_arm

    rec = ReceptacleGeometry()
    with testbed_arm(rec, seed=seed, structure=structure) as (arm, _judge):
        tb = arm.robot
        arm.start()
        arm.hold()
        if not powered:
            tb.set_hydraulics(False)
        _hold(arm, tb, 0.5)
        z0 = _plate_centre(tb, rec)[2]
        rows = []
        for f in forces_n:
            tb.push_payload(np.array([0.0, 0.0, -f]), _plate_centre(tb, rec))  # type: ignore[attr-defined]
            _hold(arm, tb, hold_s)
            rows.append({"force_n": f, "give_mm": round((z0 - _plate_centre(tb, rec)[2]) * 1e3, 4)})
        tb.push_payload(None)  # type: ignore[attr-defined]
        x = np.array([r["give_mm"] for r in rows])
        y = np.array([r["force_n"] for r in rows])
        slope = float(np.dot(x, y) / np.dot(x, x)) if np.dot(x, x) > 0 else float("inf")
        return {"seed": seed, "structure": structure, "powered": powered, "pushes": rows,
                "n_per_mm": round(slope, 1)}


def _plate_centre(tb: object, rec: ReceptacleGeometry) -> np.ndarray:
    P = rec.pose_in_base() @ tb.truth().plate_pose_in_receptacle  # type: ignore[attr-defined]
    return np.asarray(P[:3, 3])


def one(seed: int, structure: str, steps_mm: tuple[float, ...], hold_s: float, stop_n: float) -> dict:
    from sims.testbed_arm import testbed_arm

    rec = ReceptacleGeometry(clearance_m=-0.004)
    with testbed_arm(rec, seed=seed, structure=structure) as (arm, _judge):
        tb = arm.robot
        s = arm.start()
        cmd = s.tool_pose.copy()
        touch_z = cmd[2, 3] - lower_until_touch(arm, cmd)
        _hold(arm, tb, SETTLE_S)
        rows = []
        for d in steps_mm:
            target = cmd.copy()
            target[2, 3] = touch_z - d * 1e-3
            arm.command(target)
            true_n, wrist_n = _hold(arm, tb, hold_s)
            rows.append({"intrusion_mm": d, "true_n": round(true_n, 1), "wrist_n": round(wrist_n, 1)})
            if true_n > stop_n:
                break
        x = np.array([r["intrusion_mm"] for r in rows])
        f = np.array([r["true_n"] for r in rows])
        slope = float(np.polyfit(x, f, 1)[0]) if len(rows) >= 2 else float("nan")
        return {"seed": seed, "structure": structure, "steps": rows, "n_per_mm": round(slope, 1)}


def _hold(arm: object, tb: object, seconds: float) -> tuple[float, float]:
    """Tick for ``seconds``; the true normal contact force and the wrist's z push, averaged over the last 0.5 s."""
    true, wrist = [], []
    n = int(round(seconds / arm.period_s))  # type: ignore[attr-defined]
    for _ in range(n):
        wrist.append(float(arm.tick().wrench_tool[2]))  # type: ignore[attr-defined]
        true.append(sum(fn for _, _, fn in tb.truth().contact_points))  # type: ignore[attr-defined]
    last = max(1, int(round(0.5 / arm.period_s)))  # type: ignore[attr-defined]
    return float(np.mean(true[-last:])), float(np.mean(wrist[-last:]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--forces-n", default="100,200,400")
    ap.add_argument("--steps-mm", default="0.25,0.5,1,2")
    ap.add_argument("--hold-s", type=float, default=2.0)
    ap.add_argument("--stop-n", type=float, default=2000.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    steps = tuple(float(v) for v in args.steps_mm.split(","))
    forces = tuple(float(v) for v in args.forces_n.split(","))
    structures = ("rigid", "compliant")
    gives = [give(seed, st, forces, args.hold_s, powered) for st in structures for powered in (True, False)
             for seed in range(args.seeds)]
    rows = [one(seed, st, steps, args.hold_s, args.stop_n) for st in structures for seed in range(args.seeds)]
    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "held_n_per_mm": {st: [g["n_per_mm"] for g in gives if g["structure"] == st and g["powered"]]
                          for st in structures},
        "locked_n_per_mm": {st: [g["n_per_mm"] for g in gives if g["structure"] == st and not g["powered"]]
                            for st in structures},
        "intrusion_n_per_mm": {st: [r["n_per_mm"] for r in rows if r["structure"] == st] for st in structures},
        "gives": gives,
        "intrusions": rows,
    }
    print(json.dumps(summary, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
