"""How precisely can the testbed arm place the plate level over the seat, even when told where the receptacle is?

A limit study of the hydraulic arm, not of a tree: for each seeded trial
(misalignment drawn as a campaign draws it) the plate is commanded level,
35 mm above its seat, and the command is corrected ``--iterations`` times with
the simulator's *truth* of where the plate is (a perfect external measurement
of position and orientation, which no sensor on the real rig gives). Then the
corrected command is lowered straight down at 2 mm/s until the floor or a rail
pushes back, and the plate is judged. What is left after the corrections is
the arm's own placement scatter under BSC+GEC: resolver quantization (12-bit,
about a millimetre at the plate), stiction, and the configuration-dependent
part of its kinematic error between the hover and the seat.

Prints one JSON object: per clearance, the residual at the hover (position mm,
orientation mrad: RMS and max over the trials), the error at the end of the
descent, and how many plates seated.

    python benchmarks/placement_limit.py [--n 8] [--clearance-mm 1,3,10] [--iterations 6] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np
import pinocchio as pin

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.trials.campaign import DEFAULT_MISALIGN
from autoinsert.trials.seeds import misalign_rng, trial_seed
from autoinsert.trials.spec import Misalignment, parse_misalign

HOVER_M = 0.035
DESCENT_M_PER_TICK = 2e-5  # 2 mm/s
STOP_FORCE_N = 150.0


def _errors(T: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error [mm] and orientation error (rotation vector) [mrad] of the true plate pose ``T``."""
    return (T[:3, 3] - target[:3, 3]) * 1e3, pin.log3(target[:3, :3].T @ T[:3, :3]) * 1e3


def one(clearance_m: float, seed: int, index: int, iterations: int) -> dict:
    from sims.testbed_arm import testbed_arm

    mis = Misalignment(parse_misalign(DEFAULT_MISALIGN)).draw(misalign_rng(seed, index))
    rec = ReceptacleGeometry(clearance_m=clearance_m, misalign=mis)
    with testbed_arm(rec, seed=trial_seed(seed, index)) as (arm, judge):
        arm.start()
        tb = arm.robot
        R = rec.pose_in_base()  # the true receptacle: the oracle's knowledge
        plate_in_tool = rec.plate.plate_in_tool()
        target = np.eye(4)
        target[2, 3] = HOVER_M
        cmd = R @ target @ np.linalg.inv(plate_in_tool)
        for _ in range(iterations):
            arm.command(cmd)
            for _ in range(250):
                arm.tick()
            T = tb.truth().plate_pose_in_receptacle
            cmd = cmd @ plate_in_tool @ np.linalg.inv(T) @ target @ np.linalg.inv(plate_in_tool)
        arm.command(cmd)
        for _ in range(250):
            arm.tick()
        hover_p, hover_r = _errors(tb.truth().plate_pose_in_receptacle, target)
        force = 0.0
        for i in range(int((HOVER_M + 0.003) / DESCENT_M_PER_TICK)):
            low = cmd.copy()
            low[:3, 3] -= R[:3, 2] * DESCENT_M_PER_TICK * i
            arm.command(low)
            s = arm.tick()
            force = float(np.linalg.norm(s.wrench_tool[:3]))
            if force > STOP_FORCE_N:
                break
        seat = np.eye(4)
        end_p, end_r = _errors(tb.truth().plate_pose_in_receptacle, seat)
        check = judge()
    return {"index": index, "hover_mm": hover_p.tolist(), "hover_mrad": hover_r.tolist(), "end_xy_mm": end_p[:2].tolist(),
            "end_yaw_mrad": float(end_r[2]), "seated": check.seated, "detail": check.detail}


def summary(rows: list[dict]) -> dict:
    hp = np.array([r["hover_mm"] for r in rows])
    hr = np.array([r["hover_mrad"] for r in rows])
    ep = np.array([r["end_xy_mm"] for r in rows])
    ey = np.array([r["end_yaw_mrad"] for r in rows])
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))  # noqa: E731
    return {
        "n": len(rows),
        "seated": int(sum(r["seated"] for r in rows)),
        "hover_position_mm_rms_xyz": [round(rms(hp[:, k]), 2) for k in range(3)],
        "hover_orientation_mrad_rms_xyz": [round(rms(hr[:, k]), 2) for k in range(3)],
        "hover_position_mm_max": round(float(np.max(np.linalg.norm(hp, axis=1))), 2),
        "end_xy_mm_rms": [round(rms(ep[:, k]), 2) for k in range(2)],
        "end_yaw_mrad_rms": round(rms(ey), 2),
        "failures": sorted({r["detail"] for r in rows if not r["seated"]})[:3],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--clearance-mm", default="1,3,10")
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    out: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version()}, "seed": a.seed,
                 "iterations": a.iterations, "clearances": {}}
    for c in (float(v) for v in a.clearance_mm.split(",")):
        rows = [one(c * 1e-3, a.seed, i, a.iterations) for i in range(a.n)]
        out["clearances"][f"{c:g}"] = summary(rows)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
