"""What one trial is and what it returns, and how a campaign's trials are described.

- :class:`TrialSpec` and :class:`TrialResult`: the contract between the
  campaign machinery and the trial function (``autoinsert.runner:run_trial``).
  Both are frozen and picklable, so they travel to worker processes and Dask
  workers unchanged.
- :func:`parse_misalign`: the ``--misalign`` bounds, e.g.
  ``"x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg"``.
- :class:`Misalignment`: those bounds with a distribution (uniform within
  ``+-bound`` or normal with ``bound`` as one standard deviation) that draws a
  trial's initial misalignment from a generator.
- :func:`parse_clearances`, :func:`parse_sweep`, :func:`canonical_json`: the
  sweep axes of a campaign (several clearances, tree parameter values).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import backends

__all__ = [
    "AXES",
    "DISTRIBUTIONS",
    "FAILURE_MODES",
    "Misalignment",
    "SIMS",
    "TrialResult",
    "TrialSpec",
    "canonical_json",
    "parse_clearances",
    "parse_misalign",
    "parse_sweep",
]

#: Misalignment axes in the order of :attr:`TrialSpec.misalign`.
AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
_LINEAR = {"x", "y", "z"}
_LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6}
_ANGLE_UNITS = {"rad": 1.0, "mrad": 1e-3, "deg": math.pi / 180.0}

#: Simulator backends a trial can run on.
SIMS: tuple[str, ...] = backends.sim_names()  # the simulated backends and their variants (autoinsert.backends)
#: Failure modes a failed trial reports (``TrialResult.failure_mode``).
FAILURE_MODES: tuple[str, ...] = ("jammed", "wedged", "hung", "force_limit", "timeout", "lost_contact", "fault",
                                  "unreachable")
#: How a trial's misalignment is drawn from the bounds.
DISTRIBUTIONS: tuple[str, ...] = ("uniform", "normal")

_TREE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")


def _finite_number(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{owner}.{name}: expected a finite number, got {value!r}")
    return float(value)


def canonical_json(value: Any) -> str:
    """The one JSON text of ``value``: sorted keys, no spaces (hashes and equality rely on it)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class TrialSpec:
    """One insertion trial: which tree, which simulator, which receptacle, which initial error, which seed."""

    tree: str  # tree name, e.g. "exploratory"
    sim: str  # "kinematic" or "pybullet"
    clearance_m: float
    misalign: tuple[float, float, float, float, float, float]  # dx dy dz [m], droll dpitch dyaw [rad]
    seed: int  # the trial's own seed (spawned from the campaign seed)
    config_json: str = "{}"  # tree parameters (validated by the tree registry), canonical JSON
    fault_json: str = ""  # the fault to inject (autoinsert.faults.FaultSpec as JSON), "" for none

    def __post_init__(self) -> None:
        if not isinstance(self.tree, str) or not (_TREE_NAME.match(self.tree) or self.tree.endswith(".xml")):
            raise ValueError(f"TrialSpec.tree: expected a tree name (letters, digits, _ . -) or a .xml tree file, "
                             f"got {self.tree!r}")
        if self.sim not in SIMS:
            raise ValueError(f"TrialSpec.sim: expected one of {', '.join(SIMS)}, got {self.sim!r}")
        c = _finite_number("TrialSpec", "clearance_m", self.clearance_m)
        if not (0.0 <= c <= 0.05):
            raise ValueError(f"TrialSpec.clearance_m: expected 0 to 0.05 m, got {self.clearance_m!r}")
        if not isinstance(self.misalign, tuple) or len(self.misalign) != 6:
            raise ValueError(f"TrialSpec.misalign: expected a tuple of 6 numbers (dx dy dz droll dpitch dyaw), "
                             f"got {self.misalign!r}")
        for axis, v in zip(AXES, self.misalign):
            _finite_number("TrialSpec", f"misalign[{axis}]", v)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not (0 <= self.seed < 2**63):
            raise ValueError(f"TrialSpec.seed: expected an integer in [0, 2**63), got {self.seed!r}")
        try:
            cfg = json.loads(self.config_json)
        except (TypeError, ValueError):
            raise ValueError(f"TrialSpec.config_json: expected a JSON object, got {self.config_json!r}") from None
        if not isinstance(cfg, dict) or canonical_json(cfg) != self.config_json:
            raise ValueError(f"TrialSpec.config_json: expected a canonical JSON object (sorted keys, no spaces), "
                             f"got {self.config_json!r}")
        if self.fault_json:
            from ..faults import FaultSpec

            try:
                FaultSpec.from_json(self.fault_json)
            except (TypeError, ValueError, KeyError, AttributeError) as exc:
                raise ValueError(f"TrialSpec.fault_json: expected a fault (autoinsert.faults.FaultSpec), got "
                                 f"{self.fault_json[:80]!r}: {exc}") from None

    @property
    def config(self) -> dict[str, Any]:
        """The tree parameters as a dict."""
        return json.loads(self.config_json)


@dataclass(frozen=True)
class TrialResult:
    """What a trial reports; ``failure_mode`` is ``None`` exactly when ``success``."""

    success: bool
    failure_mode: str | None  # None or one of: jammed, wedged, hung, force_limit, timeout, lost_contact, fault
    sim_time_s: float
    wall_time_s: float
    peak_force_n: float
    force_limit_n: float
    ticks: int
    path_length_m: float
    fault_json: str | None = None  # an injected fault's record (autoinsert.faults.judge_fault), JSON

    def __post_init__(self) -> None:
        if not isinstance(self.success, (bool, np.bool_)):
            raise ValueError(f"TrialResult.success: expected a bool, got {self.success!r}")
        if self.success and self.failure_mode is not None:
            raise ValueError(f"TrialResult.failure_mode: a successful trial has no failure mode, "
                             f"got {self.failure_mode!r}")
        if not self.success and self.failure_mode not in FAILURE_MODES:
            raise ValueError(f"TrialResult.failure_mode: a failed trial names one of {', '.join(FAILURE_MODES)}, "
                             f"got {self.failure_mode!r}")
        for name in ("sim_time_s", "wall_time_s", "peak_force_n", "force_limit_n", "path_length_m"):
            if _finite_number("TrialResult", name, getattr(self, name)) < 0.0:
                raise ValueError(f"TrialResult.{name}: expected a non-negative number, got {getattr(self, name)!r}")
        if isinstance(self.ticks, bool) or not isinstance(self.ticks, (int, np.integer)) or self.ticks < 0:
            raise ValueError(f"TrialResult.ticks: expected a non-negative integer, got {self.ticks!r}")

    def outcome(self) -> tuple[bool, str | None, float, float, int, float]:
        """Everything but the wall time: what a rerun with the same spec must reproduce exactly."""
        return (bool(self.success), self.failure_mode, float(self.sim_time_s), float(self.peak_force_n),
                int(self.ticks), float(self.path_length_m))


_TOKEN = re.compile(r"^\s*([A-Za-z]+)\s*=\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*([A-Za-z]*)\s*$")


def parse_misalign(text: str) -> tuple[float, float, float, float, float, float]:
    """Bounds ``(x, y, z [m], roll, pitch, yaw [rad])`` from ``"x=10mm,y=10mm,...,yaw=2deg"``.

    Axes left out are 0. Lengths take m, cm, mm or um; angles rad, mrad or deg;
    the unit is required. Bounds are magnitudes (>= 0). A bad token raises
    ``ValueError`` naming it.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError("--misalign: expected comma-separated axis=value pairs such as "
                         "'x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg', got an empty spec")
    values: dict[str, float] = {}
    for raw in text.split(","):
        token = raw.strip()
        if not token:
            raise ValueError(f"--misalign: empty entry in {text!r} (two commas or a trailing comma)")
        m = _TOKEN.match(token)
        if not m:
            raise ValueError(f"--misalign: cannot read {token!r}; expected axis=value+unit, e.g. 'x=10mm' or 'yaw=2deg'")
        axis, number, unit = m.group(1).lower(), float(m.group(2)), m.group(3).lower()
        if axis not in AXES:
            raise ValueError(f"--misalign: unknown axis {m.group(1)!r} in {token!r}; axes are {', '.join(AXES)}")
        if axis in values:
            raise ValueError(f"--misalign: axis {axis!r} given twice ({token!r})")
        units = _LENGTH_UNITS if axis in _LINEAR else _ANGLE_UNITS
        kind = "length" if axis in _LINEAR else "angle"
        if not unit:
            raise ValueError(f"--misalign: {token!r} has no unit; {axis} is a {kind} in {', '.join(units)}")
        if unit not in units:
            raise ValueError(f"--misalign: unit {m.group(3)!r} in {token!r} is not a {kind} unit "
                             f"({', '.join(units)})")
        if not math.isfinite(number) or number < 0:
            raise ValueError(f"--misalign: {token!r} must be a non-negative bound")
        values[axis] = number * units[unit]
    return tuple(values.get(a, 0.0) for a in AXES)  # type: ignore[return-value]


@dataclass(frozen=True)
class Misalignment:
    """Per-axis bounds and the distribution a trial's initial misalignment is drawn from.

    ``uniform``: each axis uniform in ``[-bound, +bound]``. ``normal``: each
    axis normal with mean 0 and standard deviation ``bound`` (not truncated).
    """

    bounds: tuple[float, float, float, float, float, float]
    distribution: str = "uniform"

    def __post_init__(self) -> None:
        if not isinstance(self.bounds, tuple) or len(self.bounds) != 6:
            raise ValueError(f"Misalignment.bounds: expected 6 numbers (x y z [m] roll pitch yaw [rad]), "
                             f"got {self.bounds!r}")
        for axis, v in zip(AXES, self.bounds):
            if _finite_number("Misalignment", f"bounds[{axis}]", v) < 0:
                raise ValueError(f"Misalignment.bounds[{axis}]: expected a non-negative bound, got {v!r}")
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"Misalignment.distribution: expected one of {', '.join(DISTRIBUTIONS)}, "
                             f"got {self.distribution!r}")

    @classmethod
    def parse(cls, text: str, distribution: str = "uniform") -> Misalignment:
        """From a ``--misalign`` spec and a distribution name."""
        return cls(parse_misalign(text), distribution)

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float, float, float, float]:
        """One misalignment (6 draws from ``rng``, always 6, so streams stay aligned)."""
        b = np.asarray(self.bounds, dtype=float)
        if self.distribution == "uniform":
            u = rng.uniform(-1.0, 1.0, size=6)
        else:
            u = rng.standard_normal(6)
        return tuple(float(v) for v in u * b)  # type: ignore[return-value]

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form (bounds in SI units)."""
        return {"bounds": dict(zip(AXES, self.bounds)), "distribution": self.distribution}


def parse_clearances(text: str) -> tuple[float, ...]:
    """Clearances [m] from a comma list in millimetres (``"0.5,1,2"``); each 0 to 50 mm, no repeats."""
    out: list[float] = []
    for raw in str(text).split(","):
        tok = raw.strip()
        try:
            mm = float(tok)
        except ValueError:
            raise ValueError(f"--clearance-mm: {tok!r} is not a number (expected e.g. '1' or '0.5,1,2')") from None
        if not math.isfinite(mm) or not (0.0 <= mm <= 50.0):
            raise ValueError(f"--clearance-mm must be between 0 and 50 mm, got {tok}")
        m = mm / 1000.0
        if m in out:
            raise ValueError(f"--clearance-mm: {tok} mm is given twice")
        out.append(m)
    return tuple(out)


def _json_scalar(text: str) -> Any:
    try:
        v = json.loads(text)
    except (ValueError, RecursionError):  # not JSON (or nested too deeply to read): the text itself
        return text
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError(f"--sweep: {text!r} is not a finite value")
    return v


def parse_sweep(text: str) -> tuple[str, tuple[Any, ...]]:
    """A tree-parameter sweep ``"KEY=V1,V2,..."``; values are JSON scalars, else strings."""
    key, sep, rest = str(text).partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise ValueError(f"--sweep: expected KEY=V1,V2,... (e.g. 'force_tol_n=5,10,20'), got {text!r}")
    vals = tuple(_json_scalar(v.strip()) for v in rest.split(","))
    if any(v == "" for v in vals):
        raise ValueError(f"--sweep: empty value in {text!r}")
    if len(set(map(canonical_json, vals))) != len(vals):
        raise ValueError(f"--sweep: a value repeats in {text!r}")
    return key, vals
