"""The discrepancy workflow's overlays as the pybullet testbed's configuration (the testbed side of it).

:func:`overlay_to_arm_errors` gives the true arm's :class:`~sims.true_arm.ArmErrors`
of an overlay's arm effects; :func:`testbed_config` builds a :class:`~sims.testbed.TestbedConfig`
whose arm, payload and wrist sensor carry the overlay's effects. The overlay
maths is :mod:`autoinsert.discrepancy.overlay`.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

import numpy as np

from autoinsert.discrepancy.overlay import (
    AXES,
    Effect,
    Overlay,
    OverlayError,
    effect_totals,
    overlay_payload_body,
    reading_corrections,
    wrist_sensor_errors,
)
from autoinsert.robot.model import NominalModel

__all__ = ["overlay_to_arm_errors", "testbed_config"]


def overlay_to_arm_errors(overlay: Overlay | Mapping | Iterable[Effect]):
    """The overlay's arm effects as the testbed's ``sims.true_arm.ArmErrors``.

    joint_offset (and joint_offset_sum, on joint 4), link_length,
    joint_compliance, base_tilt and tool_offset. Payload and wrist-sensor
    effects are not arm errors: see :func:`overlay_payload_body` and
    :func:`wrist_sensor_errors`.
    """
    from .true_arm import ArmErrors

    tot = effect_totals(overlay)
    corr = reading_corrections(tot)
    link = np.zeros(6)
    tilt = [0.0, 0.0]
    tool = [0.0, 0.0, 0.0]
    for (eid, where, _), v in tot.items():
        if eid == "link_length":
            link[where - 1] += v
        elif eid == "base_tilt":
            tilt["xy".index(where)] += v
        elif eid == "tool_offset":
            tool[AXES.index(where)] += v
    if np.any(corr.joint_compliance_rad_per_nm < 0):
        bad = [i + 1 for i in np.flatnonzero(corr.joint_compliance_rad_per_nm < 0)]
        raise OverlayError(f"joint_compliance of joint(s) {bad} is negative; the testbed's arm takes only compliance >= 0")
    return ArmErrors(
        joint_offset_rad=tuple(map(float, corr.joint_offset_rad)),
        link_length_m=tuple(map(float, link)),
        joint_compliance_rad_per_nm=tuple(map(float, corr.joint_compliance_rad_per_nm)),
        base_tilt_rad=(float(tilt[0]), float(tilt[1])),
        tool_offset_m=(float(tool[0]), float(tool[1]), float(tool[2])),
    )


def testbed_config(overlay: Overlay | Mapping | Iterable[Effect], payload: str = "plate",
                   nominal: NominalModel | None = None, **kwargs: Any):
    """A ``sims.testbed.TestbedConfig`` whose true arm and payload carry the overlay's effects.

    The wrist sensor's bias and rotation (:func:`wrist_sensor_errors`) are
    passed as ``wrist_errors=(bias, rotation_vector)`` when ``TestbedConfig``
    has that field (the testbed applies them to the wrench its sensor reads);
    otherwise they are not part of the configuration.
    """
    import dataclasses

    from .testbed import TestbedConfig

    from autoinsert.robot.model import default_model

    nominal = nominal or default_model()
    tot = effect_totals(overlay)
    touches = any(k[0] in ("payload_mass", "payload_com") and k[2] in (None, payload) and v != 0 for k, v in tot.items())
    body = overlay_payload_body(nominal, tot, payload) if touches else payload  # else the testbed's own body
    if "wrist_errors" in {f.name for f in dataclasses.fields(TestbedConfig)} and "wrist_errors" not in kwargs:
        bias, rot = wrist_sensor_errors(tot)
        if np.any(bias) or np.any(rot):
            kwargs["wrist_errors"] = (tuple(map(float, bias)), tuple(map(float, rot)))
    return TestbedConfig(model=nominal, errors=overlay_to_arm_errors(tot), payload=body, **kwargs)


testbed_config.__test__ = False  # type: ignore[attr-defined]  # not a pytest test, whatever imports it
