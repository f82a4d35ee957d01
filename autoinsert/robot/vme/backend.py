"""The robot interface over the VME link: one tick of register I/O per ``read()``, valve words per ``write()``.

:class:`VmeRobot` implements :class:`~autoinsert.robot.interface.RobotInterface`
exactly as the pybullet testbed does, so the position layer, perception,
skills and trees run on the real arm (or the register-level emulator)
without a line changed.

One tick
--------
``read()`` waits for the next release of the 10 ms loop (:class:`RtLoop`;
with a lock-step emulator it also lets the emulated world advance one
period), then, in one batch: write the ADC scan range and start the
conversion, read the six 24-bit counts (hi-lo-hi each) and the PLC heartbeat
from the PMAC DPRAM; then poll the ADC and read its 14 live channels. The
conversion runs while the encoders are read, so one poll usually finds it
done. ``write()`` sends the six DAC words and kicks the PLC watchdog.

Transfer budget (16-bit transfers per tick, thesis: about 10 us each, < 50 per tick)::

    ADC scan range + start                 2
    encoders 6 x (hi, lo, hi)             18
    PLC heartbeat                          1
    ADC status poll                        1   (more only if the scan is slow)
    ADC channels 1-6 and 9-16             14   (7 and 8 are grounded: converted, not read)
    DAC words                              6
    host watchdog                          1
                                          --
                                          43   (+2 or 3 per re-read of a count caught mid-copy)

Faults
------
Each is detected in the tick it happens, and in that same call the backend
writes zero to the DACs, de-energizes the hydraulic solenoid (Data
Translation digital output, independent of the PMAC), enters the lifecycle
``error`` state and names the fault in ``RobotState.faults`` (the sensing
handler then reports the sensors not sane and the tree fails safe):

- ``link_error``: a transfer failed (non-zero status, timeout, link down).
  When the link itself is gone the zero cannot be written: the PMAC's
  watchdog PLC (and the emulator, at once) zeroes the DACs and drops the
  solenoid interlock instead.
- ``heartbeat_stale``: the PLC heartbeat word did not change since the last
  tick (the PLCs scan far faster than the tick: a stopped heartbeat means
  the copies have stopped, and the valves would keep their last command).
- ``encoder_frozen``: (a) a count's copy sequence did not advance over two
  ticks although the heartbeat did (the copy of that encoder stalled; two
  ticks because the 7-bit sequence can alias once when the PLC scans a
  multiple of 128 times in a tick), or (b) the valve drives a joint past
  everything that may be holding it, yet its count does not move
  (:class:`FrozenEncoderMonitor`). The servovalve makes the actuator close to
  a velocity source: a joint stays put only while the valve's stall torque
  is within the joint's friction of the torque the joint carries. That
  torque is *measured*: the nominal links' holding torque plus the eq. 3-7
  projection of the base wrench they do not explain (payload, contact, a push
  against the fixture), so a joint stalled against the fixture carries the
  push and shows no drive, while a joint whose resolver stopped reporting
  runs free on the whole valve torque. The speed that the drive beyond
  friction implies is integrated (over a 0.3 s window) into the motion the
  joint must have made without a count; more than
  ``frozen_motion_counts`` (4) counts of it is the fault. Measured on the
  emulator (tests/robot/vme): a BSC ramp of 5 deg/s on one joint, its
  counter stuck from the start, trips after 13-34 ticks (0.13-0.34 s) on every joint;
  no alarm holding still, on BSC moves, or with the plate driven 10-12 cm
  into the rails and slid along them. Limit: the base sensor resolves the
  wrist joints' torques poorly in a jam (joint 6: 68 Nm against the moments
  of the whole arm), so joints 5 and 6 are not judged while another joint is
  stalled pushing against something (``frozen_contact_gated``): a frozen
  wrist encoder in contact is caught once the contact ends. A frozen encoder
  on a joint that is not driven is harmless and undetectable.
- ``encoder_inconsistent``: a count was still mid-copy after every re-read.
- ``adc_timeout``: the scan had not finished after ``adc_max_polls`` polls.
- ``plc_watchdog``: the PMAC reports its watchdog PLC tripped (bit 15 of the
  heartbeat word).
- ``deadline_miss``: a tick started more than the loop's late limit after its
  release while a non-zero valve command was in effect (the valves ran on a
  stale command). Late ticks with the valves at zero (e.g. a pause before
  the first command) are counted, not faulted.

``write()`` while in ``error`` is ignored (the valves stay at zero), so a
tree that takes a tick to notice the fault does not crash the run.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..interface import Lifecycle, LifecycleMachine, RobotState, ValveCommand
from ..model import NominalModel, default_model
from ..monitors import FrozenEncoderMonitor
from .adc import BASE_CHANNELS, BRIDGE_CHANNELS, AdcLayout, AdcTimeout, BaseSensorCalibration, DtAdc, counts_to_volts
from .link import WRITE, AddressSpace, Op, Status, TransferCounter, VmeError, VmeLink, transact
from .pmac import InconsistentCount, PmacDpram, PmacLayout, dac_word
from .rt_loop import RtLoop, _Ring

__all__ = [
    "FAULT_LINK",
    "FAULT_HEARTBEAT",
    "FAULT_ENCODER_FROZEN",
    "FAULT_ENCODER_INCONSISTENT",
    "FAULT_ADC",
    "FAULT_WATCHDOG",
    "FAULT_DEADLINE",
    "FAULTS",
    "VmeConfig",
    "FrozenEncoderMonitor",
    "VmeRobot",
    "HEARTBEAT_TRIPPED",
]

FAULT_LINK = "link_error"
FAULT_HEARTBEAT = "heartbeat_stale"
FAULT_ENCODER_FROZEN = "encoder_frozen"
FAULT_ENCODER_INCONSISTENT = "encoder_inconsistent"
FAULT_ADC = "adc_timeout"
FAULT_WATCHDOG = "plc_watchdog"
FAULT_DEADLINE = "deadline_miss"
FAULTS = (FAULT_LINK, FAULT_HEARTBEAT, FAULT_ENCODER_FROZEN, FAULT_ENCODER_INCONSISTENT, FAULT_ADC, FAULT_WATCHDOG,
          FAULT_DEADLINE)
HEARTBEAT_TRIPPED = 0x8000  # bit 15 of the heartbeat word: PLC 3 (watchdog) has tripped
HEARTBEAT_MASK = 0x7FFF


@dataclass(frozen=True)
class VmeConfig:
    """Where the cards are, how the sensors scale, and the fault thresholds."""

    pmac: PmacLayout = field(default_factory=PmacLayout)
    adc: AdcLayout = field(default_factory=AdcLayout)
    base_sensor: BaseSensorCalibration = field(default_factory=BaseSensorCalibration)
    adc_max_polls: int = 16
    max_retries: int = 3
    heartbeat_stale_ticks: int = 1
    copy_stall_ticks: int = 2
    frozen_motion_counts: float = 4.0
    frozen_stall_frac_per_v: float = 0.415
    frozen_speed_frac_per_v: float = 0.104
    frozen_friction_frac: float = 0.30
    frozen_margin_frac: tuple[float, ...] = (0.10, 0.10, 0.10, 0.10, 0.10, 0.10)
    frozen_window_s: float = 0.3
    frozen_contact_gated: tuple[bool, ...] = (False, False, False, False, True, True)
    fault_on_deadline_miss: bool = True
    transfer_budget: int = 50
    history: int = 1 << 16

    def __post_init__(self) -> None:
        if self.heartbeat_stale_ticks < 1:
            raise ValueError(f"VmeConfig.heartbeat_stale_ticks: expected >= 1, got {self.heartbeat_stale_ticks!r}")
        for name in ("frozen_motion_counts", "frozen_stall_frac_per_v", "frozen_speed_frac_per_v", "frozen_window_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"VmeConfig.{name}: expected a number > 0, got {v!r}")
        if not (math.isfinite(self.frozen_friction_frac) and self.frozen_friction_frac >= 0):
            raise ValueError(f"VmeConfig.frozen_friction_frac: expected a fraction >= 0, got {self.frozen_friction_frac!r}")
        if len(self.frozen_contact_gated) != self.pmac.axes:
            raise ValueError(f"VmeConfig.frozen_contact_gated: expected {self.pmac.axes} flags, got {self.frozen_contact_gated!r}")
        m = self.frozen_margin_frac
        if len(m) != self.pmac.axes or not all(math.isfinite(x) and x >= 0 for x in m):
            raise ValueError(f"VmeConfig.frozen_margin_frac: expected {self.pmac.axes} fractions >= 0, got {m!r}")


class VmeRobot(LifecycleMachine):
    """The Titan II through the PMAC DPRAM and the Data Translation ADC, over any :class:`VmeLink`.

    ``loop``: the real-time loop pacing ``read()`` (default: a 10 ms
    :class:`RtLoop`); ``None`` runs as fast as a lock-step emulator steps
    (tests and simulation speed; refused on a link that is not lock-step).
    """

    def __init__(
        self,
        link: VmeLink,
        config: VmeConfig | None = None,
        *,
        model: NominalModel | None = None,
        loop: RtLoop | None | str = "default",
    ) -> None:
        super().__init__()
        self.config = config or VmeConfig()
        self.model = model or default_model()
        self.period_s = self.model.period_s
        self.counter = link if isinstance(link, TransferCounter) else TransferCounter(link)
        self.link = self.counter
        self.lockstep = bool(getattr(link, "lockstep", False))
        if loop == "default":
            loop = RtLoop(self.period_s, history=self.config.history)
        if loop is None and not self.lockstep:
            raise ValueError("VmeRobot: a link that is not lock-step needs the real-time loop (loop=None is for lock-step emulators)")
        self.loop: RtLoop | None = loop  # type: ignore[assignment]
        self.dpram = PmacDpram(self.counter, self.config.pmac, self.config.max_retries)
        self.adc = DtAdc(self.counter, self.config.adc, max_polls=self.config.adc_max_polls)
        self._step = self.model.resolver_step_rad
        c = self.config
        self._frozen = FrozenEncoderMonitor(self.model, self._step, self.period_s, motion_counts=c.frozen_motion_counts,
                                            stall_frac_per_v=c.frozen_stall_frac_per_v,
                                            speed_frac_per_v=c.frozen_speed_frac_per_v,
                                            friction_frac=c.frozen_friction_frac, margin_frac=c.frozen_margin_frac,
                                            window_s=c.frozen_window_s, contact_gated=c.frozen_contact_gated)
        self._compute = _Ring(self.config.history)
        self._io = _Ring(self.config.history)
        self._faults: list[str] = []
        self.fault_detail: str | None = None
        self._hyd_request = True
        self._solenoid = False
        self._tick = 0
        self._watchdog = 0
        self._cmd = np.zeros(6)
        self._last_write_t = -math.inf
        self._last_write_nonzero = False
        self._prev_write_nonzero = False  # the write before the last: in effect until the last one landed
        self._t_read_done: float | None = None
        self._io_write_s = 0.0
        self._prev_hb: int | None = None
        self._hb_same = 0
        self._prev_seq: tuple[int, ...] | None = None
        self._seq_same = np.zeros(self.config.pmac.axes, dtype=int)
        self._last_state: RobotState | None = None
        self._loop_armed = False
        self.ignored_writes = 0
        self.benign_misses = 0
        self.retries = 0

    # ---------------------------------------------------------------- lifecycle hooks
    def _on_configure(self) -> None:
        self._faults = []
        self.fault_detail = None
        self._cmd = np.zeros(6)
        self._hyd_request = True
        A16, A24 = AddressSpace.A16, AddressSpace.A24
        pm, ad = self.config.pmac, self.config.adc
        try:
            ops = self.dpram.dac_ops([0.0] * pm.axes, 0)  # zero valves, re-arm the PLC watchdog (0 = re-arm)
            ops.append(self.adc.set_solenoid_op(False))
            transact(self.counter, ops)
            self._solenoid = False
            hb0 = self.counter.read16(A24, pm.heartbeat_addr)
            self.counter.read16(A16, ad.status_addr)
            if self.lockstep:
                self.counter.sync()
            else:
                time.sleep(2 * self.period_s)
            hb1 = self.counter.read16(A24, pm.heartbeat_addr)
        except VmeError as exc:
            raise VmeError(exc.status, f"cannot configure the VME robot: {exc}") from None
        finally:
            self.counter.discard_tick()
        if (hb0 & HEARTBEAT_MASK) == (hb1 & HEARTBEAT_MASK):
            raise VmeError(Status.TIMEOUT, f"the PMAC PLCs are not running (heartbeat word 0x{hb1:04X} did not change over a tick "
                           f"at A24 0x{pm.heartbeat_addr:X}): load and enable PLC 1-3 from the 68030 first")
        self._tick = 0
        self._watchdog = 0
        self._prev_hb = None
        self._prev_seq = None
        self._seq_same = np.zeros(self.config.pmac.axes, dtype=int)
        self._hb_same = 0
        self._loop_armed = False
        self._last_write_nonzero = self._prev_write_nonzero = False
        self._frozen.armed = False
        self._t_read_done = None

    def _on_activate(self) -> None:
        self._cmd = np.zeros(6)
        self._write_outputs(np.zeros(6), solenoid=self._hyd_request)
        self._frozen.armed = False
        self._loop_armed = False  # a fresh release grid starts at the first read

    def _on_deactivate(self) -> None:
        self._cmd = np.zeros(6)
        self._safe_outputs()
        if self.loop is not None:
            self.loop.stop()
        self._loop_armed = False

    def _on_shutdown(self) -> None:
        self._safe_outputs()
        if self.loop is not None:
            self.loop.stop()
        try:
            self.counter.close()
        except Exception:  # noqa: BLE001 - closing a broken link must not raise
            pass

    def _on_error(self, reason: str) -> None:
        self._cmd = np.zeros(6)
        self._safe_outputs()

    # ---------------------------------------------------------------- outputs
    def _write_outputs(self, volts: np.ndarray, *, solenoid: bool | None = None) -> None:
        self._watchdog = self._watchdog % 0xFFFF + 1  # 1..0xFFFF: 0 is the re-arm value
        ops = self.dpram.dac_ops(volts, self._watchdog)
        if solenoid is not None:
            ops.append(self.adc.set_solenoid_op(solenoid))
        transact(self.counter, ops)
        if solenoid is not None:
            self._solenoid = bool(solenoid)

    def _valves_open_at(self, t_s: float) -> bool:
        """Whether a non-zero valve command was in effect at monotonic time ``t_s``: the last write if it landed
        by then, else the one before it (an overrun whose write came after the next release still left the
        valves open on the stale command)."""
        return self._last_write_nonzero if self._last_write_t <= t_s else self._prev_write_nonzero

    def _safe_outputs(self) -> None:
        """Zero DACs, solenoid off; best effort (a dead link cannot be written: the PMAC watchdog covers it)."""
        self._solenoid = False
        self._last_write_nonzero = self._prev_write_nonzero = False
        try:
            ops = [Op(WRITE, AddressSpace.A16, self.config.adc.dout_addr, 0)]  # hydraulics first: it does not need the PLCs
            ops += self.dpram.dac_ops([0.0] * self.config.pmac.axes, self._watchdog % 0xFFFF + 1)
            self._watchdog = self._watchdog % 0xFFFF + 1
            transact(self.counter, ops)
        except VmeError:
            pass

    def _fault(self, name: str, detail: str) -> None:
        if name not in self._faults:
            self._faults.append(name)
        if self.fault_detail is None:
            self.fault_detail = f"{name}: {detail}"
        if self._lifecycle is not Lifecycle.ERROR:
            self.error(f"{name}: {detail}")
        else:
            self._safe_outputs()

    # ---------------------------------------------------------------- interface
    def read(self) -> RobotState:
        """Wait for the next tick, do its input I/O and return the state (faults detected here)."""
        self._require(Lifecycle.INACTIVE, Lifecycle.ACTIVE, Lifecycle.ERROR, what="read()")
        active = self._lifecycle is Lifecycle.ACTIVE
        timing = None
        if self.loop is not None:
            if not self._loop_armed:
                self.loop.start() if not self.loop.running else self.loop.rearm()
                self._loop_armed = True
            else:
                timing = self.loop.wait()
        t_wake = time.perf_counter()
        if self._t_read_done is not None and self._tick > 0:
            self.counter.close_tick()  # the tick that just ended: its input I/O and the write() after it
        else:
            self.counter.discard_tick()  # set-up transfers before the first tick
        self._tick += 1
        if timing is not None and timing.missed and active:
            hazard = self._valves_open_at(timing.release_s)
            if hazard and self.config.fault_on_deadline_miss:
                self._fault(FAULT_DEADLINE, f"tick {self._tick} started {timing.late_s * 1e3:.1f} ms after its "
                            f"release (limit {self.loop.late_limit_s * 1e3:.1f} ms) with the valves open")  # type: ignore[union-attr]
            else:
                self.benign_misses += 1
        if self._lifecycle is Lifecycle.ERROR:
            return self._read_in_error()
        try:
            if self.lockstep:
                self.counter.sync()
            state = self._input_io()
        except AdcTimeout as exc:
            self._fault(FAULT_ADC, str(exc))
            return self._faulted_state()
        except InconsistentCount as exc:
            self._fault(FAULT_ENCODER_INCONSISTENT, str(exc))
            return self._faulted_state()
        except VmeError as exc:
            self._fault(FAULT_LINK, str(exc))
            return self._faulted_state()
        self._check(state, active)
        if self._faults:
            state = self._faulted_state(state)
        self._io.push(time.perf_counter() - t_wake + self._io_write_s)
        self._io_write_s = 0.0
        self._t_read_done = time.perf_counter()
        return state

    def _input_io(self) -> RobotState:
        ops = self.adc.start_ops() + self.dpram.encoder_ops()
        words = transact(self.counter, ops)
        enc = self.dpram.decode_encoders(words[2:])
        self.retries += enc.retries
        data, _ = self.adc.collect()
        base_v = np.array([counts_to_volts(data[c]) for c in BASE_CHANNELS])
        bridges = np.array([counts_to_volts(data[c]) for c in BRIDGE_CHANNELS])
        self._enc = enc
        state = RobotState(
            t_s=self._tick * self.period_s,
            tick=self._tick,
            q_rad=enc.counts.astype(float) * self._step,
            base_wrench=self.config.base_sensor.wrench(base_v),
            wrist_bridges_v=bridges,
            hydraulics_on=self._solenoid and not enc.heartbeat & HEARTBEAT_TRIPPED,
        )
        self._last_state = state
        return state

    def _check(self, state: RobotState, active: bool) -> None:
        enc = self._enc
        hb = enc.heartbeat & HEARTBEAT_MASK
        hb_moved = self._prev_hb is None or hb != self._prev_hb
        if self._prev_hb is not None:
            self._hb_same = 0 if hb_moved else self._hb_same + 1
            if self._hb_same >= self.config.heartbeat_stale_ticks:
                self._fault(FAULT_HEARTBEAT, f"the PLC heartbeat stayed at {hb} for {self._hb_same} tick(s): the PMAC PLCs "
                            "have stopped copying encoders and DACs")
        if active and enc.heartbeat & HEARTBEAT_TRIPPED:
            self._fault(FAULT_WATCHDOG, "the PMAC watchdog PLC has tripped (DACs zeroed, solenoid interlock open)")
        if self._prev_seq is not None and hb_moved and self._prev_hb is not None:
            same = np.array(self._prev_seq) == np.array(enc.seq)
            self._seq_same = np.where(same, self._seq_same + 1, 0)
            j = int(np.argmax(self._seq_same))
            if self._seq_same[j] >= self.config.copy_stall_ticks:
                self._fault(FAULT_ENCODER_FROZEN, f"joint {j + 1}: the PLC copy of its encoder stalled (sequence "
                            f"{enc.seq[j]} unchanged for {self._seq_same[j]} ticks while the heartbeat advanced)")
        self._prev_hb = hb
        self._prev_seq = enc.seq
        if active and self._solenoid:
            fm = self._frozen
            j = fm.update(enc.counts, state.q_rad, state.base_wrench, self._cmd)
            if j is not None:
                self._fault(FAULT_ENCODER_FROZEN, f"joint {j + 1}: count {int(enc.counts[j])} unchanged while its valve "
                            f"({self._cmd[j]:+.2f} V) drives it {fm.drive_nm[j]:+.0f} Nm past the torque it carries "
                            f"({fm.load_nm[j]:+.0f} Nm, friction bound {fm.band[j]:.0f} Nm): "
                            f"{np.degrees(fm.expected_rad[j]):.2f} deg of motion expected, not one count seen")
        else:
            self._frozen.armed = False

    def _faulted_state(self, state: RobotState | None = None) -> RobotState:
        s = state or self._last_state
        if s is None:
            z = np.zeros(6)
            return RobotState(self._tick * self.period_s, self._tick, z, z.copy(), np.zeros(8), False, tuple(self._faults))
        return RobotState(self._tick * self.period_s, self._tick, s.q_rad, s.base_wrench, s.wrist_bridges_v, False,
                          tuple(self._faults))

    def _read_in_error(self) -> RobotState:
        """In error: keep the outputs safe and keep reporting the sensors while the link lets us."""
        self._safe_outputs()
        try:
            if self.lockstep:
                self.counter.sync()
            self._input_io()
        except VmeError:
            pass
        return self._faulted_state()

    def write(self, command: ValveCommand) -> None:
        """Send the valve voltages to the DAC words now (they reach the valves at the PLC's next scan)."""
        if not isinstance(command, ValveCommand):
            raise TypeError(f"write() takes a ValveCommand, got {type(command).__name__}")
        if self._lifecycle is Lifecycle.ERROR:
            self.ignored_writes += 1
            return
        self._require(Lifecycle.ACTIVE, what="write()")
        t0 = time.perf_counter()
        if self._t_read_done is not None:
            self._compute.push(t0 - self._t_read_done)
        volts = np.asarray(command.dac_v, dtype=float)
        try:
            self._write_outputs(volts)
        except VmeError as exc:
            self._fault(FAULT_LINK, str(exc))
            return
        self._cmd = volts
        self._prev_write_nonzero = self._last_write_nonzero
        self._last_write_t = time.monotonic()
        self._last_write_nonzero = any(dac_word(v) for v in volts)
        self._io_write_s = time.perf_counter() - t0

    def set_hydraulics(self, on: bool) -> None:
        """Energize or drop the hydraulic supply solenoid (energized only while active)."""
        self._require(Lifecycle.INACTIVE, Lifecycle.ACTIVE, what="set_hydraulics()")
        self._hyd_request = bool(on)
        want = self._hyd_request and self._lifecycle is Lifecycle.ACTIVE
        try:
            transact(self.counter, [self.adc.set_solenoid_op(want)])
        except VmeError as exc:
            self._fault(FAULT_LINK, str(exc))
            return
        self._solenoid = want
        self._frozen.armed = False

    # ---------------------------------------------------------------- statistics
    @property
    def faults(self) -> tuple[str, ...]:
        return tuple(self._faults)

    def report(self) -> dict[str, Any]:
        """Per-tick figures: transfers, compute (read returned -> write called), I/O, and the loop's timing."""
        t = self.counter.stats
        out: dict[str, Any] = {
            "ticks": self._tick,
            "transfers_per_tick_max": t.max,
            "transfers_per_tick_mean": round(t.mean, 2),
            "transfers_per_tick_last": t.last,
            "transfer_budget": self.config.transfer_budget,
            "count_rereads": self.retries,
            "compute_ms_p50": round(self._compute.pct(50) * 1e3, 4),
            "compute_ms_p99": round(self._compute.pct(99) * 1e3, 4),
            "compute_ms_max": round(self._compute.max * 1e3, 4),
            "io_ms_p50": round(self._io.pct(50) * 1e3, 4),
            "io_ms_p99": round(self._io.pct(99) * 1e3, 4),
            "io_ms_max": round(self._io.max * 1e3, 4),
            "faults": list(self._faults),
            "fault_detail": self.fault_detail,
            "clock": "lock-step emulator" if self.loop is None else "real-time loop",
        }
        if self.loop is not None:
            s = self.loop.stats
            out.update(deadline_misses=s.deadline_misses, worst_late_ms=round(s.worst_late_s * 1e3, 4),
                       jitter_ms_p99=round(s.jitter_p99_s * 1e3, 4), jitter_ms_max=round(s.jitter_max_s * 1e3, 4),
                       sched=s.sched, gc=s.gc, benign_misses=self.benign_misses)
        else:
            out.update(deadline_misses=0, worst_late_ms=0.0)
        return out

    def __enter__(self) -> "VmeRobot":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()
