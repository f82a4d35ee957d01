"""Where simulation and measurement disagree: locate it, name the missing effect, add it to the model.

``autoinsert discrepancy LOG.csv --report REPORT.json --plots DIR [--model OVERLAY] [--write-model NEW_OVERLAY]``
(:mod:`.commands`) runs :func:`analyze` (:mod:`.workflow`) on a pose or wrench
log of docs/measurement_logs.md and writes the report, the figures
(:mod:`.plots`) and the model overlay (:mod:`.overlay`) that the robot model
and the pybullet testbed load (``sims.overlay``).
"""

from .overlay import (
    Effect,
    Overlay,
    OverlayError,
    apply_to_model,
    load_overlay,
    overlay_payload_body,
    reading_corrections,
    save_overlay,
    wrist_sensor_errors,
)
from .workflow import Result, analyze

__all__ = [
    "Effect",
    "Overlay",
    "OverlayError",
    "Result",
    "analyze",
    "apply_to_model",
    "load_overlay",
    "overlay_payload_body",
    "reading_corrections",
    "save_overlay",
    "wrist_sensor_errors",
]
