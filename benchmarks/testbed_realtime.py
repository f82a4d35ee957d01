"""Real-time factor of the pybullet testbed: simulated seconds per wall-clock second, one core.

The full testbed: the arm with hydraulic joints and friction, the gripped
plate, the receptacle, resolvers, base sensor and wrist bridges, driven by the
legacy PI controller (the controller's own compute is included, as in a
campaign). Two phases: free motion above the receptacle, and the position
drop with the plate in contact with the fixture. Each phase reports simulated
seconds per wall-clock second and per CPU second of this process (on a shared
machine the CPU figure is the one-core capacity; the wall figure includes
time the scheduler gave to other jobs).

    python benchmarks/testbed_realtime.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from autoinsert.drop_job import run_drop
from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.pi import JointPI
from sims.testbed import PybulletTestbed, TestbedConfig


def free_motion(seconds: float) -> tuple[float, float]:
    with PybulletTestbed(TestbedConfig()) as tb:
        tb.configure()
        tb.activate()
        s = tb.read()
        q0 = s.q_rad.copy()
        pi = JointPI()
        n = int(seconds / tb.period_s)
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(n):
            q_cmd = q0 + 0.05 * np.sin(2 * np.pi * 0.2 * k * tb.period_s) * np.array([1, 0.5, 0.5, 0.5, 1, 1])
            tb.write(pi.step(s.q_rad, q_cmd))
            s = tb.read()
        sim = n * tb.period_s
        return sim / (time.perf_counter() - t0), sim / (time.process_time() - c0)


def in_contact() -> tuple[float, float, float]:
    rec = ReceptacleGeometry()
    with PybulletTestbed(TestbedConfig(receptacle=rec)) as tb:
        tb.configure()
        tb.activate()
        c0 = time.process_time()
        out = run_drop(tb, rec, tb.truth, hold_s=5.0)
        return out.sim_time_s / out.wall_time_s, out.sim_time_s / (time.process_time() - c0), out.sim_time_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of free motion")
    args = ap.parse_args()
    free, free_cpu = free_motion(args.seconds)
    contact, contact_cpu, contact_s = in_contact()
    print(json.dumps({
        "free_motion_realtime_factor": round(free, 2),
        "drop_with_contact_realtime_factor": round(contact, 2),
        "free_motion_per_cpu_second": round(free_cpu, 2),
        "drop_with_contact_per_cpu_second": round(contact_cpu, 2),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "drop_simulated_s": contact_s,
        "cores_used": 1,
        "machine_cores": os.cpu_count(),
        "python": platform.python_version(),
    }, indent=1))


if __name__ == "__main__":
    main()
