"""The Titan II nominal model: frozen, validated dataclasses loaded from YAML.

The YAML file shipped in ``autoinsert/data/titan2_nominal.yaml`` (a copy of the
design-schematics model) is the single source of truth: the URDF used by
pinocchio and by the pybullet testbed is generated from it (``robot/urdf.py``).
Every validation error names the field path and the offending value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

__all__ = [
    "ModelError",
    "LinkInertia",
    "JointSpec",
    "FrameSpec",
    "PayloadSpec",
    "WristNoise",
    "NominalModel",
    "load_model",
    "default_model",
    "DEFAULT_MODEL_RESOURCE",
    "parse_yaml",
    "read_text_file",
]

DEFAULT_MODEL_RESOURCE = "titan2_nominal.yaml"


class ModelError(ValueError):
    """A model file or a model value is malformed; the message names the field."""


def _vec(path: str, value: Any, n: int) -> tuple[float, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != n:
        raise ModelError(f"{path}: expected a list of {n} numbers, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ModelError(f"{path}[{i}]: expected a finite number, got {v!r}")
        out.append(float(v))
    return tuple(out)


def _num(path: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ModelError(f"{path}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ModelError(f"{path}: must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ModelError(f"{path}: must be >= 0, got {value!r}")
    return float(value)


def _get(path: str, mapping: Any, key: str) -> Any:
    if not isinstance(mapping, Mapping):
        raise ModelError(f"{path}: expected a mapping, got {mapping!r}")
    if key not in mapping:
        raise ModelError(f"{path}.{key}: missing")
    return mapping[key]


@dataclass(frozen=True)
class LinkInertia:
    """Mass [kg], centre of mass [m] in the joint frame, principal inertia [kg m^2]."""

    mass_kg: float
    com_m: tuple[float, float, float]
    inertia_diag_kgm2: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not (self.mass_kg >= 0 and math.isfinite(self.mass_kg)):
            raise ModelError(f"link.mass: must be a finite number >= 0, got {self.mass_kg!r}")
        if any(not (v >= 0) for v in self.inertia_diag_kgm2):
            raise ModelError(f"link.inertia_diag: must be >= 0, got {self.inertia_diag_kgm2!r}")


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint: origin relative to the previous joint frame, axis, limits."""

    name: str
    origin_xyz_m: tuple[float, float, float]
    origin_rpy_rad: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower_rad: float
    upper_rad: float
    max_speed_rad_s: float
    max_torque_nm: float
    link: LinkInertia

    def __post_init__(self) -> None:
        if not self.lower_rad < self.upper_rad:
            raise ModelError(
                f"joints[{self.name}].limit_deg: lower must be below upper, got "
                f"[{math.degrees(self.lower_rad):g}, {math.degrees(self.upper_rad):g}]"
            )
        norm = math.sqrt(sum(a * a for a in self.axis))
        if abs(norm - 1.0) > 1e-9:
            raise ModelError(f"joints[{self.name}].axis: must be a unit vector, got {self.axis!r}")
        if self.max_speed_rad_s <= 0 or self.max_torque_nm <= 0:
            raise ModelError(f"joints[{self.name}]: max_speed and max_torque must be > 0")


@dataclass(frozen=True)
class FrameSpec:
    """A fixed frame on the last link (``wrist_sensor``, ``tool``)."""

    name: str
    parent: str
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]


@dataclass(frozen=True)
class PayloadSpec:
    """A gripped payload as the nominal model knows it: a point mass in the tool frame."""

    name: str
    mass_kg: float
    com_in_tool_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not (self.mass_kg >= 0 and math.isfinite(self.mass_kg)):
            raise ModelError(f"payloads.{self.name}.mass: must be >= 0, got {self.mass_kg!r}")


@dataclass(frozen=True)
class WristNoise:
    """Unloaded JR3 reading statistics per single reading (thesis Table 2), N and Nm."""

    mean: tuple[float, ...]
    stddev: tuple[float, ...]


@dataclass(frozen=True)
class NominalModel:
    """The whole nominal model; build with :func:`load_model`."""

    name: str
    gravity_m_s2: tuple[float, float, float]
    joints: tuple[JointSpec, ...]
    frames: tuple[FrameSpec, ...]
    payloads: Mapping[str, PayloadSpec]
    resolver_counts_per_rev: int
    wrist_noise: WristNoise
    theodolite_stddev_m: float
    period_s: float
    servovalve_amp_per_volt: float
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self) -> None:
        if len(self.joints) != 6:
            raise ModelError(f"joints: the Titan II has 6 joints, got {len(self.joints)}")
        names = {j.name for j in self.joints}
        for f in self.frames:
            if f.parent not in names:
                raise ModelError(f"frames.{f.name}.parent: unknown joint {f.parent!r}; known: {sorted(names)}")
        for required in ("wrist_sensor", "tool"):
            if required not in {f.name for f in self.frames}:
                raise ModelError(f"frames.{required}: missing")
        if self.resolver_counts_per_rev <= 0:
            raise ModelError(f"sensors.resolver.counts_per_rev: must be > 0, got {self.resolver_counts_per_rev!r}")
        if self.period_s <= 0:
            raise ModelError(f"control.period_s: must be > 0, got {self.period_s!r}")

    # -- convenience -----------------------------------------------------
    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def lower_rad(self) -> tuple[float, ...]:
        return tuple(j.lower_rad for j in self.joints)

    @property
    def upper_rad(self) -> tuple[float, ...]:
        return tuple(j.upper_rad for j in self.joints)

    @property
    def resolver_step_rad(self) -> float:
        return 2.0 * math.pi / self.resolver_counts_per_rev

    def frame(self, name: str) -> FrameSpec:
        for f in self.frames:
            if f.name == name:
                return f
        raise ModelError(f"unknown frame {name!r}; known: {[f.name for f in self.frames]}")

    def payload(self, name: str) -> PayloadSpec:
        """The payload called ``name``; the error lists the known payloads."""
        try:
            return self.payloads[name]
        except KeyError:
            raise ModelError(f"unknown payload {name!r}; known payloads: {', '.join(sorted(self.payloads))}") from None

    def with_joints(self, joints: Sequence[JointSpec]) -> "NominalModel":
        return replace(self, joints=tuple(joints))


def _parse_joint(i: int, raw: Any) -> JointSpec:
    p = f"joints[{i}]"
    name = _get(p, raw, "name")
    if not isinstance(name, str) or not name:
        raise ModelError(f"{p}.name: expected a non-empty string, got {name!r}")
    p = f"joints[{i}] ({name})"
    origin = _get(p, raw, "origin")
    limit = _vec(f"{p}.limit_deg", _get(p, raw, "limit_deg"), 2)
    link = _get(p, raw, "link")
    return JointSpec(
        name=name,
        origin_xyz_m=_vec(f"{p}.origin.xyz", _get(f"{p}.origin", origin, "xyz"), 3),  # type: ignore[arg-type]
        origin_rpy_rad=_vec(f"{p}.origin.rpy", _get(f"{p}.origin", origin, "rpy"), 3),  # type: ignore[arg-type]
        axis=_vec(f"{p}.axis", _get(p, raw, "axis"), 3),  # type: ignore[arg-type]
        lower_rad=math.radians(limit[0]),
        upper_rad=math.radians(limit[1]),
        max_speed_rad_s=math.radians(_num(f"{p}.max_speed_deg_s", _get(p, raw, "max_speed_deg_s"), positive=True)),
        max_torque_nm=_num(f"{p}.max_torque_nm", _get(p, raw, "max_torque_nm"), positive=True),
        link=LinkInertia(
            mass_kg=_num(f"{p}.link.mass", _get(f"{p}.link", link, "mass"), nonneg=True),
            com_m=_vec(f"{p}.link.com", _get(f"{p}.link", link, "com"), 3),  # type: ignore[arg-type]
            inertia_diag_kgm2=_vec(f"{p}.link.inertia_diag", _get(f"{p}.link", link, "inertia_diag"), 3),  # type: ignore[arg-type]
        ),
    )


def model_from_dict(raw: Any, source: str = "<memory>") -> NominalModel:
    """Validate a parsed YAML mapping into a :class:`NominalModel`."""
    if not isinstance(raw, Mapping):
        raise ModelError(f"{source}: the model file must be a YAML mapping, got {type(raw).__name__}")
    joints_raw = _get("model", raw, "joints")
    if not isinstance(joints_raw, list):
        raise ModelError(f"joints: expected a list, got {joints_raw!r}")
    joints = tuple(_parse_joint(i, j) for i, j in enumerate(joints_raw))
    frames_raw = _get("model", raw, "frames")
    if not isinstance(frames_raw, Mapping):
        raise ModelError(f"frames: expected a mapping, got {frames_raw!r}")
    frames = tuple(
        FrameSpec(
            name=str(n),
            parent=str(_get(f"frames.{n}", f, "parent")),
            xyz_m=_vec(f"frames.{n}.xyz", _get(f"frames.{n}", f, "xyz"), 3),  # type: ignore[arg-type]
            rpy_rad=_vec(f"frames.{n}.rpy", _get(f"frames.{n}", f, "rpy"), 3),  # type: ignore[arg-type]
        )
        for n, f in frames_raw.items()
    )
    payloads_raw = _get("model", raw, "payloads")
    if not isinstance(payloads_raw, Mapping):
        raise ModelError(f"payloads: expected a mapping, got {payloads_raw!r}")
    payloads = {
        str(n): PayloadSpec(
            name=str(n),
            mass_kg=_num(f"payloads.{n}.mass", _get(f"payloads.{n}", p, "mass"), nonneg=True),
            com_in_tool_m=_vec(f"payloads.{n}.com_in_tool", _get(f"payloads.{n}", p, "com_in_tool"), 3),  # type: ignore[arg-type]
        )
        for n, p in payloads_raw.items()
    }
    sensors = _get("model", raw, "sensors")
    wrist = _get("sensors", sensors, "wrist_ft")
    control = _get("model", raw, "control")
    counts = _get("sensors.resolver", _get("sensors", sensors, "resolver"), "counts_per_rev")
    if isinstance(counts, bool) or not isinstance(counts, int):
        raise ModelError(f"sensors.resolver.counts_per_rev: expected an integer, got {counts!r}")
    return NominalModel(
        name=str(raw.get("name", "robot")),
        gravity_m_s2=_vec("gravity", _get("model", raw, "gravity"), 3),  # type: ignore[arg-type]
        joints=joints,
        frames=frames,
        payloads=payloads,
        resolver_counts_per_rev=counts,
        wrist_noise=WristNoise(
            mean=_vec("sensors.wrist_ft.mean", _get("sensors.wrist_ft", wrist, "mean"), 6),
            stddev=_vec("sensors.wrist_ft.stddev", _get("sensors.wrist_ft", wrist, "stddev"), 6),
        ),
        theodolite_stddev_m=_num(
            "sensors.theodolite.position_stddev_m",
            _get("sensors.theodolite", _get("sensors", sensors, "theodolite"), "position_stddev_m"),
            positive=True,
        ),
        period_s=_num("control.period_s", _get("control", control, "period_s"), positive=True),
        servovalve_amp_per_volt=_num(
            "control.servovalve_amp_per_volt", _get("control", control, "servovalve_amp_per_volt"), positive=True
        ),
        source=source,
    )


def yaml_problem(exc: yaml.YAMLError) -> str:
    """What PyYAML found wrong, and where, on one line (its own message spans several)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if not problem:
        return " ".join(str(exc).split())
    context = getattr(exc, "context", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{context + ': ' if context else ''}{problem}{where}"


def parse_yaml(text: str, source: str, error: type[Exception] = ModelError) -> Any:
    """``yaml.safe_load(text)``; anything it cannot read raises ``error`` with one sentence naming ``source``."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{source}: not valid YAML ({yaml_problem(exc)})") from None
    except RecursionError:
        raise error(f"{source}: not valid YAML (nested too deeply to read)") from None
    except (ValueError, TypeError, OverflowError) as exc:  # a value PyYAML cannot build (a number of 5000 digits)
        raise error(f"{source}: not valid YAML ({' '.join(str(exc).split())})") from None


def read_text_file(path: Path, what: str, error: type[Exception] = ModelError) -> str:
    """The UTF-8 text of ``path``; an unreadable or non-text file raises ``error`` naming it as ``what``."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise error(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not a text file ({exc.reason} at byte {exc.start})") from None


def load_model(path: str | Path | None = None) -> NominalModel:
    """Load and validate a model YAML file; ``None`` loads the embedded nominal model."""
    if path is None:
        text = resources.files("autoinsert.data").joinpath(DEFAULT_MODEL_RESOURCE).read_text()
        source = f"autoinsert/data/{DEFAULT_MODEL_RESOURCE}"
    else:
        p = Path(path)
        text = read_text_file(p, "model file")
        source = str(p)
    return model_from_dict(parse_yaml(text, source), source)


_DEFAULT: NominalModel | None = None


def default_model() -> NominalModel:
    """The embedded nominal model, loaded once on first use."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = load_model()
    return _DEFAULT
