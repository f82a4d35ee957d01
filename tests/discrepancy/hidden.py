"""Logs with hidden effects, made through the testbed: a code path independent of the workflow's candidates.

Pose logs come from the simulated theodolite on the testbed's true arm
(``sims.theodolite.theodolite_log`` with ``ArmErrors``). Wrench logs pose the
testbed's true arm with a payload *body* of perturbed mass and CoM, take the
true sensor-frame wrench the testbed computes (``truth().wrist_wrench``), then
turn it by a sensor rotation (scipy), add a bias, an optional per-channel gain
(outside the vocabulary) and Gaussian noise of Table 2 sigma / 10. None of
this touches ``autoinsert.discrepancy``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from autoinsert.measurement_logs import PoseLog, WrenchLog
from autoinsert.robot.model import default_model
from autoinsert.robot.urdf import PayloadBody
from sims.testbed import PybulletTestbed, TestbedConfig
from sims.theodolite import sample_configurations, theodolite_log
from sims.true_arm import ArmErrors

__all__ = ["arm", "pose_log", "wrench_log", "WRENCH_RANGE_DEG"]

# Wrench logs: the wrist turned through its range so that gravity sweeps the sensor's axes.
WRENCH_RANGE_DEG = ((-60, 60), (-60, 20), (40, 130), (-85, 60), (-80, 80), (-170, 170))


def arm(**kw) -> ArmErrors:
    """ArmErrors with single entries given as ``joint_offset={3: 0.004}``, ``base_tilt=(0, 0.002)`` etc."""
    six = {"joint_offset": "joint_offset_rad", "link_length": "link_length_m",
           "joint_compliance": "joint_compliance_rad_per_nm", "cyclic_error": "cyclic_error_rad"}
    args = {}
    for k, v in kw.items():
        if k in six:
            vec = [0.0] * 6
            for j, val in v.items():
                vec[j - 1] = val
            args[six[k]] = tuple(vec)
        elif k == "base_tilt":
            args["base_tilt_rad"] = tuple(v)
        elif k == "tool_offset":
            args["tool_offset_m"] = tuple(v)
        else:
            raise KeyError(k)
    return ArmErrors(**args)


def pose_log(n: int = 400, *, errors: ArmErrors | None = None, payloads: Sequence[str] = ("empty", "plate", "heavy"),
             seed: int = 0) -> PoseLog:
    """Theodolite log of the testbed arm with ``errors`` (none by default)."""
    rng = np.random.default_rng(seed)
    q = sample_configurations(n, rng)
    names = [payloads[i % len(payloads)] for i in rng.permutation(n)]
    cfg = TestbedConfig(errors=errors or ArmErrors.none(), receptacle=None)
    return theodolite_log(q, names, config=cfg, seed=seed + 1)


def wrench_log(n: int = 400, *, payloads: Sequence[str] = ("heavy",), errors: ArmErrors | None = None,
               mass_delta: float = 0.0, com_delta: Sequence[float] = (0.0, 0.0, 0.0),
               bias: Sequence[float] = (0.0,) * 6, rotation: Sequence[float] = (0.0, 0.0, 0.0),
               gain: Sequence[float] | None = None, seed: int = 0, noise: bool = True) -> WrenchLog:
    """Static wrist-wrench log of the testbed arm holding perturbed payload bodies.

    ``rotation`` is the sensor's rotation vector in its own axes (the true
    sensor frame is the nominal one turned by it), ``gain`` a per-channel
    calibration gain (1 = none).
    """
    model = default_model()
    rng = np.random.default_rng(seed)
    lo, hi = np.radians(np.array(WRENCH_RANGE_DEG)).T
    q_true = rng.uniform(lo, hi, size=(n, 6))
    names = [payloads[i % len(payloads)] for i in rng.permutation(n)]
    q_read = np.empty((n, 6))
    w = np.empty((n, 6))
    for name in sorted(set(names)):
        spec = model.payload(name)
        mass = spec.mass_kg + mass_delta
        body = PayloadBody(name, mass, tuple(np.add(spec.com_in_tool_m, com_delta).tolist()),
                           tuple(map(tuple, (np.eye(3) * max(mass, 0.0) * 0.01).tolist())))
        cfg = TestbedConfig(errors=errors or ArmErrors.none(), payload=body, receptacle=None, noise=False)
        with PybulletTestbed(cfg) as tb:
            tb.configure()
            for i in (i for i, p in enumerate(names) if p == name):
                q_read[i] = tb.place(q_true[i]).q_rad
                w[i] = tb.truth().wrist_wrench
    R = Rotation.from_rotvec(np.asarray(rotation, dtype=float)).as_matrix()
    w = np.concatenate([w[:, :3] @ R, w[:, 3:] @ R], axis=1)  # rows: R^T f
    if gain is not None:
        w = w * np.asarray(gain, dtype=float)
    w = w + np.asarray(bias, dtype=float)
    if noise:
        w = w + rng.normal(0.0, 1.0, w.shape) * np.asarray(model.wrist_noise.stddev) / 10.0
    return WrenchLog(q_read, tuple(names), w)
