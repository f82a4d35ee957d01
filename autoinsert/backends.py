"""Backends by name: the worlds an insertion can run in (a registry in Gymnasium's style).

A backend is what sits under the Cartesian seam: the kinematic simulator, the
pybullet testbed, or the real arm over the VME link (or its emulator). Each is
registered once, here, with

- ``entry_points``: ``"module:attribute"`` strings, loaded on first use, so
  that nothing in :mod:`autoinsert` imports a simulator (``sims`` is reached
  only through these). The roles:

  - ``world`` (required): ``open_world(receptacle, *, seed, **options)``, a
    context manager yielding a :class:`World` (the arm, its judge, and for a
    simulator the truth that evaluation recorders may log);
  - ``commands`` (optional): ``add_commands(groups)``, the backend's own CLI
    commands (``groups`` maps ``root``, ``robot``, ``calibrate``, ``bench`` and
    ``hw`` to their argparse sub-parsers);
  - ``calibrate_wrist`` (optional): the hung-mass experiment on that backend;
  - ``params``: a mapping of tree-parameter defaults for that backend.

- ``variants``: named presets of its options (``pybullet16`` is the pybullet
  testbed with ``resolver_bits=16``), usable wherever a backend name is.
- ``simulated``: whether it is a simulator (campaigns and ``run --sim`` take only
  those) and ``senses_motion``: whether its measured pose tracks the command
  closely enough to tell motion from contact (the trees pick their skills by it,
  through the ``contact_sensing`` tree parameter each backend's defaults set).

An unknown name is refused with the list of known ones.
"""

from __future__ import annotations

import importlib
import re
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Callable, Mapping

if TYPE_CHECKING:
    import numpy as np

    from .faults import FaultTruth
    from .fixture import ReceptacleGeometry, SeatCheck
    from .robot.arm import CartesianArm
    from .skills.context import InsertionParams

__all__ = [
    "BackendError",
    "BackendSpec",
    "World",
    "register",
    "spec",
    "names",
    "resolve",
    "sim_names",
    "load",
    "open_world",
    "tree_params",
    "add_backend_commands",
]

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
_ENTRY = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


class BackendError(ValueError):
    """An unknown backend or variant, or a backend without the asked-for entry point."""


@dataclass(frozen=True)
class World:
    """One backend, opened around a receptacle: the arm the tree commands and the judge of the result.

    ``truth``: for a simulator, the true plate pose in the receptacle (4x4) for
    evaluation recorders (trace files); None where there is no truth to give.
    ``probe``: with a fault injected (the ``fault`` option of a simulator's
    ``open_world``), the simulator's truth after the injection.
    Neither the judge, the truth nor the probe ever reaches the tree.
    """

    arm: "CartesianArm"
    judge: "Callable[[], SeatCheck]"
    truth: "Callable[[], np.ndarray] | None" = None
    probe: "FaultTruth | None" = None  # an injected fault's truth (autoinsert.faults), for judging the run


@dataclass(frozen=True)
class BackendSpec:
    """A registered backend (see the module docstring for the fields)."""

    name: str
    description: str
    entry_points: Mapping[str, str]
    variants: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    simulated: bool = True
    senses_motion: bool = False

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise BackendError(f"BackendSpec.name: expected lower-case letters, digits and _, got {self.name!r}")
        if "world" not in self.entry_points:
            raise BackendError(f"BackendSpec.entry_points of {self.name!r}: a 'world' entry point is required")
        for role, target in self.entry_points.items():
            if not _ENTRY.match(target):
                raise BackendError(f"BackendSpec.entry_points[{role!r}] of {self.name!r}: expected 'module:attribute', "
                                   f"got {target!r}")
        for v in self.variants:
            if not _NAME.match(v):
                raise BackendError(f"BackendSpec.variants of {self.name!r}: bad variant name {v!r}")
        object.__setattr__(self, "entry_points", MappingProxyType(dict(self.entry_points)))
        object.__setattr__(self, "variants", MappingProxyType({k: MappingProxyType(dict(o)) for k, o in self.variants.items()}))


_REGISTRY: dict[str, BackendSpec] = {}


def register(backend: BackendSpec) -> None:
    """Add ``backend``; its name and variant names must be new."""
    taken = set(_REGISTRY) | {v for b in _REGISTRY.values() for v in b.variants}
    for n in (backend.name, *backend.variants):
        if n in taken:
            raise BackendError(f"backend name {n!r} is already registered")
    _REGISTRY[backend.name] = backend


def names() -> tuple[str, ...]:
    """The registered backends, in registration order (variants not included)."""
    return tuple(_REGISTRY)


def sim_names() -> tuple[str, ...]:
    """Every name a simulation run or campaign takes: the simulated backends, each followed by its variants."""
    return tuple(n for b in _REGISTRY.values() if b.simulated for n in (b.name, *b.variants))


def _known() -> str:
    return ", ".join(n for b in _REGISTRY.values() for n in (b.name, *b.variants))


def resolve(name: str) -> tuple[BackendSpec, dict[str, Any]]:
    """The backend a name stands for and the options its variant presets (empty for a plain backend name)."""
    if name in _REGISTRY:
        return _REGISTRY[name], {}
    for b in _REGISTRY.values():
        if name in b.variants:
            return b, dict(b.variants[name])
    raise BackendError(f"unknown backend {name!r}; known: {_known()}")


def spec(name: str) -> BackendSpec:
    """The registered backend ``name`` (a variant name gives its backend)."""
    return resolve(name)[0]


def load(name: str, role: str) -> Any:
    """Import and return the object behind backend ``name``'s ``role`` entry point."""
    b = spec(name)
    target = b.entry_points.get(role)
    if target is None:
        roles = ", ".join(sorted(b.entry_points))
        raise BackendError(f"backend {b.name!r} has no {role!r} entry point (it has: {roles})")
    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


def open_world(name: str, receptacle: "ReceptacleGeometry", *, seed: int = 0,
               **options: Any) -> AbstractContextManager[World]:
    """Open backend ``name`` (or a variant) around the true ``receptacle``; ``options`` over the variant's."""
    b, preset = resolve(name)
    return load(b.name, "world")(receptacle, seed=seed, **(preset | options))  # type: ignore[no-any-return]


def tree_params(name: str | None, raw: object = None) -> "InsertionParams":
    """The tree parameters on backend ``name``: the config mapping ``raw`` (if any) over that backend's defaults
    (None: the plain defaults)."""
    from .skills.context import InsertionParams

    base = InsertionParams()
    if name is not None:
        b = spec(name)
        if "params" in b.entry_points:
            base = InsertionParams(**load(b.name, "params"))
    return InsertionParams.from_mapping(raw, base)


def add_backend_commands(groups: Mapping[str, Any]) -> None:
    """Let every backend with a ``commands`` entry point add its own CLI commands to ``groups``."""
    for b in _REGISTRY.values():
        if "commands" in b.entry_points:
            load(b.name, "commands")(groups)


register(BackendSpec(
    name="kinematic",
    description="the fast kinematic simulator: perfect tracking, box contact, the wrist's noise",
    entry_points={"world": "sims.kinematic:open_world", "params": "autoinsert.skills.context:KINEMATIC_DEFAULTS"},
    senses_motion=True,
))
register(BackendSpec(
    name="pybullet",
    description="the pybullet testbed of the thesis' fixture: hydraulic joints with friction, 12-bit resolvers",
    entry_points={"world": "sims.testbed_arm:open_world", "commands": "sims.commands:add_commands",
                  "calibrate_wrist": "sims.wrist_experiment:calibrate_wrist"},
    variants={"pybullet16": {"resolver_bits": 16}, "pybullet_compliant": {"structure": "compliant"},
              "pybullet16_compliant": {"resolver_bits": 16, "structure": "compliant"}},
))
register(BackendSpec(
    name="emulator",
    description="the VME link to a register-level emulator of its own, the pybullet testbed behind it "
                "(campaigns through the link: trials --robot vme)",
    entry_points={"world": "sims.emulated_world:open_world"},
))
register(BackendSpec(
    name="vme",
    description="the Titan II over its VME link (PMAC DPRAM, Data Translation ADC), or the link's emulator",
    entry_points={"world": "autoinsert.robot.vme.world:open_world"},
    simulated=False,
))
