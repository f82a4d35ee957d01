"""Active accommodation: an admittance on the wrist wrench over the position layer (thesis 5.3).

The Titan II under BSC is a position source: its joints hold their resolver
counts with integrating loops, so a set-point held a millimetre inside a
surface builds hundreds of newtons. To let contact align the plate, the
set-point itself must yield to the measured contact wrench. In each axis
``i`` of a compliance frame ``C`` (fixed to the tool, by default the plate's
lower-face centre, so rotations pivot about the plate and not the grip) the
set-point is displaced by an offset ``x_i`` that obeys a spring-damper::

    D_i dx_i/dt + K_i x_i = w_i - w_des_i

with ``w`` the measured contact wrench on the plate (what the surfaces push
it with, in ``C`` axes, moments about ``C``'s origin) low-pass filtered, and
``w_des`` the wrench the skill wants the surfaces to push back with. An axis
with ``D_i = inf`` is stiff (no offset): the arm goes exactly where it is
told. A soft axis with ``K_i = 0`` and a desired force regulates that force
(force-regulated motion: the set-point creeps in until the surface pushes
back with ``w_des_i``); with ``w_des_i = 0`` it is free (the surfaces move the
plate, as a passive compliant mounting would).

Why on the wrist wrench and not on BSC's joint-torque loop: the wrist sensor
sees the contact wrench on the plate directly and in the plate's own axes,
while the base sensor sees it only through six joint torques mixed with the
arm's gravity and inertia (and not at all for joint 6, whose torque the base
cannot resolve, see :mod:`autoinsert.robot.bsc`). BSC stays underneath as the
joint servo that removes the joints' stiction, which an admittance needs: it
can only move a set-point, and it is BSC's torque loop that makes the joint
follow a set-point moved by a fraction of a count.

Pure numpy functions; :class:`Compliance` is the validated configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from .model import ModelError

__all__ = ["Compliance", "AdmittanceState", "Admittance", "admittance_step", "offset_in_tool", "wrench_in_frame", "STIFF"]

STIFF = math.inf
_AXES = ("x", "y", "z", "roll", "pitch", "yaw")


def _six(name: str, v: tuple[float, ...], *, allow_inf: bool, positive: bool) -> None:
    if len(v) != 6:
        raise ModelError(f"Compliance.{name}: expected 6 values (x y z roll pitch yaw), got {v!r}")
    for i, x in enumerate(v):
        ok = isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x)
        ok = ok and (allow_inf or math.isfinite(x)) and (x > 0 if positive else x >= 0)
        if not ok:
            bound = "> 0" if positive else ">= 0"
            raise ModelError(f"Compliance.{name}[{i}] ({_AXES[i]}): expected a number {bound}"
                             f"{' (inf: stiff)' if allow_inf else ''}, got {x!r}")


@dataclass(frozen=True)
class Compliance:
    """How the position layer yields to contact, per axis of the compliance frame (units in the names).

    - ``damping``: ``D`` per axis, N s/m for x y z and Nm s/rad for roll pitch
      yaw; ``inf`` (:data:`STIFF`) makes the axis stiff.
    - ``stiffness``: ``K`` per axis, N/m and Nm/rad, pulling the offset back
      to zero (0: the offset stays where contact put it).
    - ``wrench_n``: the contact wrench the surfaces are to push the plate with
      [Fx Fy Fz Mx My Mz] (N, Nm) in the compliance axes (e.g. ``Fz = 50``: press
      down until the floor pushes up with 50 N).
    - ``frame_in_tool``: the compliance frame (4x4) in the tool frame; None is
      the plate's lower-face centre (axes parallel to the tool's).
    - ``max_offset_m``, ``max_offset_rad``: the offset is clamped there: the
      furthest contact may move the plate from where it is commanded.
    - ``filter_s``: time constant of the first-order filter on the wrench
      (the wrist sensor's noise is about 5 N per reading).
    - ``hold_below``, ``hold_above``: a band per axis (N, Nm) about the wanted
      wrench (0 and 0: the plain admittance). Once the wrench reaches the
      wanted value the offset holds still until the error ``w - w_des`` leaves
      the band (below ``-hold_below`` or above ``+hold_above``); it then moves
      again until the wrench is back at the wanted value.
    - ``max_rate``: the offset's speed limit per axis (m/s, rad/s; inf: none).

    The band and the speed limit are for the hydraulic arm: its joints stick
    (30 % stiction) and break away a count at a time, so a set-point that
    keeps moving by fractions of a count winds the joint loops up until a joint
    slips and the push jumps. Creeping slowly until the push is in its band
    and then holding the set-point still (the joint loops hold inside a count)
    keeps the push where the slip left it (``benchmarks/compliance.py``).
    """

    damping: tuple[float, ...] = (STIFF,) * 6
    stiffness: tuple[float, ...] = (0.0,) * 6
    wrench_n: tuple[float, ...] = (0.0,) * 6
    frame_in_tool: np.ndarray | None = field(default=None, compare=False)
    max_offset_m: float = 0.010
    max_offset_rad: float = 0.02
    filter_s: float = 0.03
    hold_below: tuple[float, ...] = (0.0,) * 6
    hold_above: tuple[float, ...] = (0.0,) * 6
    max_rate: tuple[float, ...] = (STIFF,) * 6

    def __post_init__(self) -> None:
        _six("damping", tuple(self.damping), allow_inf=True, positive=True)
        _six("stiffness", tuple(self.stiffness), allow_inf=False, positive=False)
        _six("hold_below", tuple(self.hold_below), allow_inf=False, positive=False)
        _six("hold_above", tuple(self.hold_above), allow_inf=False, positive=False)
        _six("max_rate", tuple(self.max_rate), allow_inf=True, positive=True)
        if len(self.wrench_n) != 6 or not all(math.isfinite(float(w)) for w in self.wrench_n):
            raise ModelError(f"Compliance.wrench_n: expected 6 finite values [N, Nm], got {self.wrench_n!r}")
        for name in ("max_offset_m", "max_offset_rad", "filter_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ModelError(f"Compliance.{name}: expected a finite number >= 0, got {v!r}")
        if self.frame_in_tool is not None:
            T = np.asarray(self.frame_in_tool, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ModelError(f"Compliance.frame_in_tool: expected a finite 4x4 pose, got shape {T.shape}")

    @property
    def banded(self) -> bool:
        """Whether some axis holds in a band (:attr:`hold_below`, :attr:`hold_above`)."""
        return any(v > 0 for v in (*self.hold_below, *self.hold_above))

    @property
    def soft(self) -> np.ndarray:
        """Which axes yield (a boolean mask of six)."""
        return np.isfinite(np.asarray(self.damping, dtype=float))


@dataclass
class AdmittanceState:
    """The admittance's memory: the offset (6, m and rad, compliance axes) and the filtered wrench."""

    offset: np.ndarray = field(default_factory=lambda: np.zeros(6))
    wrench: np.ndarray | None = None
    holding: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=bool))  # axes holding in their band
    error: np.ndarray | None = None  # the last error w_f - w_des


def admittance_step(state: AdmittanceState, wrench_C: np.ndarray, c: Compliance, dt_s: float) -> AdmittanceState:
    """Advance the offset one period ``dt_s`` under the measured contact wrench ``wrench_C`` (compliance axes).

    Explicit Euler on ``D dx/dt = e - K x`` per soft axis, ``e`` the filtered
    wrench's error ``w_f - w_des``, the rate clamped at ``max_rate``; an axis
    with a hold band holds (zero rate) from the tick its error reaches or
    crosses zero until the error leaves the band. Stiff axes keep a zero offset.
    The translation and the rotation parts are clamped at ``max_offset_m`` and
    ``max_offset_rad``.
    """
    w = np.asarray(wrench_C, dtype=float)
    if state.wrench is None:
        wf = w.copy()
    else:
        a = 1.0 if c.filter_s <= 0 else 1.0 - math.exp(-dt_s / c.filter_s)
        wf = state.wrench + a * (w - state.wrench)
    D = np.asarray(c.damping, dtype=float)
    K = np.asarray(c.stiffness, dtype=float)
    soft = np.isfinite(D)
    x = np.where(soft, state.offset, 0.0)
    e = wf - np.asarray(c.wrench_n, dtype=float)
    lo, hi = np.asarray(c.hold_below, dtype=float), np.asarray(c.hold_above, dtype=float)
    banded = (lo > 0) | (hi > 0)
    reached = np.zeros(6, dtype=bool) if state.error is None else e * state.error <= 0
    holding = banded & (e >= -lo) & (e <= hi) & (state.holding | reached)
    rate = np.zeros(6)
    rate[soft] = (e - K * x)[soft] / D[soft]
    lim = np.asarray(c.max_rate, dtype=float)
    rate = np.where(holding, 0.0, np.minimum(np.maximum(rate, -lim), lim))
    x = x + rate * dt_s
    x[:3] = _clamp_norm(x[:3], c.max_offset_m)
    x[3:] = _clamp_norm(x[3:], c.max_offset_rad)
    return AdmittanceState(np.where(soft, x, 0.0), wf, holding, e)


def _clamp_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= limit else v * (limit / n)


def offset_in_tool(offset: np.ndarray, frame_in_tool: np.ndarray) -> np.ndarray:
    """The tool-frame displacement (4x4) that moves the compliance frame by ``offset`` (its own axes).

    ``offset`` = [dx dy dz] (m) and a rotation vector (rad) of the compliance
    frame ``C``; the tool is displaced rigidly with it: ``C^-1 . exp(offset) . C``
    right-multiplied onto the tool pose.
    """
    d = np.eye(4)
    d[:3, :3] = pin.exp3(np.asarray(offset[3:], dtype=float))
    d[:3, 3] = offset[:3]
    C = np.asarray(frame_in_tool, dtype=float)
    return C @ d @ np.linalg.inv(C)


def wrench_in_frame(wrench_tool: np.ndarray, frame_in_tool: np.ndarray) -> np.ndarray:
    """A wrench [F; M] in tool axes about the tool origin, re-expressed in the axes of ``frame_in_tool``, about
    its origin."""
    C = np.asarray(frame_in_tool, dtype=float)
    R, p = C[:3, :3], C[:3, 3]
    F, M = wrench_tool[:3], wrench_tool[3:]
    M_at_p = M - np.cross(p, F)
    return np.concatenate([R.T @ F, R.T @ M_at_p])


class Admittance:
    """The admittance of one arm: the active :class:`Compliance` (or None, stiff) and its state.

    ``default_frame_in_tool`` (4x4) is the compliance frame used when the
    compliance names none: the plate's lower-face centre for the plate.
    :meth:`step` takes the contact wrench in tool axes about the tool origin
    and returns the set-point's displacement in the tool frame.
    """

    def __init__(self, default_frame_in_tool: np.ndarray) -> None:
        self.default_frame = np.asarray(default_frame_in_tool, dtype=float)
        self.compliance: Compliance | None = None
        self.state = AdmittanceState()
        self._frame = self.default_frame
        self.switched = False  # an axis began or ended holding in its band on the last step

    def set(self, compliance: Compliance | None) -> None:
        """Switch to ``compliance`` with a zero offset (the caller absorbed the old one)."""
        self.compliance = compliance
        self.state = AdmittanceState()
        if compliance is not None and compliance.frame_in_tool is not None:
            self._frame = np.asarray(compliance.frame_in_tool, dtype=float)
        else:
            self._frame = self.default_frame

    def step(self, wrench_tool: np.ndarray, dt_s: float) -> np.ndarray:
        """One period: the new displacement of the set-point (4x4, tool frame)."""
        if self.compliance is None:
            return np.eye(4)
        before = self.state.holding
        self.state = admittance_step(self.state, wrench_in_frame(wrench_tool, self._frame), self.compliance, dt_s)
        self.switched = bool(np.any(before != self.state.holding))
        return offset_in_tool(self.state.offset, self._frame)

    def rebase(self) -> None:
        """Zero the offset, keeping the filter and the hold state: the caller moved the set-point to where the
        arm is (the offset is in it now)."""
        self.state = replace(self.state, offset=np.zeros(6))

