"""The wrist sensor's hung-mass calibration on the arm itself, through its robot interface (thesis 2.2.2).

"Various masses were hung at specific points on the end-effector creating a
known set of forces and moments." :func:`calibrate_on_arm` runs that procedure
on any :class:`~autoinsert.robot.interface.RobotInterface` (the real Titan II or
the VME emulator): it moves the wrist through the design's orientations with
the BSC joint controller, and an :class:`Operator` does what only a person can
(hang a mass on the bar in the jaws, empty the jaws, put the plate back). Each
time the jaws change, the arm is deactivated first (valves closed, hydraulic
solenoid off, the joints locked), and reactivated after.

Three steps, as on the testbed (``sims/wrist_experiment.py`` runs the same
design with the arm posed directly): unloaded readings give the zero; every
mass at every point in every orientation gives the eq. 2-4 samples; the plate in
free space in a few orientations gives its mass and centre of mass. The result
records where it was identified (:mod:`autoinsert.provenance`).
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass, replace
from typing import Callable, Protocol, Sequence

import numpy as np

from ..provenance import Provenance
from ..robot.interface import RobotInterface
from ..robot.joint_moves import JointMover
from ..robot.kinematics import Kinematics, check_joint_vector
from ..robot.model import NominalModel, default_model
from .wrist import (
    HungMassSample,
    WristCalibration,
    ZeroReference,
    average_readings,
    fit_wrist_calibration,
    identify_payload,
    tool_in_sensor,
)

__all__ = [
    "ARM_JOINTS_RAD",
    "DEFAULT_ORIENTATIONS_DEG",
    "PAYLOAD_ORIENTATIONS_DEG",
    "COMMISSIONING_ORIENTATIONS_DEG",
    "COMMISSIONING_PAIRS",
    "commissioning_design",
    "COMMISSIONING_ARM_JOINTS_RAD",
    "MAX_HUNG_TORQUE_FRACTION",
    "HungMassDesign",
    "Operator",
    "hanging_torques_nm",
    "check_design_torques",
    "hung_mass_sample",
    "calibrate_on_arm",
]

# Wrist joints (j4 pitch, j5 yaw, j6 roll) [deg] of the hung-mass poses; arm joints j1..j3 fixed.
DEFAULT_ORIENTATIONS_DEG: tuple[tuple[float, float, float], ...] = (
    (0, 0, 0), (0, 0, 90), (0, 0, 180), (0, 0, -90),
    (60, 0, 0), (-60, 0, 45), (0, 60, 0), (0, -60, 135),
    (45, 45, -45), (-45, 45, 90), (45, -45, 30), (-80, 0, -120),
    (30, -30, 160), (-30, -70, -30), (70, 20, 100), (-20, 80, -150), (15, 15, 60), (-60, -20, -80),
)
PAYLOAD_ORIENTATIONS_DEG: tuple[tuple[float, float, float], ...] = (
    (0, 0, 0), (30, 0, 0), (-30, 0, 0), (0, 0, 40), (0, 0, -40), (20, 30, 20),
)
ARM_JOINTS_RAD = (0.0, -0.3, 1.2)


@dataclass(frozen=True)
class HungMassDesign:
    """What is hung where: masses [kg] and hanging points [m] in the tool frame, and the poses."""

    masses_kg: tuple[float, ...] = (10.0, 25.0, 45.0)
    points_tool_m: tuple[tuple[float, float, float], ...] = (  # on a bar clamped in the jaws
        (0.0, 0.0, 0.0),
        (0.15, 0.30, 0.0),
        (0.05, 0.0, 0.30),
        (0.25, -0.25, -0.25),
        (-0.10, -0.30, 0.20),
    )
    orientations_deg: tuple[tuple[float, float, float], ...] = DEFAULT_ORIENTATIONS_DEG
    #: (mass [kg], point [m]) pairs to hang instead of every mass at every point (None: the full product)
    pairs: tuple[tuple[float, tuple[float, float, float]], ...] | None = None
    arm_joints_rad: tuple[float, float, float] = ARM_JOINTS_RAD
    readings_per_sample: int = 60
    zero_readings: int = 400

    def __post_init__(self) -> None:
        if not self.masses_kg or any(not (math.isfinite(m) and m > 0) for m in self.masses_kg):
            raise ValueError(f"HungMassDesign.masses_kg: expected finite masses > 0, got {self.masses_kg!r}")
        for p in self.points_tool_m:
            if len(p) != 3 or not all(math.isfinite(x) for x in p):
                raise ValueError(f"HungMassDesign.points_tool_m: expected (x, y, z) points, got {p!r}")
        if self.readings_per_sample < 1:
            raise ValueError(f"HungMassDesign.readings_per_sample: expected >= 1, got {self.readings_per_sample!r}")
        if self.zero_readings < 2:
            raise ValueError(f"HungMassDesign.zero_readings: expected >= 2, got {self.zero_readings!r}")

    def hangings(self) -> list[tuple[float, tuple[float, float, float]]]:
        """What is hung, in order: the pairs, or every mass at every point."""
        if self.pairs is not None:
            return [(float(m), (float(p[0]), float(p[1]), float(p[2]))) for m, p in self.pairs]
        return [(float(m), (float(p[0]), float(p[1]), float(p[2]))) for m in self.masses_kg for p in self.points_tool_m]

    def joint_vectors(self) -> np.ndarray:
        """The true joint angles [rad] at which the arm is posed, one row per orientation."""
        return np.array([[*self.arm_joints_rad, *np.radians(o)] for o in self.orientations_deg])


#: the share of each joint's rated torque a hung mass may ask of it on the arm: within the joint's stiction (30 %);
#: joint 6 only 10 %, the frozen-encoder monitor's margin (autoinsert.robot.vme.backend): the base sensor cannot
#: resolve joint 6's load, so a joint 6 holding more than that looks like a drive whose count should have moved
MAX_HUNG_TORQUE_FRACTION = (0.3, 0.3, 0.3, 0.3, 0.3, 0.1)
#: what is hung on the arm itself: 10 kg near joint 6's axis, 2 kg at the long lever arms that excite the moment
#: about it (the testbed's 25 and 45 kg at those points would ask joint 6, rated 68 Nm, for up to 2.3 times that)
COMMISSIONING_PAIRS: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (10.0, (0.0, 0.0, 0.0)), (10.0, (0.3, 0.0, 0.0)), (10.0, (0.15, 0.0, 0.05)), (10.0, (0.0, 0.05, 0.05)),
    (2.0, (0.15, 0.3, 0.0)), (2.0, (0.05, 0.0, 0.3)), (2.0, (0.25, -0.25, -0.25)), (2.0, (-0.1, -0.25, 0.15)),
)

#: joints 1-3 [rad] during the calibration on the arm: turned 70 deg away from the receptacle, so that the wrist's
#: turns and the hung masses sweep clear of the fixture (the testbed's poses are over the receptacle's place)
COMMISSIONING_ARM_JOINTS_RAD = (1.2, -0.3, 1.2)

#: a shorter set of wrist orientations for the arm itself (each mass hangs once and is carried through all of them)
COMMISSIONING_ORIENTATIONS_DEG: tuple[tuple[float, float, float], ...] = (
    (0, 0, 0), (0, 0, 90), (0, 0, -90), (60, 0, 0), (-60, 0, 45), (0, 60, 0), (45, 45, -45), (-45, 45, 90),
)


def hung_mass_sample(bridges_v: np.ndarray, q_meas_rad: np.ndarray, mass_kg: float,
                     point_tool_m: Sequence[float], zero: ZeroReference, kin: Kinematics, pose: int) -> HungMassSample:
    """One eq. 2-4 sample: the zeroed mean of ``bridges_v`` (n x 8) with mass ``mass_kg`` at ``point_tool_m``
    (tool frame), gravity's direction from the nominal kinematics at the resolver angles ``q_meas_rad``."""
    v, n = average_readings(bridges_v)
    R = kin.frame_pose(q_meas_rad, "wrist_sensor").rotation
    g = np.asarray(kin.model.gravity_m_s2, dtype=float)
    T_ts = tool_in_sensor(kin.model)
    return HungMassSample(
        combination_v=v - zero.offset_v,
        n_readings=n,
        mass_kg=float(mass_kg),
        point_sensor_m=T_ts[:3, :3] @ np.asarray(point_tool_m, dtype=float) + T_ts[:3, 3],
        gravity_dir_sensor=R.T @ (g / np.linalg.norm(g)),
        pose=pose,
    )


def hanging_torques_nm(kin: Kinematics, q_rad: np.ndarray, mass_kg: float, point_tool_m: Sequence[float]) -> np.ndarray:
    """The joint torques [Nm] that hold ``mass_kg`` hung at ``point_tool_m`` (tool frame) at ``q_rad``."""
    J = kin.jacobian(q_rad, "tool")
    r = kin.frame_pose(q_rad, "tool").rotation @ np.asarray(point_tool_m, dtype=float)
    r_x = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    g = np.asarray(kin.model.gravity_m_s2, dtype=float)
    return -(J[:3] - r_x @ J[3:]).T @ (float(mass_kg) * g)


def check_design_torques(design: HungMassDesign, kin: Kinematics,
                         limit: Sequence[float] = MAX_HUNG_TORQUE_FRACTION) -> None:
    """Refuse (ValueError, one sentence) a design that hangs more on a joint than ``limit`` of its rated torque."""
    rated = np.array([j.max_torque_nm for j in kin.model.joints])
    lim = np.asarray(limit, dtype=float)
    for m, p in design.hangings():
        for o, q in zip(design.orientations_deg, design.joint_vectors()):
            over = np.abs(hanging_torques_nm(kin, q, m, p)) / rated / lim
            j = int(np.argmax(over))
            if over[j] > 1.0:
                share = over[j] * lim[j]
                raise ValueError(f"the hung-mass design asks joint {j + 1} for {share * rated[j]:.0f} Nm ({share:.0%} "
                                 f"of its {rated[j]:g} Nm rating; at most {lim[j]:.0%}) with {m:g} kg at {p} m in "
                                 f"wrist orientation {o} deg: hang less, or nearer its axis")


def commissioning_design(masses_kg: Sequence[float] | None = None) -> HungMassDesign:
    """The design for the arm itself: :data:`COMMISSIONING_PAIRS` (or every one of ``masses_kg`` at the testbed's
    points) over :data:`COMMISSIONING_ORIENTATIONS_DEG`, with the arm turned away (:data:`COMMISSIONING_ARM_JOINTS_RAD`)."""
    base = HungMassDesign(orientations_deg=COMMISSIONING_ORIENTATIONS_DEG, arm_joints_rad=COMMISSIONING_ARM_JOINTS_RAD)
    if masses_kg is not None:
        return replace(base, masses_kg=tuple(float(m) for m in masses_kg))
    return replace(base, pairs=COMMISSIONING_PAIRS)


class Operator(Protocol):
    """What a person does to the jaws during the calibration; each call returns when it is done."""

    def hang(self, mass_kg: float, point_tool_m: tuple[float, float, float]) -> None:
        """Hang ``mass_kg`` from the bar in the jaws at ``point_tool_m`` (tool frame)."""
        ...

    def clear(self) -> None:
        """Nothing in the jaws."""
        ...

    def grip(self, payload: str) -> None:
        """The named payload (the plate) in the jaws."""
        ...


def calibrate_on_arm(robot: RobotInterface, operator: Operator, design: HungMassDesign | None = None, *,
                     payload: str | None = "plate", source: str = "hardware", detail: str = "",
                     model: NominalModel | None = None, settle_s: float = 1.0, speed_rad_s: float = 0.3,
                     refine_gravity: bool = True, progress: Callable[[str], None] | None = None) -> WristCalibration:
    """Zero, hung-mass fit (eq. 2-4) and, if ``payload`` is given, its identification, on an active ``robot``.

    ``design`` defaults to :func:`commissioning_design`; a design that would
    load a joint past :data:`MAX_HUNG_TORQUE_FRACTION` of its rating is refused
    before anything moves. ``source``/``detail`` are the
    result's provenance (``hardware`` or ``emulator``, and the link).
    """
    model = model or default_model()
    design = design or commissioning_design()
    qs = design.joint_vectors()
    for q in qs:
        check_joint_vector(model, q)
    kin = Kinematics(model)
    check_design_torques(design, kin)
    say = progress or (lambda text: None)
    mover = JointMover(robot, model, speed_rad_s)

    def change_jaws(action: Callable[[], None]) -> None:
        robot.deactivate()  # valves closed, solenoid off: the joints are locked while a person works
        action()
        robot.activate()
        mover.begin()

    mover.begin()
    mover.away(qs[0], settle_s)  # clear of the fixture before anything is hung
    change_jaws(operator.clear)
    per = max(2, design.zero_readings // len(qs))
    bridges = []
    for q in qs:
        mover.move(q, settle_s)
        bridges.append(mover.readings(per)[0])
    zero = ZeroReference.from_readings(np.vstack(bridges))
    say(f"zero from {len(qs) * per} unloaded readings")
    samples: list[HungMassSample] = []
    for m, point in design.hangings():
        change_jaws(lambda: operator.hang(m, point))
        for pose, q in enumerate(qs):
            mover.move(q, settle_s)
            b, q_meas = mover.readings(design.readings_per_sample)
            samples.append(hung_mass_sample(b, q_meas, m, point, zero, kin, pose))
        say(f"{m:g} kg at {point} m: {len(qs)} orientations")
    change_jaws(operator.clear)
    cal = fit_wrist_calibration(samples, zero, refine_gravity=refine_gravity)
    if payload is not None:
        change_jaws(lambda: operator.grip(payload))
        readings = []
        for o in PAYLOAD_ORIENTATIONS_DEG:
            mover.move(np.array([*design.arm_joints_rad, *np.radians(o)]), settle_s)
            readings.append(cal.read(mover.readings(200)[0]))
        cal = cal.with_payload(identify_payload(readings, name=payload))
        say(f"payload {payload}: {cal.payload.mass_kg:.2f} kg" if cal.payload else "")
    created = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return replace(cal, created=created, provenance=Provenance(source, detail))
