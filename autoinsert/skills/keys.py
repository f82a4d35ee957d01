"""The blackboard the skills, the guards and the sensing handler share: its namespace and keys."""

from __future__ import annotations

__all__ = ["KEYS", "NAMESPACE"]

NAMESPACE = "/insertion"


class KEYS:
    """Blackboard keys (under :data:`NAMESPACE`)."""

    SAMPLE = "sample"  # the latest ArmSample
    T_S = "t_s"  # simulated (or hardware) time of the latest sample
    WRENCH = "wrench_tool"  # averaged contact wrench, tool axes about the tool origin
    FORCE_N = "force_n"  # magnitude of the averaged contact force
    PEAK_FORCE_N = "peak_force_n"  # the largest averaged force so far
    CONTACT = "contact"  # the latest ContactEstimate (perception)
    BELIEF = "belief"  # believed receptacle pose (4x4, base frame)
    COMMAND = "command"  # last commanded tool pose
    PHASE = "phase"  # what the active skill is doing, in words
    FAILURE = "failure_mode"  # the word a failing skill or guard leaves (hung, lost_contact, ...)
    SENSOR_OK = "sensor_ok"  # the sanity handler's verdict
    WORKSPACE_OK = "workspace_ok"  # False once the arm refused a commanded pose
