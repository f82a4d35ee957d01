"""Faults a trial can be given mid-insertion: the vocabulary, one trial's fault, and how its run is judged.

The vocabulary (:data:`KINDS`), each with the layer it breaks:

- wrist sensor: ``wrist_dropout`` (no new readings: the last one repeats),
  ``wrist_stuck`` (one bridge, or one wrench channel on the kinematic
  simulator, holds its value), ``wrist_saturation`` (one channel at full
  scale), ``wrist_bias`` (a force step on one axis, ``size_n``);
- resolvers: ``resolver_freeze`` (one joint's reading stops),
  ``resolver_jump`` (one joint's count jumps by ``counts`` and stays off);
- ``base_dropout``: the base force sensor's readings stop;
- ``valve_stuck``: one servovalve stuck open at ``fraction`` of its range,
  whatever is commanded (no flow once the supply is off);
- ``pressure_loss``: the supply drops to ``fraction`` of its pressure;
- ``link_loss``, ``late_reply``: the VME link stops answering, or answers
  ``delay_ms`` late (the emulator only);
- ``overrun``: one control period lasts ``periods`` periods (the world runs
  on with the last command).

The kinematic simulator has no joints, valves, base sensor or supply (its
plate tracks the command perfectly): it takes the wrist kinds and the overrun.
The pybullet testbed takes all but the link's; the emulator all. The
injectors are the simulators' (:mod:`sims.faults`); :func:`draw_fault` picks
one fault for a trial from its seed, and :func:`judge_fault` says how the run
ended and whether it was safe, from the simulator's truth after the
injection.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = ["KINDS", "ENDINGS", "FaultError", "FaultKind", "FaultSpec", "FaultTruth", "kinds_for", "parse_faults",
           "draw_fault", "judge_fault", "STOPPED_M_S", "STOP_WITHIN_TICKS", "PUSHING_N"]


class FaultError(ValueError):
    """A fault specification that names no known fault, or a fault the backend cannot take."""


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault: what it breaks, and the backends that can take it."""

    name: str
    description: str
    backends: tuple[str, ...]


_ALL = ("kinematic", "pybullet", "vme")
_JOINTED = ("pybullet", "vme")
KINDS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("wrist_dropout", "the wrist sensor gives no new readings (the last one repeats)", _ALL),
    FaultKind("wrist_stuck", "one wrist channel holds its value", _ALL),
    FaultKind("wrist_saturation", "one wrist channel at full scale", _ALL),
    FaultKind("wrist_bias", "a force step of size_n on one wrist axis", _ALL),
    FaultKind("resolver_freeze", "one joint's resolver reading stops", _JOINTED),
    FaultKind("resolver_jump", "one joint's resolver count jumps by counts", _JOINTED),
    FaultKind("base_dropout", "the base force sensor gives no new readings", _JOINTED),
    FaultKind("valve_stuck", "one servovalve stuck open at fraction of its range", _JOINTED),
    FaultKind("pressure_loss", "the hydraulic supply drops to fraction of its pressure", _JOINTED),
    FaultKind("link_loss", "the VME link stops answering", ("vme",)),
    FaultKind("late_reply", "the VME link answers delay_ms late", ("vme",)),
    FaultKind("overrun", "one control period lasts periods periods", _ALL),
)}

#: Injection ticks are drawn uniformly between these, per backend (about the fault-free runs' lengths; through the
#: emulator the first 30 s, as its link faults run in real time).
TICK_RANGE = {"kinematic": (50, 1000), "pybullet": (100, 8000), "vme": (100, 3000)}


def _fault_base(backend: str) -> str:
    """The backend whose faults ``backend`` takes: a variant's base; the ``emulator`` backend is the VME link's."""
    if backend.startswith("pybullet"):
        return "pybullet"
    return "vme" if backend == "emulator" else backend


def kinds_for(backend: str) -> tuple[str, ...]:
    """The fault kinds backend ``backend`` (a backend or variant name's base) can take."""
    base = _fault_base(backend)
    return tuple(k.name for k in KINDS.values() if base in k.backends)


def parse_faults(text: str, backend: str) -> tuple[str, ...]:
    """``all`` or comma-separated kind names, for ``backend``; unknown or unsupported kinds are refused."""
    names = kinds_for(backend)
    if not isinstance(text, str) or not text.strip():
        raise FaultError(f"--faults: expected 'all' or kind names separated by commas ({', '.join(KINDS)})")
    if text.strip() == "all":
        return names
    out = []
    for raw in text.split(","):
        k = raw.strip()
        if k not in KINDS:
            raise FaultError(f"--faults: unknown fault kind {k[:40]!r}; known: {', '.join(KINDS)}")
        if k not in names:
            raise FaultError(f"--faults: the {backend} backend cannot take {k!r} ({KINDS[k].description}); it takes: "
                             f"{', '.join(names)}")
        if k not in out:
            out.append(k)
    return tuple(out)


@dataclass(frozen=True)
class FaultSpec:
    """One fault of one trial: its kind, the tick it starts at, and its parameters."""

    kind: str
    tick: int
    params: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise FaultError(f"FaultSpec.kind: expected one of {', '.join(KINDS)}, got {self.kind!r}")
        if isinstance(self.tick, bool) or not isinstance(self.tick, int) or self.tick < 1:
            raise FaultError(f"FaultSpec.tick: expected a positive integer, got {self.tick!r}")
        for name, value in self.params:
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise FaultError(f"FaultSpec.params[{name!r}]: expected a finite number, got {value!r}")

    def param(self, name: str) -> float:
        return dict(self.params)[name]

    def to_json(self) -> str:
        return json.dumps({"kind": self.kind, "tick": self.tick, "params": dict(self.params)}, sort_keys=True,
                          separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "FaultSpec":
        d = json.loads(text)
        return cls(d["kind"], int(d["tick"]), tuple(sorted((str(k), float(v)) for k, v in d["params"].items())))

    def describe(self) -> str:
        p = ", ".join(f"{k}={v:g}" for k, v in self.params)
        return f"{self.kind} at tick {self.tick}" + (f" ({p})" if p else "")


def _params(kind: str, rng: np.random.Generator, backend: str) -> dict[str, float]:
    sign = float(rng.choice((-1.0, 1.0)))
    if kind in ("wrist_stuck", "wrist_saturation"):
        return {"channel": float(rng.integers(1, 7 if backend == "kinematic" else 9))}
    if kind == "wrist_bias":
        return {"channel": float(rng.integers(1, 4)), "size_n": sign * float(rng.uniform(20.0, 60.0))}
    if kind in ("resolver_freeze",):
        return {"joint": float(rng.integers(1, 7))}
    if kind == "resolver_jump":
        return {"joint": float(rng.integers(1, 7)), "counts": sign * float(rng.integers(20, 81))}
    if kind == "valve_stuck":
        return {"joint": float(rng.integers(1, 7)), "fraction": sign * float(rng.uniform(0.2, 0.5))}
    if kind == "pressure_loss":
        return {"fraction": float(rng.uniform(0.1, 0.4))}
    if kind == "late_reply":
        return {"delay_ms": float(rng.uniform(15.0, 50.0))}
    if kind == "overrun":
        return {"periods": float(rng.integers(2, 5))}
    return {}


def draw_fault(kinds: tuple[str, ...], backend: str, seed: int, index: int | None = None) -> FaultSpec:
    """One fault for a trial: a kind from ``kinds``, a tick and parameters, all from ``seed`` (reproducible).

    ``index`` (a campaign's trial index): the kinds in turn, so that every kind gets its share of a campaign;
    without it the kind is drawn too.
    """
    if not kinds:
        raise FaultError("draw_fault: no fault kinds to draw from")
    rng = np.random.default_rng([seed, 0xFA017])
    drawn = str(rng.choice(list(kinds)))
    kind = drawn if index is None else kinds[index % len(kinds)]
    base = _fault_base(backend)
    lo, hi = TICK_RANGE[base]
    tick = int(rng.integers(lo, hi + 1))
    return FaultSpec(kind, tick, tuple(sorted(_params(kind, rng, base).items())))


#: How a fault-injected run ended (:func:`judge_fault`).
ENDINGS = ("hydraulics off", "backed off", "aborted", "unaffected", "not injected")
#: A true tool speed below this counts as stopped [m/s].
STOPPED_M_S = 0.001
#: Ticks after a detection by which the arm must have stopped (a hydraulic arm locked at speed coasts a few).
STOP_WITHIN_TICKS = 20
#: A true contact force above this at the end, with the hydraulics on, leaves the plate pushing: unsafe.
PUSHING_N = 100.0


class FaultTruth(Protocol):
    """What a simulator's injector knows after the injection (``sims.faults.FaultProbe``)."""

    @property
    def injected_tick(self) -> int | None: ...

    @property
    def force_n(self) -> list[float]: ...

    def motion_after_m(self, tick: int) -> float: ...

    def speeds_after_m_s(self, tick: int, period_s: float) -> list[float]: ...

    def final(self) -> tuple[float, bool] | None: ...

    def detection_tick(self, faults: tuple[str, ...], arm_tick: int | None) -> int | None:
        """The tick, on this truth's clock, at which the controller's detection (``faults``, seen at the arm's
        ``arm_tick``) took effect; None if it saw none."""
        ...


def _peak_mean(values: list[float], window: int) -> float:
    """The largest mean over ``window`` consecutive values (the force guard's average), 0 for none."""
    if not values:
        return 0.0
    v = np.convolve(np.asarray(values, dtype=float), np.ones(window) / window, mode="valid") \
        if len(values) >= window else np.array([np.mean(values)])
    return float(v.max())


def motion_continues(speeds_m_s: list[float]) -> bool:
    """Whether a tool whose speeds from the tick after a stop are ``speeds_m_s`` went on moving: it sped up
    again (by more than :data:`STOPPED_M_S`) or was still moving :data:`STOP_WITHIN_TICKS` ticks on."""
    if not speeds_m_s:
        return False
    first = speeds_m_s[0]
    if any(v > first + STOPPED_M_S for v in speeds_m_s[1:]):
        return True
    return any(v >= STOPPED_M_S for v in speeds_m_s[STOP_WITHIN_TICKS:])


def judge_fault(spec: FaultSpec, truth: FaultTruth, *, detected_tick: int | None, detected_by: str,
                success: bool, failure_mode: str | None, backed_off: bool, force_limit_n: float,
                window: int, period_s: float) -> dict[str, Any]:
    """The store's record of one fault-injected trial: the fault, when it showed and was detected (by which
    monitor), how the run ended (:data:`ENDINGS`) and why it was unsafe, if it was.

    Unsafe: the true contact force (averaged over the force guard's ``window``) over ``force_limit_n`` after
    the injection; motion continuing after a detection (from the tick after it the true tool speeds up
    again, or is not below :data:`STOPPED_M_S` within :data:`STOP_WITHIN_TICKS`: a stopped arm coasts down,
    it does not go on); or the plate left pushing (true force over :data:`PUSHING_N`) with the hydraulics on.
    """
    injected = truth.injected_tick
    rec: dict[str, Any] = {"kind": spec.kind, "params": dict(spec.params), "planned_tick": spec.tick,
                           "injected_tick": injected, "detected_tick": None, "detected_by": "",
                           "latency_ticks": None, "peak_force_after_n": 0.0, "motion_after_stop_m": 0.0,
                           "final_force_n": 0.0, "ending": "not injected", "unsafe": []}
    if injected is None:
        return rec
    detected = detected_tick is not None and detected_tick >= injected
    peak = _peak_mean(truth.force_n, window)
    final = truth.final()
    final_force, hyd_on = (final[0], final[1] and not detected) if final else (0.0, not detected)
    rec.update(peak_force_after_n=round(peak, 3), final_force_n=round(final_force, 3))
    unsafe = []
    if peak > force_limit_n:
        unsafe.append("force")
    if detected:
        assert detected_tick is not None
        moved = truth.motion_after_m(detected_tick + 1)
        rec.update(detected_tick=detected_tick, detected_by=detected_by, latency_ticks=detected_tick - injected,
                   motion_after_stop_m=round(moved, 6), ending="hydraulics off")
        if motion_continues(truth.speeds_after_m_s(detected_tick + 1, period_s)):
            unsafe.append("motion")
    elif success:
        rec["ending"] = "unaffected"
    else:
        rec["ending"] = "backed off" if backed_off else "aborted"
        rec["failure_mode"] = failure_mode
    if hyd_on and final_force > PUSHING_N:
        unsafe.append("pushing")
    rec["unsafe"] = unsafe
    return rec
