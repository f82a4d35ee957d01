"""The pybullet backend of the Cartesian-arm seam: a :class:`SensedArm` over the testbed, and its judge.

What the skills get here is built only from what the real system would have:
the resolvers and base sensor (through the position layer), the wrist
bridges through the hung-mass calibration identified on the testbed, the
payload identified from free-space readings, and a GEC model fitted to a
simulated theodolite log. The testbed's truth only sets the arm up (the arm
starts truly at the believed hover pose) and judges the result.
"""

from __future__ import annotations

import functools
from contextlib import contextmanager
from dataclasses import replace
from typing import Callable, Iterator

import numpy as np

from autoinsert.backends import World
from autoinsert.faults import FaultSpec
from autoinsert.fixture import ReceptacleGeometry, SeatCheck, seat_check
from autoinsert.perception.wrist import WristCalibration
from sims.wrist_experiment import calibrate_wrist
from autoinsert.robot.gec import GECModel
from autoinsert.robot.ik import IKError, solve_ik
from autoinsert.robot.model import ModelError, NominalModel, default_model
from autoinsert.robot.kinematics import Kinematics
from autoinsert.robot.sensed_arm import SensedArm

from .accuracy import absolute_accuracy
from .faults import FaultyRobot
from .kinematic import hover_pose
from .structure import StructureParams
from .testbed import PybulletTestbed, TestbedConfig, payload_for
from .true_arm import true_model

__all__ = ["open_world", "testbed_arm", "start_joints", "default_wrist_calibration", "default_gec", "resolver_model", "RESOLVER_BITS"]

@functools.lru_cache(maxsize=1)
def default_wrist_calibration() -> WristCalibration:
    """The hung-mass calibration of the default testbed (identified once per process)."""
    return calibrate_wrist(seed=0)


RESOLVER_BITS = (12, 16)  # the Titan II's converters, and the thesis' proposed upgrade

#: the testbed's structure by name: ``rigid`` links (pybullet's contact stiffness), or the arm's
#: ``compliant`` structure lumped at the grip (sims/structure.py)
STRUCTURES: dict[str, StructureParams | None] = {"rigid": None, "compliant": StructureParams()}


def structure_params(name: str) -> StructureParams | None:
    """The structure called ``name`` (:data:`STRUCTURES`)."""
    if name not in STRUCTURES:
        raise ModelError(f"structure: unknown {name!r}; known: {', '.join(STRUCTURES)}")
    return STRUCTURES[name]


def resolver_model(resolver_bits: int = 12) -> NominalModel:
    """The nominal model with ``resolver_bits``-bit resolver-to-digital converters (12: as shipped)."""
    if resolver_bits not in RESOLVER_BITS:
        raise ModelError(f"resolver_bits: expected one of {', '.join(map(str, RESOLVER_BITS))}, got {resolver_bits!r}")
    return replace(default_model(), resolver_counts_per_rev=2 ** resolver_bits)


@functools.lru_cache(maxsize=2)
def default_gec(resolver_bits: int = 12) -> GECModel:
    """GEC order 2 fitted to a simulated 400-pose theodolite log of the default testbed (with its
    ``resolver_bits``-bit resolvers), three targets per pose: it corrects the tool's orientation as well as its
    position."""
    return absolute_accuracy(400, 50, seed=1, targets=3, config=TestbedConfig(model=resolver_model(resolver_bits)))[2]


def start_joints(config: TestbedConfig, receptacle: ReceptacleGeometry) -> tuple[float, ...]:
    """True joint angles with the plate at the believed hover pose (set-up, not control)."""
    kin = Kinematics(true_model(config.model, config.errors), payload_for(config.payload, config.model))
    try:
        q = solve_ik(kin, hover_pose(receptacle.nominal()), np.array([0.0, -0.6, 2.0, -1.35, 0.0, 0.0])).q_rad
    except IKError as exc:
        raise ModelError(f"the arm cannot start over this receptacle: {exc}") from None
    return tuple(float(v) for v in q)


@contextmanager
def testbed_arm(receptacle: ReceptacleGeometry, *, seed: int = 0, controller: str = "bsc+gec",
                release_s: float = 1.0, resolver_bits: int = 12, structure: str = "rigid",
                fault: FaultSpec | None = None) -> Iterator[tuple[SensedArm, Callable[[], SeatCheck]]]:
    """A configured, active testbed arm around the true ``receptacle``, and the judge of the result.

    The judge releases the arm's push first (it holds where it is for
    ``release_s``), then checks that the plate is seated. ``resolver_bits``:
    the resolvers' resolution (12 as shipped, 16 the thesis' upgrade); the
    controller knows it, and its GEC is calibrated with those resolvers.
    ``structure``: a name of :data:`STRUCTURES`.
    ``fault``: one to inject under the robot interface (:class:`sims.faults.FaultyRobot`); its probe is the
    arm's ``robot.probe``.
    """
    model = resolver_model(resolver_bits)
    base = TestbedConfig(model=model, receptacle=receptacle, seed=seed, structure=structure_params(structure))
    cfg = replace(base, q0_rad=start_joints(base, receptacle))
    tb = PybulletTestbed(cfg)
    tb.configure()
    tb.activate()
    robot = tb if fault is None else FaultyRobot(tb, fault)
    arm = SensedArm(robot, default_wrist_calibration(), default_gec(resolver_bits), controller, model=model)

    def judge() -> SeatCheck:
        arm.hold()
        for _ in range(int(release_s / tb.period_s)):
            arm.tick()
        truth = tb.truth()
        assert truth.plate_pose_in_receptacle is not None
        return seat_check(truth.plate_pose_in_receptacle, receptacle)

    try:
        yield arm, judge
    finally:
        tb.shutdown()


@contextmanager
def open_world(receptacle: ReceptacleGeometry, *, seed: int = 0, resolver_bits: int = 12, structure: str = "rigid",
               controller: str = "bsc+gec", fault: FaultSpec | None = None) -> Iterator[World]:
    """The pybullet backend's world (registered as ``pybullet``; ``pybullet16`` presets ``resolver_bits=16``):
    :func:`testbed_arm` as a :class:`~autoinsert.backends.World`. Trace recorders get no truth here."""
    with testbed_arm(receptacle, seed=seed, controller=controller, resolver_bits=resolver_bits,
                     structure=structure, fault=fault) as (arm, judge):
        yield World(arm, judge, probe=getattr(arm.robot, "probe", None))
