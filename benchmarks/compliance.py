"""Compliance figures of the testbed arm: a held push, and a tilted plate pressed flat (issue 13).

The plate is lowered, stiffly and slowly, onto a flat surface until the wrist
sensor's 10-reading average says 15 N; then the position layer's admittance
(:mod:`autoinsert.robot.compliance`) takes over: force-regulated along z
(``Fz = 50 N`` wanted), free in roll and pitch about the plate's lower-face
centre, stiff in x, y and yaw. ``--law hold`` (the default) creeps z at up to
0.5 mm/s until the push is 50 N and then holds the set-point while the push
stays in 42-95 N (roll and pitch: towards no moment, holding within 5 Nm);
``--law admittance`` moves the set-point with the force error all the time
(the earlier figures). The surface is the top of the receptacle's four
rails: a receptacle 4 mm *smaller* than the plate (clearance -4 mm), so the
plate's tubes land on all of them.

Figures, per trial (a seed and a starting tilt of ``--tilt-mrad`` about the
plate's x axis, roll, or its y axis, pitch):

- the push over the ``--hold-s`` seconds of compliance: mean and peak of the
  wrist sensor's 10-reading average (what the guards see) and the peak of the
  true contact force (the simulator's, one value per tick);
- the plate's tilt at the end (truth, mrad), and the push when it got there.

Targets (issue 13): mean within 10 N of 50 N, peak under 150 N over 10 s;
a plate 3 mrad out of level ends flush to 0.5 mrad with a push under 200 N.

    python benchmarks/compliance.py [--seeds 3] [--tilt-mrad 3] [--hold-s 10] [--resolver-bits 12|16]
                                    [--law hold|admittance] [--structure rigid|compliant] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np
import pinocchio as pin

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.compliance import STIFF, Compliance

PUSH_N = 50.0
TOUCH_N = 15.0
DESCENT_M_PER_TICK = 5e-5  # 5 mm/s in free space, stiff
WINDOW = 10  # readings averaged, as the trees' sensing does
#: The plain admittance: the set-point moves with the force error all the time.
PRESS_ADMITTANCE = Compliance(damping=(STIFF, STIFF, 2e4, 500.0, 500.0, STIFF), wrench_n=(0, 0, PUSH_N, 0, 0, 0),
                              filter_s=0.05)
#: Creep and hold: z creeps at up to 0.5 mm/s until the push reaches 50 N, then holds until it leaves 42-95 N;
#: roll and pitch likewise towards no moment about the lower-face centre (at up to 0.5 mrad/s, holding within
#: +-5 Nm). At each change the set-point moves to where the arm is (autoinsert.robot.sensed_arm).
PRESS_HOLD = Compliance(damping=(STIFF, STIFF, 2e3, 2e3, 2e3, STIFF), wrench_n=(0, 0, PUSH_N, 0, 0, 0),
                        filter_s=0.05, hold_below=(0, 0, 8.0, 5.0, 5.0, 0), hold_above=(0, 0, 45.0, 5.0, 5.0, 0),
                        max_rate=(STIFF, STIFF, 5e-4, 5e-4, 5e-4, STIFF))
LAWS = {"hold": PRESS_HOLD, "admittance": PRESS_ADMITTANCE}
PRESS = PRESS_HOLD


def one(seed: int, axis: int, tilt_rad: float, hold_s: float, resolver_bits: int = 12,
        press: Compliance | None = None, structure: str = "rigid") -> dict:
    from sims.testbed_arm import testbed_arm

    rec = ReceptacleGeometry(clearance_m=-0.004)
    with testbed_arm(rec, seed=seed, resolver_bits=resolver_bits, structure=structure) as (arm, _judge):
        tb = arm.robot
        s = arm.start()
        rot = np.zeros(3)
        rot[axis] = tilt_rad
        cmd = s.tool_pose.copy()
        cmd[:3, :3] = cmd[:3, :3] @ pin.exp3(rot)
        arm.command(cmd)
        for _ in range(200):
            arm.tick()
        start_tilt = _tilt_mrad(tb)
        lower_until_touch(arm, cmd)
        arm.hold()
        arm.comply(press or PRESS)
        wrist, true = [], []
        for _ in range(int(round(hold_s / arm.period_s))):
            wrist.append(float(arm.tick().wrench_tool[2]))
            true.append(float(tb.truth().contact_wrench_tool[2]))
        avg = np.convolve(np.array(wrist), np.ones(WINDOW) / WINDOW, mode="valid")
        end_tilt = _tilt_mrad(tb)
        return {
            "seed": seed, "axis": "roll" if axis == 0 else "pitch",
            "start_tilt_mrad": round(start_tilt[axis], 2),
            "end_tilt_mrad": [round(v, 2) for v in end_tilt[:2]],
            "push_mean_n": round(float(avg.mean()), 1), "push_peak_n": round(float(avg.max()), 1),
            "push_mean_last_5s_n": round(float(avg[len(avg) // 2:].mean()), 1),
            "true_peak_n": round(max(true), 1), "end_push_n": round(float(avg[-1]), 1),
        }


def lower_until_touch(arm: object, cmd: np.ndarray) -> float:
    """Lower the tool pose ``cmd`` stiffly at 5 mm/s until the wrist's 10-reading average push passes 15 N (or
    80 mm); returns how far [m] the set-point went down."""
    readings: list[float] = []
    down = 0.0
    while down < 0.08:
        down += DESCENT_M_PER_TICK
        low = cmd.copy()
        low[2, 3] -= down
        arm.command(low)  # type: ignore[attr-defined]
        readings.append(float(arm.tick().wrench_tool[2]))  # type: ignore[attr-defined]
        if np.mean(readings[-WINDOW:]) > TOUCH_N:
            break
    return down


def _tilt_mrad(tb: object) -> np.ndarray:
    P = tb.truth().plate_pose_in_receptacle  # type: ignore[attr-defined]
    return pin.log3(P[:3, :3]) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--tilt-mrad", type=float, default=3.0)
    ap.add_argument("--hold-s", type=float, default=10.0)
    ap.add_argument("--resolver-bits", type=int, choices=(12, 16), default=12,
                    help="the testbed's resolvers (12 as shipped, 16 the thesis' upgrade)")
    ap.add_argument("--law", choices=tuple(LAWS), default="hold",
                    help="hold: creep to the push, then hold it in its band (default); admittance: the plain one")
    ap.add_argument("--structure", choices=("rigid", "compliant"), default="rigid",
                    help="the testbed's structure (sims.testbed_arm.STRUCTURES)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [one(seed, axis, args.tilt_mrad * 1e-3, args.hold_s, args.resolver_bits, LAWS[args.law], args.structure)
            for axis in (0, 1) for seed in range(args.seeds)]
    flush = [max(abs(v) for v in r["end_tilt_mrad"]) for r in rows]
    summary = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "resolver_bits": args.resolver_bits, "law": args.law, "structure": args.structure,
        "push_mean_n": [r["push_mean_n"] for r in rows], "push_peak_n": [r["push_peak_n"] for r in rows],
        "hold_target_met": all(abs(r["push_mean_n"] - PUSH_N) <= 10 and r["push_peak_n"] < 150 for r in rows),
        "end_tilt_max_mrad": [round(f, 2) for f in flush],
        "flush_target_met": all(f <= 0.5 for f in flush) and all(r["push_peak_n"] < 200 for r in rows),
        "trials": rows,
    }
    print(json.dumps(summary, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
