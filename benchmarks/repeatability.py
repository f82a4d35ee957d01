"""Repeatability of the arm under legacy PI and under Base Sensor Control (thesis section 3.2.2).

The thesis' experiment: command a reference joint configuration, move away to
an arbitrary configuration, command the reference again, and mark where the
tool comes to rest; the scatter of the marks is the repeatability. Thesis
figures: PI 14.3 mm RMS (21.0 mm max), BSC 3.0 mm RMS (5.5 mm max), a factor
of 4.73; the 12-bit resolvers set a floor of about 2 mm RMS over the
workspace.

Here: the testbed holding the plate (no receptacle, so nothing collides), the
reference is the testbed's ready pose as the resolvers read it; each return
first moves to a random configuration (seeded, uniform within +-amplitude on
every joint), dwells there, comes back, dwells for a fixed settling time, and
the simulator's TRUE tool position is recorded. Motions are slew-limited
straight lines in joint space (all joints arriving together). The scatter is
the distance of each return from the mean of the returns. Both controllers see
the same random configurations and the same sensor-noise seed. The controller
is reset once, at the reference (BSC takes its gravity reference there).

``resolver_limit_rms_mm`` is the scatter the resolvers alone allow at the
reference: each joint uniformly anywhere within its count, through the nominal
Jacobian. ``--ablation`` also runs BSC with the base-sensor estimate switched
off (``estimate_weight`` all zero, the same cascade otherwise) to show what the
torque feedback itself contributes.

    python benchmarks/repeatability.py [--quick] [--returns N] [--seed S] [--ablation]
"""

from __future__ import annotations

import argparse
import json
import time


from autoinsert.robot.bsc import BaseSensorControl, BSCGains
from autoinsert.robot.model import default_model
from autoinsert.robot.pi import JointPI
from sims.accuracy import repeatability, resolver_limit_rms_mm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--returns", type=int, default=30, help="returns to the reference per controller (thesis-like: 30)")
    ap.add_argument("--quick", action="store_true", help="8 returns (a smoke run; the figures are noisier)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random configurations and of the sensor noise")
    ap.add_argument("--amplitude-deg", type=float, default=15.0, help="random excursion per joint, +- [deg]")
    ap.add_argument("--speed-deg-s", type=float, default=10.0, help="joint slew limit of the motions [deg/s]")
    ap.add_argument("--settle-s", type=float, default=2.5, help="dwell at the reference before recording [s]")
    ap.add_argument("--ablation", action="store_true", help="also run BSC with the base-sensor estimate switched off")
    args = ap.parse_args()
    returns = 8 if args.quick else args.returns
    if returns < 2:
        ap.error(f"--returns: need at least 2 returns for a scatter, got {returns}")
    common = dict(returns=returns, seed=args.seed, amplitude_deg=args.amplitude_deg, speed_deg_s=args.speed_deg_s,
                  dwell_away_s=1.0, settle_s=args.settle_s)
    t0 = time.perf_counter()
    pi = repeatability(JointPI, **common)
    bsc = repeatability(BaseSensorControl, **common)
    out: dict[str, object] = {
        "repeatability_pi_rms_mm": round(pi["rms_mm"], 2),
        "repeatability_pi_max_mm": round(pi["max_mm"], 2),
        "repeatability_bsc_rms_mm": round(bsc["rms_mm"], 2),
        "repeatability_bsc_max_mm": round(bsc["max_mm"], 2),
        "ratio": round(pi["rms_mm"] / bsc["rms_mm"], 2),
        "resolver_limit_rms_mm": round(resolver_limit_rms_mm(pi["q_ref_rad"], default_model().resolver_step_rad), 2),
        "pi_final_error_counts_rms": pi["final_error_counts_rms"],
        "bsc_final_error_counts_rms": bsc["final_error_counts_rms"],
    }
    if args.ablation:
        no_est = BSCGains(estimate_weight=(0.0,) * 6)
        abl = repeatability(lambda: BaseSensorControl(no_est), **common)
        out["repeatability_bsc_no_estimate_rms_mm"] = round(abl["rms_mm"], 2)
        out["repeatability_bsc_no_estimate_max_mm"] = round(abl["max_mm"], 2)
    out.update({
        "returns": returns, "seed": args.seed, "amplitude_deg": args.amplitude_deg,
        "speed_deg_s": args.speed_deg_s, "settle_s": args.settle_s,
        "wall_s": round(time.perf_counter() - t0, 1),
    })
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
