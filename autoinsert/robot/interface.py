"""The joint-level robot interface, in the style of ros2_control's ``SystemInterface``.

Everything above this seam (position layer, perception, skills, trees) talks to
a :class:`RobotInterface`; the pybullet testbed and the VME hardware link both
implement it, and nothing above knows which one it has.

One control tick
----------------
``read()`` waits for the next 10 ms tick and returns its :class:`RobotState`:
on hardware the real-time loop's deadline, in simulation the physics advanced
by one period with the last written command (simulated time, never the wall
clock). ``write()`` latches the servovalve command for the coming tick; it is
accepted only while ``active``, and the valves are held at zero otherwise.

Lifecycle
---------
``unconfigured --configure--> inactive --activate--> active --deactivate--> inactive``;
``shutdown`` from any state ends in ``finalized``; a fault moves to ``error``
(valves zeroed, hydraulics off) from which ``configure`` may recover.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "ArmFault",
    "BRIDGE_NAMES",
    "DAC_LIMIT_V",
    "Lifecycle",
    "LifecycleError",
    "LifecycleMachine",
    "RobotInterface",
    "RobotState",
    "ValveCommand",
]

DAC_LIMIT_V = 10.0
BRIDGE_NAMES = ("Ah", "Av", "Bh", "Bv", "Ch", "Cv", "Dh", "Dv")


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FINALIZED = "finalized"
    ERROR = "error"


class ArmFault(RuntimeError):
    """The arm reported a hardware fault during a procedure (calibration, measurement); the procedure stopped."""


class LifecycleError(RuntimeError):
    """A lifecycle transition or call is not allowed in the current state."""


@dataclass(frozen=True)
class ValveCommand:
    """Servovalve DAC voltages [V], one per joint, within +-10 V."""

    dac_v: tuple[float, float, float, float, float, float]

    def __post_init__(self) -> None:
        if len(self.dac_v) != 6:
            raise ValueError(f"ValveCommand.dac_v: expected 6 voltages, got {len(self.dac_v)}")
        for i, v in enumerate(self.dac_v):
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"ValveCommand.dac_v[{i}] (joint {i + 1}): not a finite number ({v!r})")
            if abs(v) > DAC_LIMIT_V + 1e-9:
                raise ValueError(f"ValveCommand.dac_v[{i}] (joint {i + 1}): {v!r} V is outside +-{DAC_LIMIT_V:g} V")

    @classmethod
    def zero(cls) -> "ValveCommand":
        return cls((0.0,) * 6)

    @classmethod
    def clipped(cls, volts: np.ndarray | list[float]) -> "ValveCommand":
        """A command from any finite voltages, saturated at the DAC range (NaN still refused)."""
        v = np.asarray(volts, dtype=float)
        if v.shape != (6,):
            raise ValueError(f"ValveCommand: expected 6 voltages, got shape {v.shape}")
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(f"ValveCommand: joint {int(bad[0]) + 1} voltage is not a finite number ({v[bad[0]]!r})")
        return cls(tuple(np.clip(v, -DAC_LIMIT_V, DAC_LIMIT_V).tolist()))  # type: ignore[arg-type]


@dataclass(frozen=True)
class RobotState:
    """What the sensors give at one tick, and nothing more.

    - ``q_rad``: resolver joint angles (12-bit quantized).
    - ``base_wrench``: AMTI base sensor [Fx Fy Fz Mx My Mz] (N, Nm), the wrench the
      arm exerts on its base, base axes, moments about the base origin.
    - ``wrist_bridges_v``: the eight JR3 strain-gauge bridge signals, ordered as
      :data:`BRIDGE_NAMES`, uncalibrated.
    """

    t_s: float
    tick: int
    q_rad: np.ndarray
    base_wrench: np.ndarray
    wrist_bridges_v: np.ndarray
    hydraulics_on: bool
    faults: tuple[str, ...] = field(default_factory=tuple)


@runtime_checkable
class RobotInterface(Protocol):
    """The seam between the controller and a robot (simulated or real)."""

    @property
    def lifecycle(self) -> Lifecycle: ...

    @property
    def period_s(self) -> float: ...

    def configure(self) -> None: ...

    def activate(self) -> None: ...

    def deactivate(self) -> None: ...

    def shutdown(self) -> None: ...

    def error(self, reason: str) -> None: ...

    def read(self) -> RobotState: ...

    def write(self, command: ValveCommand) -> None: ...

    def set_hydraulics(self, on: bool) -> None: ...


_ALLOWED = {
    "configure": {Lifecycle.UNCONFIGURED, Lifecycle.ERROR},
    "activate": {Lifecycle.INACTIVE},
    "deactivate": {Lifecycle.ACTIVE},
}
_TARGET = {"configure": Lifecycle.INACTIVE, "activate": Lifecycle.ACTIVE, "deactivate": Lifecycle.INACTIVE}


class LifecycleMachine:
    """The lifecycle bookkeeping shared by every backend; backends add ``_on_<transition>`` hooks."""

    def __init__(self) -> None:
        self._lifecycle = Lifecycle.UNCONFIGURED
        self.error_reason: str | None = None

    @property
    def lifecycle(self) -> Lifecycle:
        return self._lifecycle

    def _transition(self, name: str) -> None:
        if self._lifecycle not in _ALLOWED[name]:
            allowed = ", ".join(sorted(s.value for s in _ALLOWED[name]))
            raise LifecycleError(f"cannot {name} from state {self._lifecycle.value!r} (allowed from: {allowed})")
        getattr(self, f"_on_{name}")()
        self._lifecycle = _TARGET[name]
        if name == "configure":
            self.error_reason = None

    def configure(self) -> None:
        self._transition("configure")

    def activate(self) -> None:
        self._transition("activate")

    def deactivate(self) -> None:
        self._transition("deactivate")

    def shutdown(self) -> None:
        if self._lifecycle is not Lifecycle.FINALIZED:
            self._on_shutdown()
            self._lifecycle = Lifecycle.FINALIZED

    def error(self, reason: str) -> None:
        """Enter the error state: valves to zero and hydraulics off, with ``reason`` kept."""
        self._on_error(reason)
        self.error_reason = reason
        self._lifecycle = Lifecycle.ERROR

    def _require(self, *states: Lifecycle, what: str) -> None:
        if self._lifecycle not in states:
            raise LifecycleError(f"{what} needs state {' or '.join(s.value for s in states)}, not {self._lifecycle.value!r}")

    # hooks -----------------------------------------------------------------
    def _on_configure(self) -> None: ...

    def _on_activate(self) -> None: ...

    def _on_deactivate(self) -> None: ...

    def _on_shutdown(self) -> None: ...

    def _on_error(self, reason: str) -> None: ...
