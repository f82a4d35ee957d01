"""Model overlays: named effects added on top of the nominal model (YAML).

An overlay is what the discrepancy workflow learns: a list of effects in the
vocabulary of ``docs/measurement_logs.md`` (section 3), each ``{id, where,
value}`` in SI units, plus ``payload`` for the payload effects::

    format: autoinsert-model-overlay
    version: 1
    nominal_model: schilling_titan2
    effects:
      - {id: joint_offset, where: 3, value: 0.0061}
      - {id: tool_offset, where: x, value: 0.004}
      - {id: payload_mass, where: "–", payload: plate, value: 1.2}

Effects of the same ``id``/``where``/``payload`` add up. Three consumers load
an overlay:

- the robot model: :func:`apply_to_model` builds the effects that live in the
  model's geometry and payloads (``link_length``, ``base_tilt``,
  ``tool_offset``, ``payload_mass``, ``payload_com``) into a
  :class:`~autoinsert.robot.model.NominalModel`; the effects that live in the
  sensors (``joint_offset``, ``joint_compliance``, ``sensor_bias``,
  ``sensor_rotation``) come from :func:`reading_corrections` and are applied to
  readings (:meth:`ReadingCorrections.true_angles`, :meth:`ReadingCorrections.sensor_wrench`);
- the pybullet testbed: :func:`overlay_payload_body` gives the true payload
  body and :func:`wrist_sensor_errors` the wrist sensor's bias and rotation;
  ``sims.overlay`` turns the arm effects into the testbed's ``ArmErrors`` and
  puts all of it into a ``TestbedConfig``;
- the discrepancy workflow, which predicts every logged measurement with
  ``nominal + overlay`` and looks for what is still missing.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import yaml

from ..robot.model import FrameSpec, NominalModel, PayloadSpec, parse_yaml

__all__ = [
    "OverlayError",
    "EffectSpec",
    "EFFECTS",
    "Effect",
    "Overlay",
    "NO_WHERE",
    "AXES",
    "CHANNELS",
    "load_overlay",
    "save_overlay",
    "apply_to_model",
    "reading_corrections",
    "ReadingCorrections",
    "overlay_payload_body",
    "effect_totals",
    "wrist_sensor_errors",
    "rotation_from_vector",
]

OVERLAY_FORMAT = "autoinsert-model-overlay"
OVERLAY_VERSION = 1
NO_WHERE = "–"  # the spec's "where" of payload_mass (U+2013)
AXES = ("x", "y", "z")
CHANNELS = ("fx", "fy", "fz", "tx", "ty", "tz")
PITCH_GROUP = "2+3+4"


class OverlayError(ValueError):
    """An overlay file or effect is malformed; the message names the entry and the value."""


@dataclass(frozen=True)
class EffectSpec:
    """One effect id: where it may sit, its unit, whether it is in the spec's vocabulary."""

    id: str
    wheres: tuple[Any, ...]
    unit: str
    meaning: str
    vocabulary: bool = True
    payload: bool = False  # carries a payload name


EFFECTS: dict[str, EffectSpec] = {
    e.id: e
    for e in (
        EffectSpec("joint_offset", (1, 2, 3, 4, 5, 6), "rad", "true angle = reading + value"),
        EffectSpec("link_length", (2, 3, 4, 5, 6), "m", "the x component of the joint's origin is longer by value"),
        EffectSpec("joint_compliance", (2, 3, 4), "rad/Nm",
                   "true angle = reading - value * nominal gravity holding torque of the joint"),
        EffectSpec("base_tilt", ("x", "y"), "rad", "the whole arm is rotated about that base axis by value"),
        EffectSpec("tool_offset", AXES, "m", "the tool point sits value further along that tool axis"),
        EffectSpec("sensor_bias", CHANNELS, "N or Nm", "constant offset on that wrench channel"),
        EffectSpec("payload_mass", (NO_WHERE,), "kg", "the payload's mass is larger by value", payload=True),
        EffectSpec("payload_com", AXES, "m", "the payload's CoM sits value further along that tool axis", payload=True),
        EffectSpec("sensor_rotation", AXES, "rad", "the wrist sensor is rotated about its own axis by value"),
        # Beyond the vocabulary: what a wrench log sees of the three parallel pitch joints.
        EffectSpec("joint_offset_sum", (PITCH_GROUP,), "rad",
                   "the zero offsets of the parallel pitch joints 2, 3 and 4 add up to value "
                   "(a wrench log sees only the sum; the model puts it on joint 4)", vocabulary=False),
    )
}

_CHANNEL_UNIT = {"fx": "N", "fy": "N", "fz": "N", "tx": "Nm", "ty": "Nm", "tz": "Nm"}

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 60, 60, 60


def _shown(v: Any, limit: int = 80) -> str:
    """``repr(v)`` cut short for an error message (a long string, a deep or long list, a huge integer)."""
    try:
        text = _REPR.repr(v)
    except (ValueError, RecursionError):  # an integer of more than 4300 digits has no repr
        text = f"a {type(v).__name__} too large to print"
    return text if len(text) <= limit else text[:limit] + "..."


def _norm_where(eid: str, where: Any, ctx: str) -> Any:
    spec = EFFECTS[eid]
    if eid == "payload_mass":
        if where in (None, "", "-", NO_WHERE, "–", "—"):
            return NO_WHERE
    if eid == "joint_offset_sum" and isinstance(where, str) and where.replace(" ", "") in (PITCH_GROUP, "2,3,4"):
        return PITCH_GROUP
    if isinstance(where, bool):
        raise OverlayError(f"{ctx}: where must be one of {_wheres_text(spec)}, got {_shown(where)}")
    if isinstance(spec.wheres[0], int):
        try:
            w = int(where)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an infinite float
            raise OverlayError(f"{ctx}: where must be a joint number in {_wheres_text(spec)}, got "
                               f"{_shown(where)}") from None
        if w != where and str(w) != str(where).strip():
            raise OverlayError(f"{ctx}: where must be a joint number in {_wheres_text(spec)}, got {_shown(where)}")
        where = w
    elif isinstance(where, str):
        where = where.strip().lower()
    if where not in spec.wheres:
        raise OverlayError(f"{ctx}: where must be one of {_wheres_text(spec)} for {eid}, got {_shown(where)}")
    return where


def _wheres_text(spec: EffectSpec) -> str:
    return ", ".join(str(w) for w in spec.wheres)


@dataclass(frozen=True)
class Effect:
    """One named effect: ``id``, ``where``, ``value`` [SI], optional ``payload`` and ``stderr``."""

    id: str
    where: Any
    value: float
    payload: str | None = None
    stderr: float | None = None

    def __post_init__(self) -> None:
        if self.id not in EFFECTS:
            raise OverlayError(f"unknown effect id {_shown(self.id)}; known: {', '.join(EFFECTS)}")
        object.__setattr__(self, "where", _norm_where(self.id, self.where, f"effect {self.id}"))
        try:  # (an integer too large for a float is not finite either)
            value = float(self.value) if isinstance(self.value, (int, float)) and not isinstance(self.value, bool) \
                else math.nan
        except OverflowError:
            value = math.inf
        if not math.isfinite(value):
            raise OverlayError(f"effect {self.id} {self.where}: value must be a finite number, got "
                               f"{_shown(self.value)}")
        object.__setattr__(self, "value", value)
        if self.payload is not None and not EFFECTS[self.id].payload:
            raise OverlayError(f"effect {self.id} {self.where}: only payload effects take a payload name")

    @property
    def key(self) -> tuple[str, Any, str | None]:
        return (self.id, self.where, self.payload)

    @property
    def unit(self) -> str:
        return _CHANNEL_UNIT[self.where] if self.id == "sensor_bias" else EFFECTS[self.id].unit

    def label(self) -> str:
        return effect_label(self.id, self.where, self.payload)

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"id": self.id, "where": self.where, "value": self.value}
        if self.payload is not None:
            d["payload"] = self.payload
        if self.stderr is not None:
            d["stderr"] = self.stderr
        return d


def effect_label(eid: str, where: Any, payload: str | None = None) -> str:
    """How a user reads an effect: ``joint_offset 3``, ``payload_com z (plate)``."""
    s = eid if where == NO_WHERE else f"{eid} {where}"
    return f"{s} ({payload})" if payload else s


@dataclass(frozen=True)
class Overlay:
    """A list of effects on top of a nominal model."""

    effects: tuple[Effect, ...] = ()
    nominal_model: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def totals(self) -> dict[tuple[str, Any, str | None], float]:
        """Effect values summed per (id, where, payload)."""
        out: dict[tuple[str, Any, str | None], float] = {}
        for e in self.effects:
            out[e.key] = out.get(e.key, 0.0) + e.value
        return out

    def plus(self, effects: Iterable[Effect], note: str | None = None) -> "Overlay":
        """This overlay with ``effects`` added (values of the same key add up)."""
        tot = self.totals()
        stderr: dict[tuple, float | None] = {e.key: e.stderr for e in self.effects}
        for e in effects:
            tot[e.key] = tot.get(e.key, 0.0) + e.value
            stderr[e.key] = e.stderr
        merged = tuple(Effect(k[0], k[1], v, k[2], stderr.get(k)) for k, v in tot.items())
        return Overlay(merged, self.nominal_model, self.notes + ((note,) if note else ()))

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": OVERLAY_FORMAT, "version": OVERLAY_VERSION}
        if self.nominal_model:
            d["nominal_model"] = self.nominal_model
        d["effects"] = [e.as_dict() for e in self.effects]
        if self.notes:
            d["notes"] = list(self.notes)
        return d


def overlay_from_dict(raw: Any, source: str = "<overlay>", model: NominalModel | None = None) -> Overlay:
    """Validate a parsed overlay mapping; ``model`` checks payload names and the model name."""
    if not isinstance(raw, Mapping):
        raise OverlayError(f"{source}: an overlay must be a YAML mapping with a list 'effects', got {type(raw).__name__}")
    fmt = raw.get("format", OVERLAY_FORMAT)
    if fmt != OVERLAY_FORMAT:
        raise OverlayError(f"{source}: format must be {OVERLAY_FORMAT!r}, got {_shown(fmt)}")
    if raw.get("version", OVERLAY_VERSION) != OVERLAY_VERSION:
        raise OverlayError(f"{source}: overlay version {_shown(raw.get('version'))}; this program reads version "
                           f"{OVERLAY_VERSION}")
    name = raw.get("nominal_model")
    if model is not None and name is not None and name != model.name:
        raise OverlayError(f"{source}: overlay is for model {_shown(name)}, but the model loaded is {model.name!r}")
    effs = raw.get("effects")
    if effs is None:
        effs = []
    if not isinstance(effs, list):
        raise OverlayError(f"{source}: 'effects' must be a list, got {type(effs).__name__}")
    out = []
    for i, e in enumerate(effs):
        ctx = f"{source}: effects[{i}]"
        if not isinstance(e, Mapping):
            raise OverlayError(f"{ctx}: expected a mapping with id, where, value; got {_shown(e)}")
        for k in ("id", "value"):
            if k not in e:
                raise OverlayError(f"{ctx}: missing {k!r}")
        eid = e["id"]
        if not isinstance(eid, str) or eid not in EFFECTS:
            raise OverlayError(f"{ctx}: unknown effect id {_shown(eid)}; known: {', '.join(EFFECTS)}")
        if "where" not in e and eid != "payload_mass":
            raise OverlayError(f"{ctx}: missing 'where' (one of {_wheres_text(EFFECTS[eid])})")
        payload = e.get("payload")
        if payload is not None:
            payload = str(payload)
            if model is not None and payload not in model.payloads:
                raise OverlayError(f"{ctx}: unknown payload {_shown(payload)}; known payloads: "
                                   f"{', '.join(sorted(model.payloads))}")
        stderr = e.get("stderr")
        try:
            out.append(Effect(str(eid), _norm_where(str(eid), e.get("where"), ctx), e["value"], payload,
                              float(stderr) if isinstance(stderr, (int, float)) and not isinstance(stderr, bool) else None))
        except OverlayError as exc:
            msg = str(exc)
            raise OverlayError(msg if msg.startswith(source) else f"{ctx}: {msg}") from None
    notes = raw.get("notes") or ()
    return Overlay(tuple(out), name, tuple(str(n) for n in notes) if isinstance(notes, list) else ())


def load_overlay(path: str | Path, model: NominalModel | None = None) -> Overlay:
    """Read and validate an overlay YAML file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise OverlayError(f"cannot read overlay {str(p)!r}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise OverlayError(f"{p}: not a YAML text file") from None
    return overlay_from_dict(parse_yaml(text, str(p), OverlayError), str(p), model)


def save_overlay(path: str | Path, overlay: Overlay) -> None:
    Path(path).write_text(
        "# Model overlay written by `autoinsert discrepancy` (docs/measurement_logs.md, effect vocabulary).\n"
        + yaml.safe_dump(overlay.as_dict(), sort_keys=False, allow_unicode=True)
    )


# --------------------------------------------------------------------------- geometry
def rotation_from_vector(v: Sequence[float]) -> np.ndarray:
    """Rotation matrix of the rotation vector ``v`` (axis * angle), Rodrigues' formula."""
    v = np.asarray(v, dtype=float)
    th = float(np.linalg.norm(v))
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def effect_totals(effects: Overlay | Mapping | Iterable[Effect]) -> dict[tuple[str, Any, str | None], float]:
    if isinstance(effects, Overlay):
        return effects.totals()
    if isinstance(effects, Mapping):
        return dict(effects)
    return Overlay(tuple(effects)).totals()


def apply_to_model(nominal: NominalModel, overlay: Overlay | Mapping | Iterable[Effect]) -> NominalModel:
    """``nominal`` with the overlay's model-borne effects built in.

    ``link_length`` lengthens the x component of the joint origin, ``base_tilt``
    adds to joint 1's origin roll (x) or pitch (y) as the testbed's true arm
    does, ``tool_offset`` moves the tool frame along its own axes, and
    ``payload_mass`` / ``payload_com`` change the payload specs (a payload effect
    without a payload name applies to every payload). Sensor-borne effects are
    left to :func:`reading_corrections`.
    """
    tot = effect_totals(overlay)
    joints = list(nominal.joints)
    frames = list(nominal.frames)
    payloads = dict(nominal.payloads)
    tilt = [0.0, 0.0]
    tool = np.zeros(3)
    for (eid, where, payload), v in tot.items():
        if v == 0.0:
            continue
        if eid == "link_length":
            j = joints[where - 1]
            joints[where - 1] = replace(j, origin_xyz_m=(j.origin_xyz_m[0] + v, j.origin_xyz_m[1], j.origin_xyz_m[2]))
        elif eid == "base_tilt":
            tilt["xy".index(where)] += v
        elif eid == "tool_offset":
            tool[AXES.index(where)] += v
        elif eid in ("payload_mass", "payload_com"):
            names = [payload] if payload is not None else list(payloads)
            for n in names:
                if n not in payloads:
                    raise OverlayError(f"effect {eid}: unknown payload {n!r}; known payloads: {', '.join(sorted(payloads))}")
                s = payloads[n]
                if eid == "payload_mass":
                    payloads[n] = PayloadSpec(s.name, max(s.mass_kg + v, 0.0), s.com_in_tool_m)
                else:
                    com = list(s.com_in_tool_m)
                    com[AXES.index(where)] += v
                    payloads[n] = PayloadSpec(s.name, s.mass_kg, tuple(com))  # type: ignore[arg-type]
    if tilt != [0.0, 0.0]:
        j = joints[0]
        r = j.origin_rpy_rad
        joints[0] = replace(j, origin_rpy_rad=(r[0] + tilt[0], r[1] + tilt[1], r[2]))
    if np.any(tool):
        for i, f in enumerate(frames):
            if f.name == "tool":
                d = _rpy_matrix(*f.rpy_rad) @ tool  # tool axes -> parent axes
                frames[i] = FrameSpec(f.name, f.parent, tuple(float(a + b) for a, b in zip(f.xyz_m, d)), f.rpy_rad)  # type: ignore[arg-type]
    return replace(nominal, joints=tuple(joints), frames=tuple(frames), payloads=payloads)


@dataclass(frozen=True)
class ReadingCorrections:
    """The sensor-borne effects of an overlay, as arrays."""

    joint_offset_rad: np.ndarray  # (6,)
    joint_compliance_rad_per_nm: np.ndarray  # (6,)
    sensor_bias: np.ndarray  # (6,) fx fy fz tx ty tz
    sensor_rotation_rad: np.ndarray  # (3,) rotation vector, sensor axes

    def true_angles(self, q_read: np.ndarray, tau_g_nominal: np.ndarray) -> np.ndarray:
        """True joint angles from readings: reading + offset - compliance * nominal gravity torque."""
        return np.asarray(q_read) + self.joint_offset_rad - self.joint_compliance_rad_per_nm * np.asarray(tau_g_nominal)

    def sensor_wrench(self, wrench_nominal_frame: np.ndarray) -> np.ndarray:
        """What the (rotated, biased) sensor reads of a wrench expressed in its nominal frame, rows (N,6)."""
        w = np.atleast_2d(np.asarray(wrench_nominal_frame, dtype=float))
        R = rotation_from_vector(self.sensor_rotation_rad)
        return np.concatenate([w[:, :3] @ R, w[:, 3:] @ R], axis=1) + self.sensor_bias


def reading_corrections(overlay: Overlay | Mapping | Iterable[Effect]) -> ReadingCorrections:
    """The joint and wrist-sensor corrections of an overlay (``joint_offset_sum`` goes on joint 4)."""
    tot = effect_totals(overlay)
    off, comp, bias, rot = np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(3)
    for (eid, where, _), v in tot.items():
        if eid == "joint_offset":
            off[where - 1] += v
        elif eid == "joint_offset_sum":
            off[3] += v
        elif eid == "joint_compliance":
            comp[where - 1] += v
        elif eid == "sensor_bias":
            bias[CHANNELS.index(where)] += v
        elif eid == "sensor_rotation":
            rot[AXES.index(where)] += v
    return ReadingCorrections(off, comp, bias, rot)


# --------------------------------------------------------------------------- testbed
def overlay_payload_body(nominal: NominalModel, overlay: Overlay | Mapping | Iterable[Effect], name: str):
    """The payload ``name`` as a point-like ``PayloadBody`` with the overlay's mass and CoM effects."""
    from ..robot.urdf import PayloadBody

    spec = apply_to_model(nominal, overlay).payload(name)
    inertia = np.eye(3) * spec.mass_kg * 0.01
    return PayloadBody(spec.name, spec.mass_kg, spec.com_in_tool_m, tuple(map(tuple, inertia.tolist())))  # type: ignore[arg-type]


def wrist_sensor_errors(overlay: Overlay | Mapping | Iterable[Effect]) -> tuple[np.ndarray, np.ndarray]:
    """(bias (6,), rotation vector (3,)) of the wrist sensor: reading = Rot(v)^T w + bias per F and tau."""
    c = reading_corrections(overlay)
    return c.sensor_bias.copy(), c.sensor_rotation_rad.copy()


