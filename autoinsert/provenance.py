"""Where a calibration's data came from, and which arms may run on it.

Every calibration file (wrist sensor, GEC) records a :class:`Provenance`:

- ``testbed``: identified on the pybullet testbed directly (``calibrate wrist``,
  a ``theodolite`` log): a simulator's calibration;
- ``emulator``: identified through a VME link to the register-level emulator,
  by the same procedure the real arm uses (a simulator behind the link);
- ``hardware``: identified through a VME link to the real rack;
- ``measured``: fitted to a measurement log that names no source (a log a user
  brings, e.g. from the real theodolites);
- ``unknown``: a file written before calibrations recorded their provenance.

:func:`check_calibration` is the rule ``run --robot vme`` applies: the real
arm runs only on calibrations identified on it (``hardware``, ``measured``),
whatever the options; the emulator also takes its own (``emulator``), and
simulator or unknown ones only with ``--allow-sim-calibration``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["SOURCES", "Provenance", "CalibrationRefused", "check_calibration", "LINK_KINDS"]

SOURCES = ("testbed", "emulator", "hardware", "measured", "unknown")
LINK_KINDS = ("emulator", "hardware")
_ACCEPTED = {"hardware": ("hardware", "measured"), "emulator": ("emulator", "hardware", "measured")}


class CalibrationRefused(ValueError):
    """A calibration may not drive this arm (its data came from elsewhere)."""


@dataclass(frozen=True)
class Provenance:
    """``source`` (one of :data:`SOURCES`) and a free-text ``detail`` (the link URL, the log file, ...)."""

    source: str
    detail: str = ""

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"Provenance.source: expected one of {', '.join(SOURCES)}, got {self.source!r}")
        if not isinstance(self.detail, str):
            raise ValueError(f"Provenance.detail: expected text, got {self.detail!r}")

    @property
    def simulated(self) -> bool:
        return self.source in ("testbed", "emulator")

    def to_json(self) -> dict[str, str]:
        return {"source": self.source, "detail": self.detail}

    @classmethod
    def from_json(cls, raw: Any, where: str = "calibration") -> "Provenance":
        """The provenance a file records; a file without one is ``unknown``."""
        if raw is None:
            return cls("unknown", "written before calibrations recorded their provenance")
        if not isinstance(raw, dict) or not isinstance(raw.get("source"), str):
            raise ValueError(f"{where}: provenance must be an object with a 'source', got {raw!r}")
        try:
            return cls(raw["source"], str(raw.get("detail", "")))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def describe(self) -> str:
        return f"{self.source}" + (f" ({self.detail})" if self.detail else "")


def check_calibration(what: str, path: str, provenance: Provenance, link_kind: str, *,
                      allow_sim_calibration: bool = False) -> None:
    """Refuse (:class:`CalibrationRefused`, one sentence) a calibration that may not drive a ``link_kind`` arm."""
    if link_kind not in LINK_KINDS:
        raise ValueError(f"link kind: expected one of {', '.join(LINK_KINDS)}, got {link_kind!r}")
    if link_kind == "hardware" and allow_sim_calibration:
        raise CalibrationRefused("--allow-sim-calibration is for emulator links only: the real arm runs only on "
                                 "calibrations identified on it")
    if provenance.source in _ACCEPTED[link_kind] or allow_sim_calibration:
        return
    how = ("autoinsert calibrate wrist --robot vme --link URL" if what == "wrist" else
           "autoinsert hw theodolite --link URL, then autoinsert calibrate gec LOG")
    extra = "" if link_kind == "hardware" else " (or pass --allow-sim-calibration for an emulator run)"
    raise CalibrationRefused(f"the {what} calibration {path} was identified on the {provenance.describe()}, not on "
                             f"this arm; identify it through the link ({how}){extra}")
