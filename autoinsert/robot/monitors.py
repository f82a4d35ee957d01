"""Fault monitors: what the controller can tell, from its own sensors alone, that a sensor, a valve or the loop
has failed.

Each monitor is fed one tick at a time and returns the names of the faults it
sees that tick (empty when all is well). They use only what the real system
gives: the readings, the commands the controller wrote, and the clock.

- :class:`ChannelMonitor`: a set of noisy channels read each tick (the eight
  wrist bridges, the six wrist wrench channels where there are no bridges,
  the base sensor). Every channel carries reading noise, so a whole reading
  identical to the last one means no new reading arrived (``<name>_frozen``);
  one channel identical for several ticks while the others change is a stuck
  channel (``<name>_stuck``); a channel at its converter's full scale is
  saturated (``<name>_saturated``). Only a channel that has been changing
  every tick (:data:`LIVE_TICKS`) counts as stuck: a noise-free source
  repeats by design (and its repeat rate, near one, puts off the whole
  reading's frozen verdict for thousands of ticks). A channel is saturated after ``saturation_ticks`` at full scale
  (the testbed's rigid impacts spike one reading past the range: measured,
  single ticks only in fault-free runs). A converter's quantization makes a quiet channel repeat now and
  then: the runs that count are those as unlikely as one in 1e9 at the
  repeat rate the channel has shown (one in 1e12 for the whole reading).
- :class:`JointMonitor`: the resolvers against the joints' top speeds (a
  count change no joint can make in one period is a ``resolver_jump``), the
  joints against the valve commands (a servovalve is a velocity source: a
  joint moving against its valve's opening, or faster than it allows, is
  driven by something else: a stuck valve, or gravity winning over a lost
  supply, ``joint_uncommanded``; one that does not move under a full
  command has lost its force, ``joint_not_following``), and the clock (a
  period much longer than 10 ms is an ``overrun``).

- :class:`ForceAgreementMonitor`: the wrist sensor against the base sensor.
  The arm's weight does not change, so the force it exerts on its base
  changes only by the contact force on the plate (and the arm's inertia):
  a step in the difference of the two, between one window's mean and the
  next's, is a bias on one of them (``wrist_base_disagree``).

What physics hides is said where it applies: a frozen resolver is invisible
while its joint is at rest (the reading is right); a bias step on the wrist
is a force step like contact onset to the wrist alone, and the base sensor,
which tells them apart, also feels the whole arm's inertia (tens of newtons
in a stick-slip jump), so only a step beyond :attr:`MonitorLimits.agreement_limit_n`,
over windows of half a second, is told.
The thresholds are the fault-free runs' extremes with a margin (see
docs/benchmarks.md, "Faults mid-insertion"), so that no fault-free run trips
them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .model import NominalModel

__all__ = ["ADC_FULL_SCALE_V", "LIVE_TICKS", "VALVE_FULL_OPEN_V", "MonitorLimits", "ChannelMonitor", "JointMonitor",
           "FrozenEncoderMonitor", "ForceAgreementMonitor"]

#: The Data Translation ADC's input range (the wrist bridges): +-10 V.
ADC_FULL_SCALE_V = 10.0
#: Ticks in a row a channel must have changed (its reading noise) before a repeat of it counts as a fault.
LIVE_TICKS = 10
#: The servovalve command at full opening: the valves' rated 8 mA through the 0.83 mA/V amplifiers (thesis 2.2).
VALVE_FULL_OPEN_V = 8.0e-3 / 8.30e-4


def _positive(owner: str, name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{owner}.{name}: expected a positive number, got {value!r}")


@dataclass(frozen=True)
class MonitorLimits:
    """The monitors' thresholds (ticks are 10 ms control periods)."""

    frozen_ticks: int = 2  # a whole reading repeated this many times in a row: no new reading
    stuck_ticks: int = 3  # one channel repeated this many times while others change: stuck
    saturation_fraction: float = 0.999  # of full scale ...
    saturation_ticks: int = 2  # ... this many ticks in a row (a rigid impact spikes one reading past the range)
    overrun_periods: float = 1.5  # a period longer than this many nominal ones
    jump_margin_counts: int = 3  # resolver counts beyond what the top speed allows in one period
    motion_window_ticks: int = 3  # joint motion is compared with what the valves allow over this many ticks
    motion_margin_counts: int = 2  # motion beyond that by more than this many counts (12-bit ones: below) ...
    motion_margin_speed: float = 0.05  # ... plus this fraction of the joint's top speed (load droop) is a fault
    lag_volts: float = 9.0  # a valve command this strong ...
    lag_ticks: int = 40  # ... for this many ticks without the joint moving its way: not following
    agreement_window_ticks: int = 75  # the wrist and base forces are compared as means over this many ticks ...
    agreement_limit_n: float = 25.0  # ... a step in their difference beyond this between two windows is a fault

    def __post_init__(self) -> None:
        for name in ("frozen_ticks", "stuck_ticks", "saturation_ticks", "jump_margin_counts", "motion_window_ticks",
                     "motion_margin_counts", "lag_ticks", "agreement_window_ticks"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"MonitorLimits.{name}: expected a positive integer, got {v!r}")
        for name in ("saturation_fraction", "overrun_periods", "lag_volts", "motion_margin_speed", "agreement_limit_n"):
            _positive("MonitorLimits", name, getattr(self, name))


class ChannelMonitor:
    """Frozen, stuck and saturated channels of one sensor (``name``: ``wrist``, ``base``)."""

    def __init__(self, name: str, full_scale: tuple[float, ...] | float | None,
                 limits: MonitorLimits | None = None) -> None:
        self.name = name
        self.limits = limits or MonitorLimits()
        self._full = None if full_scale is None else np.abs(np.asarray(full_scale, dtype=float))
        self._prev: list[float] | None = None
        self._start(0)

    def _start(self, n: int) -> None:
        """Per-channel state for ``n`` channels (set again at the first reading, which gives ``n``). Plain
        lists: a reading has 6-8 channels, where numpy's per-call cost is most of the work."""
        self._run = [0] * n  # ticks in a row it repeated (the run going on)
        self._changing = [0] * n  # ticks in a row it changed (its noise shows)
        self._live = [False] * n  # it had been changing every tick before the run going on
        self._railed = [0] * n  # ticks in a row at full scale
        self._repeats = [0.0] * n  # repeats in the runs that ended (a converter's quantization makes a
        self._changes = [0.0] * n  # channel with little noise repeat often): its repeat rate
        full = self._full
        self._full_l = None if full is None else np.broadcast_to(full, (n,)).tolist()  # a scale for each channel

    def _run_needed(self) -> tuple[np.ndarray, int]:
        """Per channel, the repeats in a row that are a fault, and the same for the whole reading: at least the
        limits, and as many as make the run as unlikely as one in 1e9 (1e12 for the whole reading) at the
        repeat rate each channel has shown: a run checks some 1e5 channel-ticks."""
        lim = self.limits
        repeats, changes = np.array(self._repeats), np.array(self._changes)
        p = (repeats + 0.1) / (repeats + changes + 1.0)  # a float channel: ~0; quantized: ~0.05
        each = np.maximum(lim.stuck_ticks, np.ceil(math.log(1e-9) / np.log(np.minimum(p, 0.999)))).astype(int)
        # the whole reading counts the runs going on too (a source that never changes has no noise to lose);
        # a stuck channel is judged only once it has shown its noise (live), so its own run may not count
        shown = repeats + np.array(self._run)
        p_all = (shown + 0.1) / (shown + changes + 1.0)
        whole = max(lim.frozen_ticks, int(math.ceil(math.log(1e-12) / float(np.log(np.minimum(p_all, 0.999)).sum()))))
        return each, whole

    def update(self, values: np.ndarray) -> tuple[str, ...]:
        """The faults this reading shows."""
        v = np.asarray(values, dtype=float).tolist()
        lim = self.limits
        prev = self._prev
        if prev is None:
            self._start(len(v))
            same = [False] * len(v)
        else:
            same = [a == b for a, b in zip(prev, v)]
        run, changing, live = self._run, self._changing, self._live
        for i, s in enumerate(same):
            if s:
                run[i] += 1
            else:
                self._repeats[i] += run[i]  # a run of repeats ended
                self._changes[i] += 1.0
                run[i] = 0
                # live once it has changed LIVE_TICKS ticks in a row: it carries noise, so a repeat of it is a
                # fault (a scripted or noise-free source repeats by design and is never live)
                live[i] = changing[i] + 1 >= LIVE_TICKS
            changing[i] = 0 if s else changing[i] + 1
        self._prev = v
        out = []
        # the thresholds are at least the limits: a shorter run than both cannot be a fault
        if max(run) >= min(lim.frozen_ticks, lim.stuck_ticks):
            each, whole = self._run_needed()
            stuck = [r if ok else 0 for r, ok in zip(run, live)]
            if min(run) >= whole:  # every channel repeated that long: no new reading
                out.append(f"{self.name}_frozen")
            else:
                over_each = [i for i, (r, e) in enumerate(zip(stuck, each)) if r >= e]
                if over_each:
                    out.append(f"{self.name}_stuck ch{over_each[0] + 1}")
        full = self._full_l
        if full is not None:
            railed = self._railed
            for i, x in enumerate(v):
                railed[i] = railed[i] + 1 if abs(x) >= lim.saturation_fraction * full[i] else 0
            over = [i for i, r in enumerate(railed) if r >= lim.saturation_ticks]
            if over:
                out.append(f"{self.name}_saturated ch{over[0] + 1}")
        return tuple(out)


class JointMonitor:
    """Resolver jumps, joints moving against or not following their valves, and overruns of the period."""

    def __init__(self, model: NominalModel, period_s: float, limits: MonitorLimits | None = None) -> None:
        self.limits = lim = limits or MonitorLimits()
        self.period_s = period_s
        self._count_rad = 2.0 * math.pi / model.resolver_counts_per_rev
        # the motion margin is a slip of the joint, not a reading: in counts of the Titan II's 12-bit converters,
        # which finer ones (the 16-bit upgrade) read as more counts (fault-free 16-bit pybullet trials moved a
        # joint 43 of their counts against its valve)
        self._margin_rad = lim.motion_margin_counts * max(self._count_rad, 2.0 * math.pi / 4096)
        speed = np.array([j.max_speed_rad_s for j in model.joints])
        self._max_step_rad = (np.ceil(speed * period_s / self._count_rad) + lim.jump_margin_counts) * self._count_rad
        self._prev_q: np.ndarray | None = None
        self._prev_t: float | None = None
        self._max_speed = speed
        self._prev_open: np.ndarray | None = None
        self._window: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (moved, could move -, could move +)
        self._lag = np.zeros(6, dtype=int)
        self._lag_move = np.zeros(6)

    def update(self, t_s: float, q_rad: np.ndarray, command_v: np.ndarray | None) -> tuple[str, ...]:
        """The faults this tick shows; ``command_v``: the valve voltages written before it (None: none)."""
        q = np.asarray(q_rad, dtype=float)
        out: list[str] = []
        lim = self.limits
        if self._prev_t is not None and t_s - self._prev_t > lim.overrun_periods * self.period_s:
            out.append(f"overrun {1e3 * (t_s - self._prev_t):.0f} ms")
        if self._prev_q is not None:
            dq = q - self._prev_q
            jump = np.flatnonzero(np.abs(dq) > self._max_step_rad + 1e-12)
            if jump.size:
                j = int(jump[0])
                out.append(f"resolver_jump j{j + 1} {dq[j] / self._count_rad:+.0f} counts")
            if command_v is not None:
                out.extend(self._valves(dq, np.asarray(command_v, dtype=float)))
        self._prev_q, self._prev_t = q.copy(), float(t_s)
        return tuple(out)

    def _valves(self, dq: np.ndarray, u: np.ndarray) -> list[str]:
        """Motion the valves cannot explain (a joint moving against them, or faster than they open: a stuck
        valve, or gravity winning over a lost supply), and joints not following a full command."""
        lim = self.limits
        opening = np.clip(u / VALVE_FULL_OPEN_V, -1.0, 1.0)
        # the spool lags the command by a few ms: the tick's opening is between the last command and this one
        lo = np.minimum(opening, self._prev_open) if self._prev_open is not None else opening
        hi = np.maximum(opening, self._prev_open) if self._prev_open is not None else opening
        self._prev_open = opening
        reach = self._max_speed * self.period_s
        self._window.append((dq, np.minimum(lo, 0.0) * reach, np.maximum(hi, 0.0) * reach))
        if len(self._window) > lim.motion_window_ticks:
            self._window.pop(0)
        d = sum(w[0] for w in self._window)
        p_lo = sum(w[1] for w in self._window)
        p_hi = sum(w[2] for w in self._window)
        unexplained = d - np.clip(d, p_lo, p_hi)
        out = []
        margin = self._margin_rad + lim.motion_margin_speed * reach * len(self._window)
        bad = np.flatnonzero(np.abs(unexplained) > margin + 1e-12)
        if bad.size:
            j = int(bad[0])
            out.append(f"joint_uncommanded j{j + 1} {unexplained[j] / self._count_rad:+.0f} counts")
        full = np.abs(u) >= lim.lag_volts
        self._lag = np.where(full, self._lag + 1, 0)
        self._lag_move = np.where(full, self._lag_move + dq * np.sign(u), 0.0)
        lag = np.flatnonzero((self._lag >= lim.lag_ticks) & (self._lag_move < self._count_rad))
        if lag.size:
            out.append(f"joint_not_following j{int(lag[0]) + 1}")
        return out


class FrozenEncoderMonitor:
    """Rule (b) of ``encoder_frozen``: the valve drives a joint past its friction, yet its count does not move.

    The servovalve makes the actuator close to a velocity source: at stall it
    produces ``T`` = ``stall_frac_per_v`` x the rated torque per volt (up to
    the rating), and the joint runs at ``(drive - friction) / B`` where
    ``drive = clip(T V) - tau_load`` and ``B = T / (speed_frac_per_v x
    slew rate)`` is the pressure-flow damping. A joint can stay put only
    while ``|drive|`` is within its friction (stiction, ``friction_frac`` of
    the rating): against a fixture the load grows with the push, so the drive
    stays inside the friction however far the valve is opened.

    ``tau_load`` is the torque the joint carries, measured, not modelled: the
    nominal holding torque of the arm's own links (pinocchio, no payload) plus
    the eq. 3-7 projection on the joint of the base wrench's residual against
    the nominal arm's gravity wrench. Everything outboard the links do not
    explain (the payload, a contact, a push against the fixture) appears in that
    residual and is carried by the joint, so a joint pushing against the
    fixture has a large ``tau_load`` and no drive, while a joint whose resolver
    stopped reporting runs free: its load is the gravity it always had and the
    drive is the whole valve torque.

    Because a contact's reaction can only hold a joint, never drive it, the
    valve is compared with the whole range between the nominal links' torque
    and the measured one (the drive is the valve's distance from that range):
    a large measured load is taken as what may be holding the joint, never as
    what pushes it. The measured load is low-pass filtered (``filter_s``), and
    the implied speed follows the actuator's time constant (the same filter).

    Each tick the speed the drive implies beyond friction plus a margin
    (``margin_frac`` of the rating per joint: base-sensor noise, model
    errors, accelerations) is integrated into the motion the joint must have
    made since its count last changed (leaking with ``window_s``, so that a
    marginal excess held for a long stall does not add up); more than
    ``motion_counts`` resolver counts of it without a count is the fault.
    Joints in ``contact_gated`` are not judged while another joint is stalled
    (no count for 5 ticks) with its valve 1.5 friction bands from its nominal
    load and the measured load explaining it, and for 1 s after: the base
    sensor does not resolve their torques in a jam. The friction bound makes the
    expected motion a lower bound of the real one, so a joint that moves
    legitimately changes its count first.
    """

    def __init__(self, model: NominalModel, step_rad: float, period_s: float, *, motion_counts: float = 4.0,
                 stall_frac_per_v: float = 0.415, speed_frac_per_v: float = 0.104, friction_frac: float = 0.30,
                 margin_frac: tuple[float, ...] = (0.10,) * 6, window_s: float = 0.3, filter_s: float = 0.02,
                 contact_gated: tuple[bool, ...] = (False,) * 5 + (True,)) -> None:
        from .kinematics import Kinematics

        self.kin = Kinematics(model, None)  # the arm's own links: the payload is part of the measured residual
        tmax = np.array([j.max_torque_nm for j in model.joints], dtype=float)
        wmax = np.array([j.max_speed_rad_s for j in model.joints], dtype=float)
        self.stall_per_v = stall_frac_per_v * tmax  # Nm/V at stall
        self.tmax = tmax
        self.damping = self.stall_per_v / (speed_frac_per_v * wmax)  # B [Nm s/rad]
        self.band = (friction_frac + np.asarray(margin_frac, dtype=float)) * tmax
        self.limit_rad = float(motion_counts) * step_rad
        self.period_s = float(period_s)
        axes = len(tmax)
        self.ref_counts = np.zeros(axes, dtype=np.int64)
        self.expected_rad = np.zeros(axes)
        self.drive_nm = np.zeros(axes)
        self.load_nm = np.zeros(axes)
        self._load_f: np.ndarray | None = None
        self._speed = np.zeros(axes)
        self.gated = np.asarray(contact_gated, dtype=bool)
        self._contact_hold = max(1, int(round(1.0 / self.period_s)))
        self._contact_ticks = 0
        self._still = np.zeros(axes, dtype=int)
        self._alpha = 1.0 - math.exp(-self.period_s / filter_s) if filter_s > 0 else 1.0
        self._leak = math.exp(-self.period_s / window_s)
        self.armed = False
        self._zero = np.zeros(axes)

    def reset(self, counts: np.ndarray) -> None:
        self.ref_counts = np.array(counts, dtype=np.int64)
        self.expected_rad[:] = 0.0
        self._load_f = None
        self._speed = np.zeros_like(self.expected_rad)
        self._contact_ticks = 0
        self._still = np.zeros(len(self.expected_rad), dtype=int)
        self.armed = True

    def load_torque(self, q_rad: np.ndarray, base_wrench: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nominal links' holding torques [Nm], and the torques the joints carry (holding sign): those plus
        eq. 3-7 of the base wrench the nominal links do not explain."""
        from .bsc import _joint_torques, _local_axes

        m, d = self.kin.pin_model, self.kin.data
        tau_g = pin.rnea(m, d, q_rad, self._zero, self._zero).copy()  # and the link forces d.f
        pin.forwardKinematics(m, d, q_rad)  # rnea leaves d.oMi incomplete: the placements from here
        f1 = d.oMi[1].act(d.f[1])
        w_g = -np.concatenate([f1.linear, f1.angular])  # the nominal arm's gravity wrench on its base
        n = len(self.tmax)
        origins = np.empty((n, 3))
        rotations = np.empty((n, 3, 3))
        for i in range(n):
            placement = d.oMi[i + 1]
            origins[i] = placement.translation
            rotations[i] = placement.rotation
        axes = np.einsum("nij,nj->ni", rotations, _local_axes(self.kin))
        return tau_g, tau_g + _joint_torques(np.asarray(base_wrench, dtype=float) - w_g, origins, axes)

    def update(self, counts: np.ndarray, q_rad: np.ndarray, base_wrench: np.ndarray, volts_applied: np.ndarray) -> int | None:
        """The first joint (0-based) that looks frozen, or None. ``volts_applied``: the command of the last period."""
        if not self.armed:
            self.reset(counts)
            return None
        tau_g, load = self.load_torque(q_rad, base_wrench)
        if self._load_f is None:
            self._load_f = load
        load = self._load_f = self._load_f + self._alpha * (load - self._load_f)  # low-pass: sensor noise, impacts
        valve = np.minimum(np.maximum(self.stall_per_v * np.asarray(volts_applied, dtype=float), -self.tmax), self.tmax)
        # absolute: the valve's stall torque outside everything that may be holding the joint
        lo, hi = np.minimum(tau_g, load), np.maximum(tau_g, load)
        drive = np.where(valve > hi, valve - hi, np.where(valve < lo, valve - lo, 0.0))
        self.load_nm, self.drive_nm = load, drive
        speed = np.maximum(np.abs(drive) - self.band, 0.0) / self.damping
        # joints whose torque the base sensor resolves poorly (the wrist roll: 68 Nm against the moments of the
        # whole arm) are not judged while another joint pushes against something: its valve is outside its
        # friction band about the nominal links' load, and the measured load explains it (contact, a jam)
        moved = counts != self.ref_counts
        self._still = np.where(moved, 0, self._still + 1)
        pushing = (np.abs(valve - tau_g) > 1.5 * self.band) & (np.abs(drive) <= self.band) & (self._still >= 5) & ~self.gated
        if np.any(pushing):
            self._contact_ticks = self._contact_hold
        elif self._contact_ticks > 0:
            self._contact_ticks -= 1
        if self._contact_ticks > 0:
            speed = np.where(self.gated, 0.0, speed)
        # the joint takes the actuator's time constant to reach that speed (spool, pressure build-up, inertia)
        self._speed = self._speed + self._alpha * (speed - self._speed)
        speed = self._speed
        self.ref_counts[moved] = counts[moved]
        self.expected_rad *= self._leak  # motion expected over about the last window_s, not since ever
        self.expected_rad += speed * self.period_s
        self.expected_rad[moved] = 0.0
        j = int(np.argmax(self.expected_rad))
        return j if self.expected_rad[j] > self.limit_rad else None


class ForceAgreementMonitor:
    """The wrist's contact force against the base sensor's force, both in base axes (:mod:`autoinsert.robot.bsc`).

    Everything on the arm but the contact is its own constant weight, so the
    force the arm exerts on its base is that weight plus the contact force on
    the plate (the force the surfaces push it with), plus the links' inertia:
    ``F_base - f_contact`` stays put while the two sensors agree. Its mean
    over the last ``agreement_window_ticks`` is compared with the mean over
    the window before; a difference beyond ``agreement_limit_n`` is a step one
    sensor made alone: a wrist (or base) bias. The windows average the wrist's
    reading noise and the arm's accelerations (a mean inertial force is the
    mass times a change of speed over the window); a slow drift of the
    wrist's payload compensation with the orientation passes.
    """

    def __init__(self, limits: MonitorLimits | None = None) -> None:
        self.limits = limits or MonitorLimits()
        self.reset()

    def reset(self) -> None:
        """Forget the history (no verdict until two windows have filled again)."""
        self._buf = np.zeros((2 * self.limits.agreement_window_ticks, 3))
        self._n = 0
        self._sum_new = np.zeros(3)  # of the newer window's differences
        self._sum_old = np.zeros(3)  # of the older window's

    def update(self, base_force_n: np.ndarray, contact_force_base_n: np.ndarray) -> tuple[str, ...]:
        """This tick's verdict from the base sensor's force and the wrist's contact force [N], both in base axes."""
        w = self.limits.agreement_window_ticks
        d = np.asarray(base_force_n, dtype=float)[:3] - np.asarray(contact_force_base_n, dtype=float)[:3]
        i = self._n % (2 * w)
        leaving_new = self._buf[(i - w) % (2 * w)]  # the oldest of the newer window moves to the older one
        if self._n >= w:
            self._sum_new -= leaving_new
            self._sum_old += leaving_new
        if self._n >= 2 * w:
            self._sum_old -= self._buf[i]
        self._buf[i] = d
        self._sum_new += d
        self._n += 1
        if self._n < 2 * w:
            return ()
        step = float(np.linalg.norm(self._sum_new - self._sum_old)) / w
        if step > self.limits.agreement_limit_n:
            return (f"wrist_base_disagree {step:.0f} N",)
        return ()
