"""The real-time loop over the VME register path: compute, transfers and jitter per 10 ms tick.

The controller runs as it would on the rack: :class:`~autoinsert.robot.vme.VmeRobot`
on a TCP link to the register-level emulator (a separate process, so that
the emulated PLCs and physics do not share the controller's interpreter),
paced by the 10 ms :class:`~autoinsert.robot.vme.RtLoop` (absolute deadlines,
GC out of the loop, SCHED_FIFO when permitted). What runs in the loop, every tick:

- the position layer with BSC+GEC (slew, GEC-corrected IK step, the BSC
  cascade), commanding a 2 cm square in the vertical plane, one side per second;
- contact estimation's share (default ``--contact worker``): the tick's wrist
  reading is posted to shared memory and the latest verdict read back. The
  estimation itself (wrist calibration, gravity compensation,
  :class:`~autoinsert.perception.contact.ContactEstimator`) runs in a separate
  process at normal priority on the latest reading (readings that arrive while
  it works are skipped). By default the worker adds a synthetic 100 N / 10 Nm
  push to every reading, so it runs the estimator's in-contact path (10-40 ms
  an estimate) the whole time: the verdict the loop holds is a few ticks old,
  and the figures say how old. ``--worker-free-space`` feeds it the readings
  as they are (the arm is in free space: the no-contact path).
- ``--contact inline`` runs the estimation inside the loop on every tick
  instead (free space, so the no-contact path; its in-contact cost is then
  measured separately, off the loop, on the same readings with the push);
  ``--contact off`` (``--no-contact``) leaves it out.

Figures (JSON with ``--json``): compute per tick (read returned -> write
called: everything above the robot interface), split into position layer and
contact estimation; 16-bit transfers per tick; I/O time; wake-up jitter;
deadline misses (counted over the whole run: here a miss does not stop the
loop, as it would by default). Targets: compute <= 1 ms, <= 50 transfers,
no misses on an idle machine.

    python benchmarks/vme_loop.py [--ticks 10000] [--emulator-clock realtime|lockstep] [--fifo 50]
        [--contact worker|inline|off] [--worker-free-space] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from typing import Any

import numpy as np

from autoinsert.robot.cartesian import PositionLayer
from autoinsert.robot.vme import VmeConfig, open_robot


def _gec(seed: int = 2024):
    """A GEC calibration of the default testbed from a simulated 400-pose theodolite log (as the CLI's default)."""
    from autoinsert.robot.gec import fit_gec
    from sims.theodolite import sample_configurations, theodolite_log

    rng = np.random.default_rng(seed)
    q = sample_configurations(400, rng)
    payloads = [("empty", "plate", "heavy")[i % 3] for i in range(400)]
    log = theodolite_log(q, payloads, seed=seed)
    return fit_gec(log.subset(np.arange(350)), 2, holdout=log.subset(np.arange(350, 400)))


class ContactStage:
    """Wrist calibration -> gravity compensation -> contact estimate, on each tick's bridges (public perception API)."""

    def __init__(self, seed: int = 0) -> None:
        from autoinsert.fixture import ReceptacleGeometry
        from autoinsert.perception.contact import ContactEstimator, plate_in_sensor
        from autoinsert.perception.wrist import GravityCompensator, WristReading, combination_vector
        from sims.wrist_experiment import calibrate_wrist
        from autoinsert.robot.kinematics import Kinematics

        self.cal = calibrate_wrist(seed=seed)
        self.rec = ReceptacleGeometry()
        self.estimator = ContactEstimator(self.rec.plate.boxes_in_plate(), plate_in_sensor(self.rec.plate),
                                          self.rec.boxes_in_receptacle())
        self.gravity = GravityCompensator.for_model(self.cal.payload)
        self.kin = Kinematics(None, "plate")
        self._comb = combination_vector
        self._reading = WristReading
        self._R_inv = np.linalg.inv(self.rec.pose_in_base())
        self._plate_in_tool = self.rec.plate.plate_in_tool()
        self.kinds: dict[str, int] = {}
        self.times: list[float] = []

    def estimate(self, q_rad: np.ndarray, bridges_v: np.ndarray, push: np.ndarray | None = None) -> Any:
        reading = self.cal.reading_from_mean(self._comb(bridges_v), 1)
        contact = self.gravity.contact_wrench(reading, q_rad)
        if push is not None:
            contact = self._reading(contact.wrench + push, contact.covariance, contact.n_readings)
        p = self.kin.frame_pose(q_rad, "tool")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = p.rotation, p.position_m
        return self.estimator.estimate(contact, self._R_inv @ T @ self._plate_in_tool)

    def __call__(self, state: Any) -> None:
        t0 = time.perf_counter()
        e = self.estimate(state.q_rad, state.wrist_bridges_v)
        self.times.append(time.perf_counter() - t0)
        self.kinds[e.kind] = self.kinds.get(e.kind, 0) + 1


_VERDICTS = ("no_contact", "point", "multi", "ill_conditioned")


def _contact_worker(inp: Any, out: Any, seed: int, push: list[float] | None, stop: Any) -> None:
    """The contact-estimation process: estimate on the latest reading the loop posted, publish the verdict.

    ``inp``: [seq, q(6), bridges(8)] written by the loop (seq last); ``out``:
    [seq of the reading used, verdict code, estimates done, busy s]. Readings
    that arrive while an estimate runs are skipped (only the latest counts).
    """
    os.nice(5)  # below the loop and the emulator, which run SCHED_FIFO when permitted
    stage = ContactStage(seed)
    p = np.asarray(push, dtype=float) if push is not None else None
    done, busy, last = 0, 0.0, -1.0
    while not stop.is_set():
        seq = inp[0]
        if seq == last:
            time.sleep(0.001)
            continue
        q = np.array(inp[1:7])
        br = np.array(inp[7:15])
        if inp[0] != seq:  # overwritten while copying: take the next one
            continue
        t0 = time.perf_counter()
        e = stage.estimate(q, br, push=p)
        busy += time.perf_counter() - t0
        done += 1
        last = seq
        out[1] = float(_VERDICTS.index(e.kind)) if e.kind in _VERDICTS else -1.0
        out[2] = float(done)
        out[3] = busy
        out[0] = seq  # published last
        stage.times.append(time.perf_counter() - t0)
        stage.kinds[e.kind] = stage.kinds.get(e.kind, 0) + 1
    out[4] = float(np.percentile(np.array(stage.times) * 1e3, 50)) if stage.times else 0.0
    out[5] = float(np.percentile(np.array(stage.times) * 1e3, 99)) if stage.times else 0.0
    out[6] = float(np.max(stage.times) * 1e3) if stage.times else 0.0


class ContactWorkerClient:
    """The loop's side of the worker: post each tick's reading, read the latest verdict (a few microseconds)."""

    def __init__(self, seed: int, push: list[float] | None) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # a fresh interpreter: no state shared with the controller
        self.inp = ctx.Array("d", 15, lock=False)
        self.out = ctx.Array("d", 8, lock=False)
        self.inp[0] = -1.0
        self.out[0] = -1.0
        self.stop = ctx.Event()
        self.proc = ctx.Process(target=_contact_worker, args=(self.inp, self.out, seed, push, self.stop), daemon=True)
        self.proc.start()
        self.tick = 0
        self.ages: list[int] = []
        self.verdicts: dict[str, int] = {}

    def wait_ready(self, timeout_s: float = 120.0) -> None:
        """Post one reading (the folded pose, zero bridges) and wait for the first verdict: set-up is off the clock."""
        self.inp[1:7] = [0.0, -0.6, 2.0, -1.35, 0.0, 0.0]
        self.inp[7:15] = [0.0] * 8
        self.inp[0] = 0.0
        t0 = time.monotonic()
        while self.out[0] < 0 and time.monotonic() - t0 < timeout_s:
            time.sleep(0.05)

    def __call__(self, state: Any) -> None:
        self.tick += 1
        inp = self.inp
        inp[1:7] = state.q_rad.tolist()
        inp[7:15] = state.wrist_bridges_v.tolist()
        inp[0] = float(self.tick)
        used = self.out[0]
        if used >= 0:
            self.ages.append(self.tick - int(used))  # how many ticks old the verdict the loop holds is
            k = int(self.out[1])
            name = _VERDICTS[k] if 0 <= k < len(_VERDICTS) else "other"
            self.verdicts[name] = self.verdicts.get(name, 0) + 1

    def close(self) -> dict[str, Any]:
        self.stop.set()
        self.proc.join(timeout=30)
        ages = np.array(self.ages) if self.ages else np.zeros(1)
        done = int(self.out[2]) - 1  # without the set-up estimate of wait_ready()
        return {
            "estimates": done,
            "estimate_ms": {"p50": round(self.out[4], 3), "p99": round(self.out[5], 3), "max": round(self.out[6], 3)},
            "busy_s": round(self.out[3], 2),
            "verdict_age_ticks": {"p50": float(np.percentile(ages, 50)), "p99": float(np.percentile(ages, 99)),
                                  "max": int(ages.max())},
            "verdicts_seen_by_loop": self.verdicts,
        }


def _pct(v: Any) -> dict[str, float]:
    a = np.asarray(v, dtype=float) * 1e3
    if a.size == 0:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    return {"p50": round(float(np.percentile(a, 50)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "max": round(float(a.max()), 4)}


def start_emulator(clock: str, seed: int) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "sims.vme_emulator", "--port", "0", "--once", "--clock", clock,
                             "--seed", str(seed), "--payload", "plate"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    url = proc.stdout.readline().strip() if proc.stdout else ""
    if not url.startswith("tcp://"):
        proc.kill()
        raise RuntimeError("the emulator process did not start")
    return proc, url


def _fifo_process(pid: int, prio: int) -> str:
    """Put every thread of the emulator process on SCHED_FIFO (its replies are the controller's I/O)."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        for tid in tids:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
        return f"SCHED_FIFO {prio} ({len(tids)} threads)"
    except (OSError, AttributeError) as exc:
        return f"SCHED_OTHER (SCHED_FIFO: {exc})"


PUSH = [0.0, 0.0, 100.0, 10.0, 0.0, 0.0]  # the synthetic contact added in the worker: 100 N under the plate, 10 Nm about x


def run(ticks: int, clock: str, fifo: int | None, contact: str, seed: int, progress: bool = False,
        worker_push: bool = True) -> dict[str, Any]:
    t_setup = time.perf_counter()
    gec = _gec()
    stage = None
    stage_error = None
    worker = None
    if contact == "worker":
        worker = ContactWorkerClient(seed, PUSH if worker_push else None)
        worker.wait_ready()
    if contact == "inline":
        try:
            stage = ContactStage(seed)
        except Exception as exc:  # noqa: BLE001 - report, do not hide, an API that changed under us
            stage_error = f"{type(exc).__name__}: {exc}"
    setup_s = time.perf_counter() - t_setup
    proc, url = start_emulator(clock, seed)
    emulator_sched = "SCHED_OTHER"
    if fifo is not None:
        emulator_sched = _fifo_process(proc.pid, max(1, fifo - 1))
    q = f"?fifo={fifo}" if fifo is not None else ""
    # count deadline misses over the whole run instead of stopping at the first (the backend's default faults)
    robot = open_robot(url + q, VmeConfig(fault_on_deadline_miss=False))
    try:
        robot.configure()
        robot.activate()
        layer = PositionLayer(robot, "bsc+gec", gec=gec)
        if stage is not None:
            layer._observers.append(stage)  # runs after each read, inside the measured compute window
        if worker is not None:
            layer._observers.append(worker)  # posting the reading and reading the verdict: inside the window
        layer.start()
        home = layer.tool_pose()
        corners = [np.array(c) for c in ((0.0, 0.0, 0.0), (0.02, 0.0, 0.0), (0.02, 0.0, 0.02), (0.0, 0.0, 0.02))]
        k = 0
        while k < ticks:
            T = home.copy()
            T[:3, 3] += corners[(k // 100) % 4]
            layer.command(T)
            for _ in range(min(100, ticks - k)):
                s = layer.tick()
                k += 1
                if s.faults:
                    break
            if s.faults:
                break
            if progress and k % 1000 == 0:
                print(f"  {k} ticks", file=sys.stderr)
        report = robot.report()
    finally:
        robot.shutdown()
        worker_out = worker.close() if worker is not None else None
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    out: dict[str, Any] = {
        "ticks": report["ticks"],
        "period_ms": 10.0,
        "controller": "bsc+gec",
        "emulator": f"separate process, {clock} clock",
        "compute_ms": {"p50": report["compute_ms_p50"], "p99": report["compute_ms_p99"], "max": report["compute_ms_max"]},
        "transfers_per_tick": {"max": report["transfers_per_tick_max"], "mean": report["transfers_per_tick_mean"]},
        "count_rereads": report["count_rereads"],
        "io_ms": {"p50": report["io_ms_p50"], "p99": report["io_ms_p99"], "max": report["io_ms_max"]},
        "jitter_ms": {"p99": report["jitter_ms_p99"], "max": report["jitter_ms_max"]},
        "deadline_misses": report["deadline_misses"],
        "worst_late_ms": report["worst_late_ms"],
        "faults": report["faults"],
        "fault_detail": report["fault_detail"],
        "sched": report["sched"],
        "emulator_sched": emulator_sched,
        "gc": report["gc"],
        "setup_s": round(setup_s, 2),
    }
    out["contact_estimation"] = {"worker": "in a separate process (spawned, nice 5, normal scheduling), on the latest "
                                           "reading; the loop posts the reading and reads the latest verdict",
                                 "inline": "in the loop, on every tick's reading", "off": "off"}[contact]
    if worker_out is not None:
        out["contact_worker"] = worker_out
        out["contact_worker"]["input"] = ("each tick's wrist reading plus a synthetic 100 N / 10 Nm push (the in-contact path)"
                                         if worker_push else "each tick's wrist reading (free space: the no-contact path)")
    if stage is not None:
        out["compute_contact_ms"] = _pct(stage.times)
        out["contact_verdicts"] = stage.kinds
        # off the loop: the estimator in contact (a synthetic 100 N push under the plate, 10 Nm about x)
        ts = []
        q0 = np.array([0.0, -0.6, 2.0, -1.35, 0.0, 0.0])
        from sims.testbed import PybulletTestbed, TestbedConfig

        with PybulletTestbed(TestbedConfig(seed=seed)) as tb:
            tb.configure()
            st = tb.read()
            for _ in range(50):
                t0 = time.perf_counter()
                stage.estimate(st.q_rad if st is not None else q0, st.wrist_bridges_v,
                               push=np.array([0.0, 0.0, 100.0, 10.0, 0.0, 0.0]))
                ts.append(time.perf_counter() - t0)
        out["contact_estimate_in_contact_ms"] = _pct(ts)
        n = min(len(stage.times), report["ticks"])
        out["compute_position_layer_ms_p50_estimate"] = round(max(0.0, report["compute_ms_p50"] - out["compute_contact_ms"]["p50"]), 4)
        out["contact_samples"] = n
    elif stage_error:
        out["contact_estimation"] = stage_error
    out["targets"] = {"compute_ms_p99_max": 1.0, "transfers_per_tick_max": 50, "deadline_misses": 0}
    out["meets"] = {
        "compute": out["compute_ms"]["p99"] <= 1.0,
        "transfers": out["transfers_per_tick"]["max"] <= 50,
        "deadline_misses": out["deadline_misses"] == 0,
    }
    out["machine"] = {"cpu_count": os.cpu_count(), "python": platform.python_version(), "load_avg": os.getloadavg()}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, default=10_000)
    p.add_argument("--emulator-clock", choices=("realtime", "lockstep"), default="realtime")
    p.add_argument("--fifo", type=int, default=None,
                   help="ask for SCHED_FIFO at this priority (and one below for the emulator's threads)")
    p.add_argument("--contact", choices=("worker", "inline", "off"), default="worker",
                   help="contact estimation in a separate process (default), inside the loop, or not at all")
    p.add_argument("--no-contact", action="store_true", help="same as --contact off")
    p.add_argument("--worker-free-space", action="store_true",
                   help="the worker estimates on the readings as they are (no synthetic push)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.ticks < 10:
        print("vme_loop: --ticks must be at least 10", file=sys.stderr)
        return 2
    contact = "off" if args.no_contact else args.contact
    out = run(args.ticks, args.emulator_clock, args.fifo, contact, args.seed, progress=not args.json,
              worker_push=not args.worker_free_space)
    if args.json:
        print(json.dumps(out))
    else:
        c, t, j = out["compute_ms"], out["transfers_per_tick"], out["jitter_ms"]
        print(f"{out['ticks']} ticks of {out['controller']} over the VME register path ({out['emulator']}), {out['sched']}")
        print(f"  compute per tick   p50 {c['p50']:.3f}  p99 {c['p99']:.3f}  max {c['max']:.3f} ms  (target <= 1 ms)")
        if "contact_worker" in out:
            w = out["contact_worker"]
            print(f"    contact estimation {out['contact_estimation']}: {w['estimates']} estimates, "
                  f"p50 {w['estimate_ms']['p50']:.1f} ms each ({w['input']}); verdict age p50 "
                  f"{w['verdict_age_ticks']['p50']:.0f} / max {w['verdict_age_ticks']['max']} ticks")
        if "compute_contact_ms" in out:
            cc, ci = out["compute_contact_ms"], out["contact_estimate_in_contact_ms"]
            print(f"    of which contact estimation (no contact)  p50 {cc['p50']:.3f}  p99 {cc['p99']:.3f} ms;"
                  f" in contact (off the loop) p50 {ci['p50']:.1f}  p99 {ci['p99']:.1f} ms")
        elif "contact_worker" not in out:
            print(f"    contact estimation: {out['contact_estimation']}")
        print(f"  transfers per tick max {t['max']}  mean {t['mean']}  (target <= 50); count re-reads {out['count_rereads']}")
        print(f"  I/O per tick p50 {out['io_ms']['p50']:.3f}  p99 {out['io_ms']['p99']:.3f} ms")
        print(f"  jitter p99 {j['p99']:.3f}  max {j['max']:.3f} ms; deadline misses {out['deadline_misses']} "
              f"(worst {out['worst_late_ms']:.2f} ms late); faults {out['faults'] or 'none'}")
        print(f"  machine: {out['machine']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
