"""The theodolite measurement on the arm itself, through its robot interface (thesis 3.3.2).

The arm is driven under BSC to each configuration of a seeded design and held;
the log row holds what the resolvers read and where the theodolites sight the
tool point (and, with three targets, targets 2 and 3 at
:data:`autoinsert.measurement_logs.TARGET_OFFSETS_M`). A :data:`Sighter`
returns the sighted points: on the emulator its observer role plays the
instrument, on hardware the operator reads the theodolites. The log's
``source`` column says which (``emulator`` or ``hardware``), so a GEC fitted to
it records where it was identified (:mod:`autoinsert.provenance`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..measurement_logs import PoseLog
from .interface import RobotInterface
from .joint_moves import JointMover
from .kinematics import Kinematics, check_joint_vector
from .model import NominalModel, default_model

__all__ = ["MEASUREMENT_RANGE_DEG", "MIN_REACH_M", "MIN_HEIGHT_M", "DEFAULT_PAYLOADS", "Sighter", "sample_configurations",
           "arm_configurations", "measure_on_arm"]

# Joint ranges of the measured poses: the arm's working region in front of the base.
MEASUREMENT_RANGE_DEG = ((-60, 60), (-60, 20), (40, 130), (-85, 60), (-60, 60), (-90, 90))

#: sights the tool's targets (1 or 3 of them): a list of points [m], base frame
Sighter = Callable[[int], Sequence[Sequence[float]]]


def sample_configurations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` joint configurations [rad] drawn uniformly within :data:`MEASUREMENT_RANGE_DEG`."""
    lo, hi = np.radians(np.array(MEASUREMENT_RANGE_DEG)).T
    return rng.uniform(lo, hi, size=(n, 6))


#: what the jaws hold during the measurement, in turn: nothing, then the model's compact ``heavy`` calibration mass
#: (45 kg on joint 6's axis), so that the GEC's elastic terms see two loads. Not the plate: over the design's poses
#: an 18 kg plate a metre long sweeps into the fixture (it does on the emulator).
DEFAULT_PAYLOADS = ("empty", "heavy")


#: the nearest the tool may come to joint 1's axis [m], and the lowest it may go below the shoulder [m], in a
#: design for the arm itself: folded back over its base (1 cm from the axis) or reaching 0.8-0.9 m down, the
#: emulated arm's wrist ran away under both controllers until the frozen-encoder monitor stopped it; a real
#: survey sights the tool in front of the arm, around the work, not under the shoulder or in the floor
MIN_REACH_M = 0.6
MIN_HEIGHT_M = -0.6


def arm_configurations(n: int, rng: np.random.Generator, model: NominalModel | None = None) -> np.ndarray:
    """``n`` configurations for a survey on the arm itself: drawn as :func:`sample_configurations` draws them,
    keeping those whose tool is at least :data:`MIN_REACH_M` from joint 1's axis and no lower than
    :data:`MIN_HEIGHT_M`."""
    kin = Kinematics(model or default_model())
    out: list[np.ndarray] = []
    while len(out) < n:
        for q in sample_configurations(n, rng):
            p = kin.frame_pose(q, "tool").position_m
            if len(out) < n and float(np.hypot(p[0], p[1])) >= MIN_REACH_M and p[2] >= MIN_HEIGHT_M:
                out.append(q)
    return np.array(out)


def measure_on_arm(robot: RobotInterface, sight: Sighter, q_design_rad: np.ndarray, *,
                   payloads: Sequence[str] = DEFAULT_PAYLOADS, load: Callable[[str], None] | None = None,
                   targets: int = 3, source: str = "hardware", model: NominalModel | None = None,
                   settle_s: float = 1.5, speed_rad_s: float = 0.4,
                   progress: Callable[[int, int], None] | None = None) -> PoseLog:
    """Drive an active ``robot`` through ``q_design_rad`` (n x 6) and sight the tool at each; the pose log.

    The design is split into one run of poses per entry of ``payloads`` (what the jaws hold, logged with each
    row); before each run the arm is deactivated (joints locked) while ``load(payload)`` changes the jaws (an
    operator, or the emulator's observer role), then reactivated.
    """
    if targets not in (1, 3):
        raise ValueError(f"targets: expected 1 or 3, got {targets!r}")
    if not payloads:
        raise ValueError("payloads: name at least one")
    model = model or default_model()
    for name in payloads:
        model.payload(name)  # unknown names fail here, with the list
    for q in q_design_rad:
        check_joint_vector(model, q)
    mover = JointMover(robot, model, speed_rad_s)
    mover.begin()
    mover.away(np.asarray(q_design_rad[0], dtype=float), 0.0)  # from over the fixture: lift and turn first
    groups = np.array_split(np.arange(len(q_design_rad)), len(payloads))
    held = [payloads[k] for k, g in enumerate(groups) for _ in g]
    q_read, xyz, extra = [], [], []
    for i, q in enumerate(q_design_rad):
        if i == 0 or held[i] != held[i - 1]:
            robot.deactivate()
            if load is not None:
                load(held[i])
            robot.activate()
            mover.begin()
        mover.move(np.asarray(q, dtype=float), settle_s)
        _, q_meas = mover.readings(1)
        pts = np.asarray(sight(targets), dtype=float)
        if pts.shape != (targets, 3) or not np.all(np.isfinite(pts)):
            raise ValueError(f"pose {i + 1}: expected {targets} sighted points (x y z), got {pts.tolist()!r}")
        q_read.append(q_meas)
        xyz.append(pts[0])
        extra.append(pts[1:])
        if progress:
            progress(i, len(q_design_rad))
    return PoseLog(np.array(q_read), tuple(held), np.array(xyz), None, np.array(extra) if targets == 3 else None, source)
