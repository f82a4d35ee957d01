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
imported lazily, so importing this module costs nothing. The same procedure on
the real arm (or the VME emulator) is :mod:`autoinsert.perception.hung_mass`.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from autoinsert.perception.hung_mass import (
    ARM_JOINTS_RAD,
    DEFAULT_ORIENTATIONS_DEG,
    PAYLOAD_ORIENTATIONS_DEG,
    HungMassDesign,
    hung_mass_sample,
)
from autoinsert.perception.wrist import (
    HungMassSample,
    PayloadModel,
    WristCalibration,
    ZeroReference,
    fit_wrist_calibration,
    identify_payload,
)

__all__ = [
    "HungMassDesign",
    "zero_experiment",
    "hung_mass_experiment",
    "payload_experiment",
    "calibrate_wrist",
    "DEFAULT_ORIENTATIONS_DEG",
    "PAYLOAD_ORIENTATIONS_DEG",
]

def _testbed(config: Any, payload: Any) -> Any:
    from dataclasses import replace

    from .testbed import PybulletTestbed

    tb = PybulletTestbed(replace(config, payload=payload, receptacle=None))
    tb.configure()
    return tb


def _readings(tb: Any, q: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` bridge readings at true angles ``q`` (arm posed and at rest) and the resolver angles."""
    states = [tb.place(q) for _ in range(n)]
    return np.array([s.wrist_bridges_v for s in states]), states[-1].q_rad


def _config(config: Any | None, seed: int) -> Any:
    from dataclasses import replace

    from .testbed import TestbedConfig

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
    qs = design.joint_vectors()
    samples: list[HungMassSample] = []
    for k, (m, p) in enumerate(design.hangings(), start=1):
        inertia = np.eye(3) * m * 1e-3
        body = PayloadBody(f"hung_{m:g}kg_{k}", float(m), p, tuple(map(tuple, inertia.tolist())))  # type: ignore[arg-type]
        tb = _testbed(cfg, body)
        try:
            for pose, q in enumerate(qs):
                bridges, q_meas = _readings(tb, q, design.readings_per_sample)
                samples.append(hung_mass_sample(bridges, q_meas, m, p, zero, kin, pose))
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

    from autoinsert.provenance import Provenance

    return replace(cal, created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                   provenance=Provenance("testbed", f"hung-mass experiment on the pybullet testbed, seed {seed}"))
