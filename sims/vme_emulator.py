"""The VME register map of the Titan II controller, emulated over TCP and backed by the pybullet testbed.

``autoinsert hw emulate --port 7600`` (or ``python -m sims.vme_emulator``)
serves, on 127.0.0.1 only unless told otherwise, the registers a VME master
sees (:mod:`autoinsert.robot.vme.pmac`, :mod:`autoinsert.robot.vme.adc`) with
the wire protocol of :mod:`autoinsert.robot.vme.tcp`. Behind them:

- **PMAC PLCs**, scanning every ``plc_scan_s`` (1 ms): PLC 1 copies the
  encoder counters (the testbed's resolver readings, 4096 counts per
  revolution, 24-bit signed) into the DPRAM, high word with ``BUSY`` first,
  then the low word, then the high word with the scan's sequence number, and
  bumps the heartbeat; PLC 2 copies the DAC words to the servovalves (the
  testbed's ``write``); PLC 3 is the host watchdog: if the host's watchdog
  word has not changed for ``watchdog_s`` while a DAC word is non-zero, it
  zeroes the DACs, opens the solenoid interlock and sets bit 15 of the
  heartbeat word (latched until the host writes 0 to the watchdog word).
- **Data Translation ADC**: a scan converts one channel every
  ``adc_channel_s`` (10 us, *chosen*) from the start-conversion write; the
  status word counts the channels done. Channels 1-6 carry the AMTI
  amplifier volts of the testbed's base wrench, 7-8 ground, 9-16 the wrist
  bridges; 16-bit two's complement at +-10 V (saturating).
- **Hydraulic solenoid**: digital output bit 0 of the ADC board, in series
  with the PMAC interlock (closed while the PLCs scan and PLC 3 has not
  tripped; it drops ``interlock_hold_s`` after the last scan).

Clocks
------
``lockstep`` (default): the emulated world advances one 10 ms period when
the controller sends ``SYNC`` at the start of its tick; between syncs
virtual time advances ``transfer_s`` (10 us, the thesis' figure) per served
transfer, which paces the ADC and the PLC scans. Runs are deterministic and
as fast as the physics. ``realtime``: a thread steps the physics every 10 ms
of the monotonic clock and the PLCs scan by wall time, asynchronous to the
controller, as on the real bus.

The controller role gets registers only, nothing the hardware would not
give. A second controller is refused while one is connected. Observers
(``role`` 1) may ask for the simulation truth (``TRUTH``), to judge a run.
When the controller disconnects, the emulator does what the watchdog would:
DAC outputs to zero, solenoid off.

Fault injection for tests (:class:`FaultInjection`): PLCs stopped (stale
heartbeat), a frozen encoder counter, a stalled copy, an ADC that never
finishes, bus errors at chosen addresses, PLC copies interleaved word by word
with the host's transfers (half-updated counts), and dropping the controller.
"""

from __future__ import annotations

import argparse
import contextlib
import ipaddress
import json
import math
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from autoinsert.fixture import seat_check
from autoinsert.robot.interface import ValveCommand
from autoinsert.robot.vme.adc import (
    ADC_BUSY,
    ADC_DONE,
    DOUT_SOLENOID,
    AdcLayout,
    BaseSensorCalibration,
    volts_to_counts,
)
from autoinsert.robot.vme.backend import HEARTBEAT_MASK, HEARTBEAT_TRIPPED
from autoinsert.robot.vme.link import AddressSpace, Status
from autoinsert.robot.vme.pmac import PmacLayout, dac_volts, plc_encoder_writes
from autoinsert.robot.vme.tcp import (
    FLAG_LOCKSTEP,
    MAGIC,
    OP_BYE,
    OP_HELLO,
    OP_READ,
    OP_SYNC,
    OP_STAGE,
    OP_TRUTH,
    OP_WRITE,
    PROTOCOL_VERSION,
    REPLY,
    REQUEST,
    ROLE_CONTROLLER,
    ROLE_OBSERVER,
    TcpLink,
)

from .testbed import PybulletTestbed, TestbedConfig

__all__ = [
    "EmulatorConfig",
    "FaultInjection",
    "VmeEmulator",
    "EmulatorServer",
    "running_emulator",
    "is_loopback",
    "main",
]

CLOCKS = ("lockstep", "realtime")
THEODOLITE_SIGMA_M = 0.29e-3  # per axis (docs/measurement_logs.md)


@dataclass(frozen=True)
class EmulatorConfig:
    """The emulated cards, their timing and the world behind them."""

    testbed: TestbedConfig = field(default_factory=TestbedConfig)
    pmac: PmacLayout = field(default_factory=PmacLayout)
    adc: AdcLayout = field(default_factory=AdcLayout)
    base_sensor: BaseSensorCalibration = field(default_factory=BaseSensorCalibration)
    clock: str = "lockstep"
    plc_scan_s: float = 1e-3
    transfer_s: float = 10e-6
    adc_channel_s: float = 10e-6
    watchdog_s: float = 0.1
    interlock_hold_s: float = 0.05

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"EmulatorConfig.clock: expected one of {', '.join(CLOCKS)}, got {self.clock!r}")
        for name in ("plc_scan_s", "transfer_s", "adc_channel_s", "watchdog_s", "interlock_hold_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"EmulatorConfig.{name}: expected a time > 0 s, got {v!r}")


@dataclass
class FaultInjection:
    """Faults a test can switch on while the emulator runs (all off by default)."""

    plc_stopped: bool = False  # no scans: heartbeat stale, no copies either way
    frozen_encoders: set[int] = field(default_factory=set)  # encoder counters (0-based joints) stuck
    stalled_copies: set[int] = field(default_factory=set)  # PLC 1 skips these encoders
    adc_hang: bool = False  # the scan starts but never converts a channel
    bus_errors: set[tuple[int, int]] = field(default_factory=set)  # (aspace, addr) that answer BERR
    word_interleave: bool = False  # PLC writes one DPRAM word per host transfer
    encoder_source: Callable[[int], Sequence[int]] | None = None  # counts by scan number, instead of the arm


class VmeEmulator:
    """The register map, the PLCs and the ADC in front of a :class:`PybulletTestbed` (thread-safe)."""

    def __init__(self, config: EmulatorConfig | None = None, testbed: PybulletTestbed | None = None) -> None:
        self.config = config or EmulatorConfig()
        cfg = self.config
        self.period_s = cfg.testbed.model.period_s
        self.testbed = testbed or PybulletTestbed(cfg.testbed)
        if self.testbed.lifecycle.value == "unconfigured":
            self.testbed.configure()
        if self.testbed.lifecycle.value == "inactive":
            self.testbed.activate()
        self.faults = FaultInjection()
        self._overrun_done = False
        self._sight_rng = np.random.default_rng(cfg.testbed.seed + 7919)
        self.lock = threading.RLock()
        self._tb_lock = threading.Lock()
        self._step = self.testbed.model.resolver_step_rad
        self._dpram: dict[int, int] = {}
        self._adc_regs = {"scan": (16 << 8) | 1, "dout": 0}
        self._adc_data = [0] * cfg.adc.channels
        self._conv: tuple[float, int, int, list[int]] | None = None
        self._analog = np.zeros(cfg.adc.channels)
        self._enc_reg = np.zeros(cfg.pmac.axes, dtype=np.int64)
        self._dac_out = np.zeros(cfg.pmac.axes)
        self._plc_queue: deque[tuple[int, int]] = deque()
        self._scan = 0
        self._scan_slots = 0
        self._last_scan_t = -math.inf
        self._wd_last = 0
        self._wd_changed_t = 0.0
        self._wd_tripped = False
        self._vt = 0.0
        self._t0 = time.monotonic()
        self.tick = 0
        self.transfers = 0
        self.step_log: deque[tuple[int, tuple[float, ...], bool]] = deque(maxlen=1000)
        self._apply_outputs()  # power-up: DACs zero, solenoid off
        with self._tb_lock:
            state = self.testbed.read()  # the sensors as they are at power-up (joints locked)
        self._ingest(state)
        self._plc_scan(1)

    # ---------------------------------------------------------------- time
    def now(self) -> float:
        if self.config.clock == "lockstep":
            return self._vt
        return time.monotonic() - self._t0

    # ---------------------------------------------------------------- PLCs
    def _catch_up(self) -> None:
        slots = math.floor(self.now() / self.config.plc_scan_s + 1e-6)
        due = slots - self._scan_slots
        if due > 0:
            self._scan_slots = slots
            if not self.faults.plc_stopped:
                # PLC 1 starts a new copy only once its previous one is written out (interleaved mode)
                self._plc_scan(due, encoders=not (self.faults.word_interleave and self._plc_queue))

    def _plc_scan(self, n: int, encoders: bool = True) -> None:
        """``n`` PLC scans (only the last one's copies matter): watchdog, DAC copy, encoder copy, heartbeat."""
        cfg, lay = self.config, self.config.pmac
        t = self.now()
        self._scan += n
        self._last_scan_t = t
        # PLC 3: host watchdog
        wd = self._dpram.get(lay.host_watchdog_addr, 0)
        if wd != self._wd_last:
            self._wd_last = wd
            self._wd_changed_t = t
        dac_words = [self._dpram.get(lay.dac_addr(j), 0) for j in range(lay.axes)]
        if any(dac_words) and t - self._wd_changed_t > cfg.watchdog_s:
            self._wd_tripped = True
        # PLC 2: DAC copy
        self._dac_out = np.zeros(lay.axes) if self._wd_tripped else np.array([dac_volts(w) for w in dac_words])
        # PLC 1: encoder copy and heartbeat
        if not encoders:
            return
        src = self.faults.encoder_source
        counts = [int(c) for c in src(self._scan)] if src is not None else [int(c) for c in self._enc_reg]
        seq = self._scan & 0x7F
        writes = [(lay.heartbeat_addr, (self._scan & HEARTBEAT_MASK) | (HEARTBEAT_TRIPPED if self._wd_tripped else 0))]
        for j in range(lay.axes):
            if j not in self.faults.stalled_copies:
                writes += plc_encoder_writes(lay, j, counts[j], seq)
        if self.faults.word_interleave:
            self._plc_queue.extend(writes)
        else:
            for a, w in writes:
                self._dpram[a] = w

    def _drain_one(self) -> None:
        if self._plc_queue:
            a, w = self._plc_queue.popleft()
            self._dpram[a] = w

    @property
    def interlock_closed(self) -> bool:
        return not self._wd_tripped and self.now() - self._last_scan_t <= self.config.interlock_hold_s

    @property
    def energized(self) -> bool:
        """Is the hydraulic solenoid energized (digital output and interlock)?"""
        return bool(self._adc_regs["dout"] & DOUT_SOLENOID) and self.interlock_closed

    @property
    def applied_volts(self) -> np.ndarray:
        """The servovalve voltages the PMAC DACs output now (PLC 2's last copy)."""
        return self._dac_out.copy()

    def dac_words(self) -> list[int]:
        lay = self.config.pmac
        return [self._dpram.get(lay.dac_addr(j), 0) for j in range(lay.axes)]

    @property
    def watchdog_tripped(self) -> bool:
        return self._wd_tripped

    # ---------------------------------------------------------------- sensors
    def _ingest(self, state: Any) -> None:
        counts = np.round(np.asarray(state.q_rad) / self._step).astype(np.int64)
        for j in range(len(counts)):
            if j not in self.faults.frozen_encoders:
                self._enc_reg[j] = counts[j]
        a = np.zeros(self.config.adc.channels)
        a[0:6] = self.config.base_sensor.volts(state.base_wrench)
        a[8:16] = state.wrist_bridges_v
        self._analog = a

    def _adc_progress(self) -> tuple[int, int]:
        """(channels converted, channels in the scan) of the current conversion; latches converted data."""
        if self._conv is None:
            return 0, 0
        t0, first, last, values = self._conv
        n = last - first + 1
        done = 0 if self.faults.adc_hang else min(n, int((self.now() - t0) / self.config.adc_channel_s + 1e-9))
        for i in range(done):
            self._adc_data[first - 1 + i] = values[i]
        return done, n

    # ---------------------------------------------------------------- host transfers
    def _region(self, aspace: int, addr: int) -> str | None:
        pm, ad = self.config.pmac, self.config.adc
        if aspace == AddressSpace.A24 and pm.base <= addr < pm.base + pm.size:
            return "dpram"
        if aspace == AddressSpace.A16 and ad.base <= addr < ad.base + ad.data_offset + 2 * ad.channels:
            return "adc"
        return None

    def _transfer(self) -> None:
        self.transfers += 1
        if self.config.clock == "lockstep":
            self._vt += self.config.transfer_s
        self._catch_up()
        self._drain_one()

    def host_read(self, aspace: int, addr: int) -> tuple[int, int]:
        with self.lock:
            self._transfer()
            region = self._region(aspace, addr)
            if region is None or addr % 2 or (aspace, addr) in self.faults.bus_errors:
                return Status.BUS_ERROR, 0
            if region == "dpram":
                return Status.OK, self._dpram.get(addr, 0)
            ad = self.config.adc
            off = addr - ad.base
            if off == ad.status_offset:
                done, n = self._adc_progress()
                if self._conv is None:
                    return Status.OK, ADC_DONE
                return Status.OK, (ADC_DONE | done) if done >= n else (ADC_BUSY | done)
            if off == ad.scan_offset:
                return Status.OK, self._adc_regs["scan"]
            if off == ad.dout_offset:
                return Status.OK, self._adc_regs["dout"]
            if off >= ad.data_offset:
                self._adc_progress()
                return Status.OK, self._adc_data[(off - ad.data_offset) // 2]
            return Status.OK, 0

    def host_write(self, aspace: int, addr: int, value: int) -> int:
        with self.lock:
            self._transfer()
            region = self._region(aspace, addr)
            if region is None or addr % 2 or (aspace, addr) in self.faults.bus_errors:
                return Status.BUS_ERROR
            if region == "dpram":
                self._dpram[addr] = value
                if addr == self.config.pmac.host_watchdog_addr and value == 0:  # re-arm PLC 3
                    self._wd_tripped = False
                    self._wd_last = 0
                    self._wd_changed_t = self.now()
                return Status.OK
            ad = self.config.adc
            off = addr - ad.base
            if off == ad.scan_offset:
                first, last = value & 0xFF, value >> 8
                if not 1 <= first <= last <= ad.channels:
                    return Status.BUS_ERROR
                self._adc_regs["scan"] = value
            elif off == ad.start_offset:
                scan = self._adc_regs["scan"]
                first, last = scan & 0xFF, scan >> 8
                self._adc_progress()  # a restart abandons the rest of the previous scan
                values = [int(v) for v in volts_to_counts(self._analog[first - 1:last])]
                self._conv = (self.now(), first, last, values)
            elif off == ad.dout_offset:
                self._adc_regs["dout"] = value & 0xFFFF
                self._note_stop()
            return Status.OK

    def _note_stop(self) -> None:
        """An injected fault's truth notes the tick the supply was first cut after it (the world's view of its
        detection)."""
        if not self.energized:
            getattr(self.testbed, "note_stopped", lambda: None)()

    # ---------------------------------------------------------------- world steps
    def _apply_outputs(self) -> tuple[tuple[float, ...], bool]:
        volts = tuple(float(v) for v in self._dac_out)
        energized = self.energized
        if not energized:
            self._note_stop()
        self.testbed.write(ValveCommand.clipped(np.array(volts)))
        self.testbed.set_hydraulics(energized)
        return volts, energized

    def sync(self) -> int:
        """Lock-step: one control period passes (PLC scans latch the DACs, the physics steps, PLC 1 copies)."""
        if self.config.clock != "lockstep":
            return Status.PROTOCOL
        with self.lock:
            t_next = (self.tick + 1) * self.period_s
            self._vt = max(self._vt, t_next - 1e-7)
            self._catch_up()
            applied = self._apply_outputs()
            with self._tb_lock:
                state = self.testbed.read()
            self.tick += 1
            self.step_log.append((self.tick, *applied))
            self._ingest(state)
            self._vt = max(self._vt, t_next)
            self._catch_up()
        return Status.OK

    def realtime_step(self) -> None:
        """Realtime clock: one physics period (called by the server's physics thread every 10 ms)."""
        with self.lock:
            self._catch_up()
            applied = self._apply_outputs()
        with self._tb_lock:
            state = self.testbed.read()
        with self.lock:
            self.tick += 1
            self.step_log.append((self.tick, *applied))
            self._ingest(state)
            self._catch_up()

    def controller_lost(self) -> None:
        """The controller went away: what PLC 3 does when the host stops (DACs zero, solenoid off), at once."""
        with self.lock:
            lay = self.config.pmac
            for j in range(lay.axes):
                self._dpram[lay.dac_addr(j)] = 0
            self._dac_out = np.zeros(lay.axes)
            self._adc_regs["dout"] = 0
            self._note_stop()

    # ---------------------------------------------------------------- truth (observers only)
    def truth(self) -> dict[str, Any]:
        with self._tb_lock:
            tr = self.testbed.truth()
        rec = self.config.testbed.receptacle
        out: dict[str, Any] = {
            "t_s": tr.t_s,
            "tick": self.tick,
            "q_rad": tr.q_rad.tolist(),
            "tool_pose": tr.tool_pose.tolist(),
            "energized": self.energized,
            "applied_volts": self._dac_out.tolist(),
            "watchdog_tripped": self._wd_tripped,
            "plate_pose_in_receptacle": None,
            "seat_check": None,
        }
        if tr.plate_pose_in_receptacle is not None and rec is not None:
            out["plate_pose_in_receptacle"] = tr.plate_pose_in_receptacle.tolist()
            out["seat_check"] = seat_check(tr.plate_pose_in_receptacle, rec).__dict__
        return out

    # ---------------------------------------------------------------- staging (observers only)
    def stage(self, command: dict[str, Any]) -> dict[str, Any]:
        """What a person does to the real rig, done to the emulated one (observer role only):

        - ``{"op": "place", "clearance_m": c, "misalign": [dx dy dz droll dpitch dyaw], "seed": n}``: set the
          receptacle up with that clearance and misalignment (m, rad) and start the arm over where the planner
          is told it is (the plate in the jaws, fresh sensor noise from ``seed``);
        - ``{"op": "hang", "mass_kg": m, "point_tool_m": [x y z]}``: hang a mass from the jaws (0: nothing in
          them); ``{"op": "grip", "payload": name}``: the named payload in the jaws;
        - ``{"op": "sight", "targets": 1 or 3}``: the theodolites sight the tool point (and targets 2 and 3),
          base frame, with their noise (0.29 mm per axis).

        The arm keeps its true joint angles across ``hang`` and ``grip``. Raises ValueError with a sentence
        for a bad command.
        """
        op = command.get("op")
        if op == "sight":
            return self._sight(command)
        if op == "place":
            return self._place(command)
        if op in ("hang", "grip"):
            return self._rebuild_payload(command)
        raise ValueError(f"unknown staging op {op!r}; known: place, hang, grip, sight")

    def _rebuild(self, config: TestbedConfig) -> None:
        with self.lock, self._tb_lock:
            was_active = self.testbed.lifecycle.value == "active"
            self.testbed.shutdown()
            self.testbed = PybulletTestbed(config)
            self.testbed.configure()
            if was_active:
                self.testbed.activate()
            self.config = replace(self.config, testbed=config)
            self._apply_outputs()
            self._ingest(self.testbed.read())

    def _place(self, command: dict[str, Any]) -> dict[str, Any]:
        from autoinsert.fixture import ReceptacleGeometry

        from .testbed_arm import start_joints

        misalign = tuple(float(v) for v in command.get("misalign", (0.0,) * 6))
        rec = ReceptacleGeometry(clearance_m=float(command.get("clearance_m", 0.001)), misalign=misalign)  # type: ignore[arg-type]
        base = replace(self.config.testbed, receptacle=rec, payload="plate", seed=int(command.get("seed", 0)), q0_rad=None)
        self._rebuild(replace(base, q0_rad=start_joints(base, rec)))
        fault = command.get("fault")
        if fault is not None:  # one fault from a tick on (autoinsert.faults): the world's, or the link's
            from autoinsert.faults import FaultSpec

            from .faults import FaultyRobot

            spec = FaultSpec.from_json(json.dumps(fault))
            with self.lock, self._tb_lock:
                self.testbed = FaultyRobot(self.testbed, spec, timing=False)  # type: ignore[assignment]
            self._overrun_done = False
        return {"placed": True}

    def link_fault(self, peek: bool = False) -> str | float | None:
        """What an injected link fault does to the controller's next reply: ``"drop"`` (the link is lost), a
        delay [s] (late replies; an overrun is one late reply of its extra periods), or None. ``peek``: do
        not use up the overrun's one late reply."""
        spec = getattr(self.testbed, "spec", None)
        if spec is None or not self.testbed.active:  # type: ignore[attr-defined]
            return None
        if spec.kind == "link_loss":
            return "drop"
        if spec.kind == "late_reply":
            return spec.param("delay_ms") * 1e-3
        if spec.kind == "overrun" and not self._overrun_done and not peek:
            self._overrun_done = True
            return (spec.param("periods") - 1) * self.period_s
        return None

    def _rebuild_payload(self, command: dict[str, Any]) -> dict[str, Any]:
        from autoinsert.robot.urdf import PayloadBody

        if command["op"] == "grip":
            payload: Any = str(command.get("payload", "plate"))
        else:
            m = float(command.get("mass_kg", 0.0))
            point = tuple(float(v) for v in command.get("point_tool_m", (0.0, 0.0, 0.0)))
            if not (math.isfinite(m) and m >= 0) or len(point) != 3:
                raise ValueError(f"hang: expected a mass >= 0 kg and a point [x y z], got {command!r}")
            if m == 0:
                payload = "empty"  # no body at all: a massless link would make the physics unstable
            else:
                inertia = tuple(map(tuple, (np.eye(3) * m * 1e-3).tolist()))
                payload = PayloadBody(f"hung_{m:g}kg", m, point, inertia)  # type: ignore[arg-type]
        with self._tb_lock:
            q = tuple(float(v) for v in self.testbed.truth().q_rad)
        self._rebuild(replace(self.config.testbed, payload=payload, q0_rad=q))
        return {"payload": payload if isinstance(payload, str) else payload.name}

    def _sight(self, command: dict[str, Any]) -> dict[str, Any]:
        from autoinsert.measurement_logs import TARGET_OFFSETS_M

        n = int(command.get("targets", 3))
        if n not in (1, 3):
            raise ValueError(f"sight: targets must be 1 or 3, got {n!r}")
        with self._tb_lock:
            T = self.testbed.truth().tool_pose
        offsets = [(0.0, 0.0, 0.0), *TARGET_OFFSETS_M][:n]
        pts = [T[:3, :3] @ np.asarray(o) + T[:3, 3] for o in offsets]
        noisy = [p + self._sight_rng.normal(0.0, THEODOLITE_SIGMA_M, 3) for p in pts]
        return {"points_m": [p.tolist() for p in noisy]}

    def close(self) -> None:
        with self._tb_lock:
            self.testbed.shutdown()


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class EmulatorServer:
    """TCP front end of a :class:`VmeEmulator`: one controller at a time, any number of observers."""

    def __init__(self, emulator: VmeEmulator, host: str = "127.0.0.1", port: int = 7600, *,
                 allow_remote: bool = False, once: bool = False) -> None:
        if not is_loopback(host) and not allow_remote:
            raise ValueError(f"the emulator listens on loopback only; {host!r} is not a loopback address "
                             "(pass --allow-remote to listen on another interface)")
        if not 0 <= port < 65536:
            raise ValueError(f"--port must be 0..65535, got {port}")
        self.emulator = emulator
        self.once = once
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self._sock.listen(8)
        self.host, self.port = self._sock.getsockname()[:2]
        self._controller: socket.socket | None = None
        self._ctl_lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.refused = 0
        self.sessions = 0

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    # -- running ----------------------------------------------------------------------------
    def start(self) -> "EmulatorServer":
        """Serve in background threads (accept loop, and the physics loop on the realtime clock)."""
        t = threading.Thread(target=self._accept_loop, name="vme-emulator-accept", daemon=True)
        t.start()
        self._threads.append(t)
        if self.emulator.config.clock == "realtime":
            p = threading.Thread(target=self._physics_loop, name="vme-emulator-physics", daemon=True)
            p.start()
            self._threads.append(p)
        return self

    def serve_forever(self) -> None:
        self.start()
        try:
            while not self._stop.wait(0.2):
                pass
        finally:
            self.close()

    def close(self) -> None:
        self._stop.set()
        try:
            self._sock.close()
        except OSError:
            pass
        self.drop_controller()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)

    def __enter__(self) -> "EmulatorServer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def drop_controller(self) -> bool:
        """Fault injection: cut the controller's connection (the emulator goes safe at once)."""
        with self._ctl_lock:
            conn = self._controller
        if conn is None:
            return False
        self.emulator.controller_lost()
        try:
            conn.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        return True

    @property
    def controller_connected(self) -> bool:
        return self._controller is not None

    # -- threads ----------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        self._sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except socket.timeout:
                continue
            except OSError:
                break
            t = threading.Thread(target=self._serve_connection, args=(conn,), name="vme-emulator-conn", daemon=True)
            t.start()
            self._threads = [x for x in self._threads if x.is_alive()] + [t]

    def _physics_loop(self) -> None:
        period = self.emulator.period_s
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            k += 1
            delay = t0 + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif -delay > period:  # fell behind by a whole period: re-phase rather than burst
                t0 = time.monotonic()
                k = 0
            self.emulator.realtime_step()

    def _stage_reply(self, role: int | None, body: bytes) -> bytes:
        """The reply frame and JSON answer of one STAGE request (observers only; ``place`` only with no
        controller connected)."""
        try:
            if role != ROLE_OBSERVER:
                raise PermissionError("staging is for observers only")
            command = json.loads(body.decode())
            if not isinstance(command, dict):
                raise ValueError("a staging command is a JSON object")
            if command.get("op") == "place" and self.controller_connected:
                raise PermissionError("the receptacle is placed before the controller connects")
            answer, status = self.emulator.stage(command), Status.OK
        except (ValueError, KeyError, TypeError, PermissionError, OverflowError) as exc:
            answer, status = {"error": str(exc)}, Status.REFUSED
        except RecursionError:  # JSON nested deeper than the parser goes
            answer, status = {"error": "a staging command is a JSON object, not nested that deep"}, Status.REFUSED
        payload = json.dumps(answer).encode()
        return REPLY.pack(status, 0, len(payload)) + payload

    def _serve_connection(self, conn: socket.socket) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(0.5)
        em = self.emulator
        role: int | None = None
        buf = bytearray()
        closing = False
        try:
            while not self._stop.is_set() and not closing:
                try:
                    data = conn.recv(65536)
                except socket.timeout:
                    continue
                if not data:
                    break
                if role == ROLE_CONTROLLER and em.link_fault(peek=True) == "drop":
                    continue  # the link is lost: the controller's requests never arrive
                buf += data
                pos = 0
                out = bytearray()
                while len(buf) - pos >= REQUEST.size:
                    op, asp, value, addr = REQUEST.unpack_from(buf, pos)
                    if op == OP_STAGE:  # a JSON body of ``value`` bytes follows the frame
                        if len(buf) - pos < REQUEST.size + value:
                            break
                        body = bytes(buf[pos + REQUEST.size:pos + REQUEST.size + value])
                        pos += REQUEST.size + value
                        out += self._stage_reply(role, body)
                        continue
                    pos += REQUEST.size
                    if role is None:
                        if op != OP_HELLO or addr != MAGIC or value != PROTOCOL_VERSION or asp not in (ROLE_CONTROLLER, ROLE_OBSERVER):
                            out += REPLY.pack(Status.PROTOCOL, 0, 0)
                            closing = True
                            break
                        if asp == ROLE_CONTROLLER:
                            with self._ctl_lock:
                                if self._controller is not None:
                                    self.refused += 1
                                    out += REPLY.pack(Status.REFUSED, 0, 0)
                                    closing = True
                                    break
                                self._controller = conn
                                self.sessions += 1
                        role = asp
                        flags = FLAG_LOCKSTEP if em.config.clock == "lockstep" else 0
                        out += REPLY.pack(Status.OK, 0, flags)
                        continue
                    if op == OP_READ and role == ROLE_CONTROLLER:
                        status, word = em.host_read(asp, addr)
                        out += REPLY.pack(status, 0, word)
                    elif op == OP_WRITE and role == ROLE_CONTROLLER:
                        out += REPLY.pack(em.host_write(asp, addr, value), 0, 0)
                    elif op == OP_SYNC and role == ROLE_CONTROLLER:
                        out += REPLY.pack(em.sync(), 0, 0)
                    elif op == OP_TRUTH and role == ROLE_OBSERVER:
                        payload = json.dumps(em.truth()).encode()
                        out += REPLY.pack(Status.OK, 0, len(payload)) + payload
                    elif op == OP_BYE:
                        closing = True
                        break
                    else:
                        out += REPLY.pack(Status.REFUSED, 0, 0)
                del buf[:pos]
                fault = em.link_fault() if role == ROLE_CONTROLLER and out else None
                if isinstance(fault, float):
                    time.sleep(fault)
                if out:
                    conn.sendall(out)
        except OSError:
            pass
        finally:
            was_controller = False
            with self._ctl_lock:
                if self._controller is conn:
                    self._controller = None
                    was_controller = True
            if was_controller:
                em.controller_lost()
            try:
                conn.close()
            except OSError:
                pass
            if was_controller and self.once:
                self._stop.set()


@contextlib.contextmanager
def running_emulator(config: EmulatorConfig | None = None, *, port: int = 0, testbed: PybulletTestbed | None = None
                     ) -> Iterator[EmulatorServer]:
    """An emulator serving on 127.0.0.1 (a free port by default) in background threads, for tests and benchmarks."""
    em = VmeEmulator(config, testbed)
    server = EmulatorServer(em, "127.0.0.1", port).start()
    try:
        yield server
    finally:
        server.close()
        em.close()


# ---------------------------------------------------------------------------------------- CLI
def build_emulator(args: argparse.Namespace) -> VmeEmulator:
    """The emulator a ``hw emulate`` command line asks for (ValueError with a sentence on bad values)."""
    from autoinsert.fixture import ReceptacleGeometry

    if not (0.0 <= args.clearance_mm <= 50.0):
        raise ValueError(f"--clearance-mm must be between 0 and 50 mm, got {args.clearance_mm:g}")
    rec = ReceptacleGeometry(clearance_m=args.clearance_mm / 1000.0)
    tb = TestbedConfig(receptacle=rec, payload=args.payload, seed=args.seed)
    return VmeEmulator(EmulatorConfig(testbed=tb, clock=args.clock))


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``hw emulate`` (one definition: :func:`sims.commands.add_emulator_arguments`)."""
    from .commands import add_emulator_arguments

    add_emulator_arguments(p)


def serve(args: argparse.Namespace) -> int:
    em = build_emulator(args)
    try:
        server = EmulatorServer(em, args.host, args.port, allow_remote=args.allow_remote, once=args.once)
    except ValueError:
        em.close()
        raise
    print(server.url, flush=True)
    print(f"autoinsert: emulating the Titan II VME register map on {server.url} ({em.config.clock} clock); "
          "Ctrl-C stops", file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        em.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sims.vme_emulator", description="the Titan II VME register-map emulator")
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return serve(args)
    except ValueError as exc:
        print(f"vme_emulator: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
