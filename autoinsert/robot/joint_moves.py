"""Joint-space moves through a robot interface, for the commissioning procedures.

The hung-mass calibration (:mod:`autoinsert.perception.hung_mass`) and the
theodolite measurement (:mod:`autoinsert.robot.theodolite`) drive the arm to
joint configurations, not Cartesian poses: :class:`JointMover` slews a joint
set-point at a fixed joint speed, holds it and reads the sensors while it
holds. A fault the robot reports stops the procedure (:class:`ArmFault`).

The joint controller is the legacy PI by default. These are gross moves
across the workspace, and the measurements need the arm at rest, not at a
precise place (the log records what the resolvers read). BSC assumes a
constant gravity wrench over a motion (thesis 3.2, fine motion) and is tuned
for the insertion; on the emulator, BSC moves between the theodolite design's
configurations drove the wrist into a runaway (joint 4 at 1.8 rad/s) that the
frozen-encoder monitor stopped, even with its references reset at every move.
"""

from __future__ import annotations

import numpy as np

from .cartesian import make_controller
from .interface import ArmFault, RobotInterface, RobotState
from .model import NominalModel

__all__ = ["JointMover", "LIMIT_MARGIN_RAD"]

#: how near a joint's limit a lift may go (the legacy PI overshoots by degrees under load; joint offsets add more)
LIMIT_MARGIN_RAD = 0.26


class JointMover:
    """Slews and holds the joints through the robot interface (``controller``: ``pi`` or ``bsc``), reading the
    sensors."""

    def __init__(self, robot: RobotInterface, model: NominalModel, speed_rad_s: float, controller: str = "pi") -> None:
        self.robot, self.model, self.speed = robot, model, speed_rad_s
        self.ctrl = make_controller(controller, robot.period_s, model)
        self.state: RobotState | None = None

    def begin(self) -> None:
        """(Re)start after an activation: the current pose and base wrench are the new references."""
        self.state = self.robot.read()
        self.ctrl.reset(self.state)
        self.q_set = self.state.q_rad.copy()

    def _tick(self) -> RobotState:
        assert self.state is not None
        if self.state.faults:
            detail = getattr(self.robot, "fault_detail", None)  # the VME robot says what it saw
            raise ArmFault(f"the arm reported {detail or ', '.join(self.state.faults)}; the procedure stopped")
        self.robot.write(self.ctrl.step(self.state, self.q_set))
        self.state = self.robot.read()
        return self.state

    def move(self, q_rad: np.ndarray, settle_s: float) -> None:
        """Slew the set-point to ``q_rad`` at the joint speed, then hold it ``settle_s``.

        The controller's references are taken afresh at the start of each move (BSC takes the gravity wrench
        as constant over a motion, which a gross move between configurations is not).
        """
        assert self.state is not None
        self.ctrl.reset(self.state)
        step = self.speed * self.robot.period_s
        while np.max(np.abs(q_rad - self.q_set)) > 1e-12:
            self.q_set = self.q_set + np.clip(q_rad - self.q_set, -step, step)
            self._tick()
        for _ in range(int(round(settle_s / self.robot.period_s))):
            self._tick()

    def away(self, q_rad: np.ndarray, settle_s: float, lift_rad: float = 0.4) -> None:
        """Go to ``q_rad`` from over the fixture without sweeping through it: the shoulder lifts the tool first
        (joint 2 up by ``lift_rad``, but no nearer than :data:`LIMIT_MARGIN_RAD` to its limit), the base turns to
        ``q_rad``'s heading, then every joint goes there."""
        assert self.state is not None
        up = self.q_set.copy()
        up[1] = max(up[1] - lift_rad, min(up[1], self.model.joints[1].lower_rad + LIMIT_MARGIN_RAD))
        self.move(up, 0.0)
        up[0] = q_rad[0]
        self.move(up, 0.0)
        self.move(np.asarray(q_rad, dtype=float), settle_s)

    def readings(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` bridge readings while holding, and the resolver angles of the last."""
        states = [self._tick() for _ in range(n)]
        return np.array([s.wrist_bridges_v for s in states]), states[-1].q_rad
