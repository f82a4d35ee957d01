"""The typed records perception puts on the blackboard for the skills.

:class:`ContactEstimate` is what the skills read after every averaged wrist
reading: the verdict (``kind``), the contact point in the plate frame ``P``
(``autoinsert.fixture``), the face it lies on, the contact force, their
covariances, and every candidate that satisfied eq. 5-14/5-15 with its
likelihood. Units: metres, newtons, newton-metres, radians.

Kinds
-----
- ``no_contact``: neither the force nor the moment is above the noise floor.
- ``point``: one contact point explains the wrench; ``point_plate_m`` is the
  most likely candidate (``ambiguous`` says whether another one is close).
- ``multi``: no single point contact explains it (two-point, line or face
  contact); ``multi_cause`` says why, and ``flush`` names the plate feature
  and the mating surface when the wrench is that of a flush contact
  ("edge flush against the rail").
- ``ill_conditioned``: the input cannot give an answer (NaN wrench, ...);
  ``detail`` says what.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["CONTACT_KINDS", "MULTI_CAUSES", "ContactCandidate", "ContactEstimate"]

CONTACT_KINDS = ("no_contact", "point", "multi", "ill_conditioned")
MULTI_CAUSES = ("torque_residual", "couple", "no_admissible_point", "distributed")


def _vec3(owner: str, name: str, v: Any) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.{name}: expected 3 finite numbers, got {v!r}")
    return tuple(float(x) for x in a)  # type: ignore[return-value]


def _mat(owner: str, name: str, v: Any, n: int) -> tuple[tuple[float, ...], ...]:
    a = np.asarray(v, dtype=float)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}.{name}: expected a finite {n}x{n} matrix, got shape {a.shape}")
    if np.max(np.abs(a - a.T)) > 1e-9 * max(1.0, float(np.max(np.abs(a)))):
        raise ValueError(f"{owner}.{name}: not symmetric")
    return tuple(tuple(float(x) for x in row) for row in a)


@dataclass(frozen=True)
class ContactCandidate:
    """One solution of eq. 5-14/5-15: where the line of action enters the plate.

    - ``point_plate_m``: the point in P [m]; ``covariance_m2`` its 3x3 covariance.
    - ``face``: the plate face (``<box><sign><axis>``, e.g. ``tube_xpos-z``);
      ``surface`` the physical flat face it belongs to (coplanar faces that
      touch, joined with ``|``: ``plate+x|tube_xpos+x`` is the plate's +x side).
    - ``feature``: the plate feature the point is nearest to within its
      uncertainty (``face``, ``edge ...`` or ``vertex ...``).
    - ``likelihood``: normalized over the candidates (single-point hypothesis).
    - ``friction_excess_rad``: how far outside the friction cone of the plate
      feature the force points (0 inside).
    - ``mating``: the mating surface feature that best explains a point
      contact there (``None`` without environment geometry), ``mating_distance_m``
      its distance in the believed pose.
    """

    point_plate_m: tuple[float, float, float]
    face: str
    feature: str
    likelihood: float
    covariance_m2: tuple[tuple[float, ...], ...]
    friction_excess_rad: float = 0.0
    mating: str | None = None
    mating_distance_m: float | None = None
    surface: str = ""

    def __post_init__(self) -> None:
        if not self.surface:
            object.__setattr__(self, "surface", self.face)
        object.__setattr__(self, "point_plate_m", _vec3("ContactCandidate", "point_plate_m", self.point_plate_m))
        object.__setattr__(self, "covariance_m2", _mat("ContactCandidate", "covariance_m2", self.covariance_m2, 3))
        if not (isinstance(self.likelihood, (int, float)) and 0.0 <= self.likelihood <= 1.0 + 1e-9):
            raise ValueError(f"ContactCandidate.likelihood: expected a probability in [0, 1], got {self.likelihood!r}")
        if not self.face:
            raise ValueError("ContactCandidate.face: empty")
        if not (math.isfinite(self.friction_excess_rad) and self.friction_excess_rad >= 0):
            raise ValueError(f"ContactCandidate.friction_excess_rad: expected >= 0, got {self.friction_excess_rad!r}")

    def as_dict(self) -> dict[str, Any]:
        return {
            "point_plate_m": list(self.point_plate_m),
            "face": self.face,
            "surface": self.surface,
            "feature": self.feature,
            "likelihood": self.likelihood,
            "covariance_m2": [list(r) for r in self.covariance_m2],
            "friction_excess_rad": self.friction_excess_rad,
            "mating": self.mating,
            "mating_distance_m": self.mating_distance_m,
        }


@dataclass(frozen=True)
class ContactEstimate:
    """The contact verdict for one averaged wrist reading (see the module docstring for the kinds).

    ``force_n`` is the contact force on the plate in P axes (eq. 5-12: the
    measured force), ``moment_nm`` the contact moment about P's origin,
    ``wrench_covariance`` their 6x6 covariance. ``residual_torque_nm`` is the
    moment along the line of action (zero for one point contact without
    contact torque), ``residual_sigma`` the same in standard deviations.
    """

    kind: str
    detail: str
    force_n: tuple[float, float, float] | None = None
    moment_nm: tuple[float, float, float] | None = None
    wrench_covariance: tuple[tuple[float, ...], ...] | None = None
    point_plate_m: tuple[float, float, float] | None = None
    face: str | None = None
    surface: str | None = None
    covariance_m2: tuple[tuple[float, ...], ...] | None = None
    candidates: tuple[ContactCandidate, ...] = field(default_factory=tuple)
    residual_torque_nm: float | None = None
    residual_sigma: float | None = None
    multi_cause: str | None = None
    flush: tuple[str, str] | None = None
    n_readings: int = 0

    def __post_init__(self) -> None:
        if self.kind not in CONTACT_KINDS:
            raise ValueError(f"ContactEstimate.kind: expected one of {', '.join(CONTACT_KINDS)}, got {self.kind!r}")
        if self.force_n is not None:
            object.__setattr__(self, "force_n", _vec3("ContactEstimate", "force_n", self.force_n))
        if self.moment_nm is not None:
            object.__setattr__(self, "moment_nm", _vec3("ContactEstimate", "moment_nm", self.moment_nm))
        if self.wrench_covariance is not None:
            object.__setattr__(self, "wrench_covariance", _mat("ContactEstimate", "wrench_covariance", self.wrench_covariance, 6))
        if self.kind == "point":
            if self.point_plate_m is None or self.face is None or self.covariance_m2 is None:
                raise ValueError("ContactEstimate.point_plate_m: a 'point' estimate needs a point, a face and a covariance")
            if self.force_n is None:
                raise ValueError("ContactEstimate.force_n: a 'point' estimate needs the contact force")
        if self.kind in ("no_contact", "ill_conditioned") and self.point_plate_m is not None:
            raise ValueError(f"ContactEstimate.point_plate_m: a {self.kind!r} verdict carries no point, got {self.point_plate_m!r}")
        if self.point_plate_m is not None:
            object.__setattr__(self, "point_plate_m", _vec3("ContactEstimate", "point_plate_m", self.point_plate_m))
        if self.covariance_m2 is not None:
            object.__setattr__(self, "covariance_m2", _mat("ContactEstimate", "covariance_m2", self.covariance_m2, 3))
        if self.kind == "multi" and self.multi_cause not in MULTI_CAUSES:
            raise ValueError(f"ContactEstimate.multi_cause: expected one of {', '.join(MULTI_CAUSES)}, got {self.multi_cause!r}")
        if self.kind != "multi" and self.multi_cause is not None:
            raise ValueError(f"ContactEstimate.multi_cause: only a 'multi' verdict has one, got {self.multi_cause!r}")
        total = sum(c.likelihood for c in self.candidates)
        if self.candidates and not (abs(total - 1.0) < 1e-6 or total == 0.0):
            raise ValueError(f"ContactEstimate.candidates: likelihoods must sum to 1 (or all be 0), got {total!r}")

    @property
    def ambiguous(self) -> bool:
        """More than one candidate with a likelihood above 5 %."""
        return sum(1 for c in self.candidates if c.likelihood > 0.05) > 1

    @property
    def in_contact(self) -> bool:
        return self.kind in ("point", "multi")

    def as_dict(self) -> dict[str, Any]:
        def lists(m: Any) -> Any:
            return None if m is None else [list(r) for r in m]

        return {
            "kind": self.kind,
            "detail": self.detail,
            "force_n": None if self.force_n is None else list(self.force_n),
            "moment_nm": None if self.moment_nm is None else list(self.moment_nm),
            "wrench_covariance": lists(self.wrench_covariance),
            "point_plate_m": None if self.point_plate_m is None else list(self.point_plate_m),
            "face": self.face,
            "surface": self.surface,
            "covariance_m2": lists(self.covariance_m2),
            "candidates": [c.as_dict() for c in self.candidates],
            "residual_torque_nm": self.residual_torque_nm,
            "residual_sigma": self.residual_sigma,
            "multi_cause": self.multi_cause,
            "flush": None if self.flush is None else list(self.flush),
            "n_readings": self.n_readings,
        }
