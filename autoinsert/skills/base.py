"""The common base of the insertion skills: handles from ``setup``, blackboard access, plate-pose helpers.

A skill never blocks: each ``update()`` looks at the latest sensing on the
blackboard, moves the arm's goal a little and returns RUNNING until its
contact condition holds. ``terminate()`` stops motion whenever a skill is
interrupted or fails (a guard, a timeout, a failure), so the strong arm never
keeps pushing on its own.
"""

from __future__ import annotations

import numpy as np
import py_trees
from py_trees.common import Access, Status

from ..fixture import ReceptacleGeometry
from ..robot.arm import ArmSample, CartesianArm
from ..robot.cartesian import TargetError
from .context import KEYS, NAMESPACE, InsertionParams, plate_pose_in, tool_target

__all__ = ["ArmSkill"]


class ArmSkill(py_trees.behaviour.Behaviour):
    """Base class: ``setup(arm=..., receptacle=..., params=...)`` hands over the hardware and geometry."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.arm: CartesianArm | None = None
        self.receptacle: ReceptacleGeometry | None = None
        self.params = InsertionParams()
        self.bb = self.attach_blackboard_client(name=name, namespace=NAMESPACE)
        for key in (KEYS.SAMPLE, KEYS.WRENCH, KEYS.T_S, KEYS.CONTACT):
            self.bb.register_key(key=key, access=Access.READ)
        for key in (KEYS.BELIEF, KEYS.COMMAND, KEYS.PHASE, KEYS.FAILURE, KEYS.WORKSPACE_OK):
            self.bb.register_key(key=key, access=Access.WRITE)

    def setup(self, **kwargs: object) -> None:
        arm = kwargs.get("arm")
        receptacle = kwargs.get("receptacle")
        if arm is None or receptacle is None:
            raise KeyError(f"{self.name}: setup() needs arm= and receptacle=")
        self.arm = arm  # type: ignore[assignment]
        self.receptacle = receptacle  # type: ignore[assignment]
        params = kwargs.get("params")
        if isinstance(params, InsertionParams):
            self.params = params

    # -- sensing ----------------------------------------------------------------------------
    @property
    def sample(self) -> ArmSample:
        return self.bb.get(KEYS.SAMPLE)

    @property
    def belief(self) -> np.ndarray:
        return self.bb.get(KEYS.BELIEF)

    def set_belief(self, B: np.ndarray) -> None:
        self.bb.set(KEYS.BELIEF, np.asarray(B, dtype=float).copy())

    def plate_pose(self) -> np.ndarray:
        """The plate pose the arm believes, in the believed receptacle frame."""
        assert self.receptacle is not None
        return plate_pose_in(self.belief, self.sample.tool_pose, self.receptacle)

    def force_B(self) -> np.ndarray:
        """Averaged contact force on the plate [N], in the believed receptacle axes."""
        w = self.bb.get(KEYS.WRENCH)
        R = self.belief[:3, :3].T @ self.sample.tool_pose[:3, :3]
        return R @ w[:3]

    def moment_B_about(self, point_B: np.ndarray) -> np.ndarray:
        """Averaged contact moment [Nm] about ``point_B`` (believed frame), in believed axes."""
        w = self.bb.get(KEYS.WRENCH)
        tool = self.sample.tool_pose
        R = self.belief[:3, :3].T @ tool[:3, :3]
        origin_B = (np.linalg.inv(self.belief) @ np.append(tool[:3, 3], 1.0))[:3]
        F, M = R @ w[:3], R @ w[3:]
        return M + np.cross(origin_B - point_B, F)

    # -- motion -----------------------------------------------------------------------------
    def command_plate(self, P_B: np.ndarray) -> None:
        """Send the arm towards the plate pose ``P_B`` (believed frame).

        A pose the arm refuses (outside the workspace or the joint limits) is
        not an exception here: the arm holds, and the workspace guard fails the tree.
        """
        assert self.arm is not None and self.receptacle is not None
        T = tool_target(self.belief, P_B, self.receptacle)
        try:
            self.arm.command(T)
        except TargetError as exc:
            self.arm.hold()
            self.bb.set(KEYS.WORKSPACE_OK, False)
            self.bb.set(KEYS.FAILURE, "fault")
            self.feedback_message = str(exc)
            return
        self.bb.set(KEYS.COMMAND, T)

    def phase(self, text: str) -> None:
        self.bb.set(KEYS.PHASE, f"{self.name}: {text}")

    def fail(self, mode: str, why: str) -> Status:
        """Leave ``mode`` (a failure word) and a reason on the blackboard and fail."""
        self.bb.set(KEYS.FAILURE, mode)
        self.feedback_message = why
        return Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        if new_status in (Status.INVALID, Status.FAILURE) and self.arm is not None:
            self.arm.hold()
