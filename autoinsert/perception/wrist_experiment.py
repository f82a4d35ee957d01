"""The wrist-sensor calibration experiments, run on the pybullet testbed.

Thesis 2.2.2: "various masses were hung at specific points on the
end-effector creating a known set of forces and moments". On the testbed a
hung mass is a :class:`~autoinsert.robot.urdf.PayloadBody` of that mass with
its centre at the hanging point (tool frame); the arm is posed (``place``) in
several wrist orientations and the eight bridge signals are averaged. What the
experiment knows: the masses, the hanging points on the end-effector (tool
frame), the resolver angles and the nominal model. It never reads the
simulator's hidden sensor calibration or its truth.

Three steps, each reusable on its own:

- :func:`zero_experiment`: unloaded readings -> :class:`ZeroReference`;
- :func:`hung_mass_experiment`: masses x points x orientations -> samples for
  :func:`~autoinsert.perception.wrist.fit_wrist_calibration`;
- :func:`payload_experiment`: the gripped plate in free space in several
  orientations -> :class:`PayloadModel` (mass and CoM in the sensor frame).

:func:`calibrate_wrist` runs all three (about a second). The simulator is
imported lazily, so importing this module costs nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .wrist import (
    HungMassSample,
    PayloadModel,
    WristCalibration,
    ZeroReference,
    average_readings,
    fit_wrist_calibration,
    identify_payload,
)

__all__ = [
    "HungMassDesign",
    "tool_in_sensor",
    "zero_experiment",
    "hung_mass_experiment",
    "payload_experiment",
    "calibrate_wrist",
    "DEFAULT_ORIENTATIONS_DEG",
    "PAYLOAD_ORIENTATIONS_DEG",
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

    def joint_vectors(self) -> np.ndarray:
        """The true joint angles [rad] at which the arm is posed, one row per orientation."""
        return np.array([[*self.arm_joints_rad, *np.radians(o)] for o in self.orientations_deg])


def tool_in_sensor(model: Any | None = None) -> np.ndarray:
    """4x4 nominal pose of the tool frame in the wrist-sensor frame (both fixed on the last link)."""
    from autoinsert.robot.kinematics import Kinematics

    kin = Kinematics(model)
    q = np.zeros(6)
    s = kin.frame_pose(q, "wrist_sensor")
    t = kin.frame_pose(q, "tool")
    T = np.eye(4)
    T[:3, :3] = s.rotation.T @ t.rotation
    T[:3, 3] = s.rotation.T @ (t.position_m - s.position_m)
    return T


def _testbed(config: Any, payload: Any) -> Any:
    from dataclasses import replace

    from sims.testbed import PybulletTestbed

    tb = PybulletTestbed(replace(config, payload=payload, receptacle=None))
    tb.configure()
    return tb


def _readings(tb: Any, q: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` bridge readings at true angles ``q`` (arm posed and at rest) and the resolver angles."""
    states = [tb.place(q) for _ in range(n)]
    return np.array([s.wrist_bridges_v for s in states]), states[-1].q_rad


def _config(config: Any | None, seed: int) -> Any:
    from dataclasses import replace

    from sims.testbed import TestbedConfig

    return replace(config or TestbedConfig(), seed=seed)


def zero_experiment(design: HungMassDesign | None = None, *, config: Any | None = None, seed: int = 11) -> ZeroReference:
    """Unloaded readings (nothing hung, no payload), spread over the design's poses."""
    design = design or HungMassDesign()
    cfg = _config(config, seed)
    from autoinsert.robot.urdf import PayloadBody

    tb = _testbed(cfg, PayloadBody("unloaded", 0.0, (0.0, 0.0, 0.0)))
    try:
        qs = design.joint_vectors()
        per = max(2, design.zero_readings // len(qs))
        bridges = np.vstack([_readings(tb, q, per)[0] for q in qs])
    finally:
        tb.shutdown()
    return ZeroReference.from_readings(bridges)


def hung_mass_experiment(
    zero: ZeroReference, design: HungMassDesign | None = None, *, config: Any | None = None, seed: int = 12
) -> list[HungMassSample]:
    """Every mass at every point in every orientation: zeroed, averaged samples for eq. 2-4.

    The believed gravity direction of each sample comes from the nominal
    kinematics at the resolver angles (the fit refines it).
    """
    from autoinsert.robot.kinematics import Kinematics
    from autoinsert.robot.urdf import PayloadBody

    design = design or HungMassDesign()
    cfg = _config(config, seed)
    kin = Kinematics(cfg.model)
    T_ts = tool_in_sensor(cfg.model)
    g = np.asarray(cfg.model.gravity_m_s2, dtype=float)
    g_dir = g / np.linalg.norm(g)
    qs = design.joint_vectors()
    samples: list[HungMassSample] = []
    k = 0
    for m in design.masses_kg:
        for p in design.points_tool_m:
            k += 1
            inertia = np.eye(3) * m * 1e-3
            body = PayloadBody(f"hung_{m:g}kg_{k}", float(m), tuple(float(x) for x in p),  # type: ignore[arg-type]
                               tuple(map(tuple, inertia.tolist())))  # type: ignore[arg-type]
            tb = _testbed(cfg, body)
            try:
                for pose, q in enumerate(qs):
                    bridges, q_meas = _readings(tb, q, design.readings_per_sample)
                    v, n = average_readings(bridges)
                    R = kin.frame_pose(q_meas, "wrist_sensor").rotation
                    samples.append(HungMassSample(
                        combination_v=v - zero.offset_v,
                        n_readings=n,
                        mass_kg=float(m),
                        point_sensor_m=T_ts[:3, :3] @ np.asarray(p) + T_ts[:3, 3],
                        gravity_dir_sensor=R.T @ g_dir,
                        pose=pose,
                    ))
            finally:
                tb.shutdown()
    return samples


def payload_experiment(
    calibration: WristCalibration,
    payload: Any = "plate",
    *,
    orientations_deg: Sequence[tuple[float, float, float]] = PAYLOAD_ORIENTATIONS_DEG,
    readings: int = 200,
    config: Any | None = None,
    seed: int = 13,
) -> PayloadModel:
    """Identify the gripped payload (mass, CoM in the sensor frame) from free-space readings."""
    cfg = _config(config, seed)
    name = payload if isinstance(payload, str) else payload.name
    tb = _testbed(cfg, payload)
    try:
        out = []
        for o in orientations_deg:
            q = np.array([*ARM_JOINTS_RAD, *np.radians(o)])
            bridges, _ = _readings(tb, q, readings)
            out.append(calibration.read(bridges))
    finally:
        tb.shutdown()
    return identify_payload(out, name=name)


def calibrate_wrist(
    design: HungMassDesign | None = None,
    *,
    config: Any | None = None,
    payload: Any | None = "plate",
    refine_gravity: bool = True,
    seed: int = 0,
) -> WristCalibration:
    """Zero, hung-mass fit (eq. 2-4) and, if ``payload`` is given, its identification; all on the testbed."""
    import datetime

    design = design or HungMassDesign()
    zero = zero_experiment(design, config=config, seed=seed * 3 + 11)
    samples = hung_mass_experiment(zero, design, config=config, seed=seed * 3 + 12)
    cal = fit_wrist_calibration(samples, zero, refine_gravity=refine_gravity)
    if payload is not None:
        cal = cal.with_payload(payload_experiment(cal, payload, config=config, seed=seed * 3 + 13))
    from dataclasses import replace

    return replace(cal, created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
