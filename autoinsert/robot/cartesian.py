"""The precise position layer: Cartesian tool-pose commands over the joint-level robot interface.

Each 10 ms tick, :meth:`PositionLayer.tick` moves a slew-limited set-point
towards the commanded tool pose, turns it into resolver targets (nominal
inverse kinematics, or GEC-corrected angles), lets the joint controller (legacy
PI or BSC) compute valve voltages, writes them and reads the next state.
``tick()`` never blocks beyond the robot's own ``read()`` (the tick boundary).

The skills do not command it directly: :class:`autoinsert.robot.sensed_arm.SensedArm`
puts it and the calibrated wrist sensor behind the Cartesian seam
(:class:`autoinsert.robot.arm.CartesianArm`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from .arm import TargetError
from .gec import GECModel, apply_twist
from .ik import IKError, solve_ik
from .interface import RobotInterface, RobotState, ValveCommand
from .joint_control import JointController
from .kinematics import JointLimitError, Kinematics
from .model import ModelError, NominalModel, default_model
from .pi import JointPI

__all__ = [
    "ControllerName",
    "CONTROLLERS",
    "SlewLimits",
    "PositionLayer",
    "make_controller",
    "slew_step",
]

ControllerName = str
_EYE4 = np.eye(4)
CONTROLLERS = ("pi", "bsc", "bsc+gec")


@dataclass(frozen=True)
class SlewLimits:
    """Set-point speed limits of the position layer."""

    linear_m_s: float = 0.05
    angular_rad_s: float = 0.10

    def __post_init__(self) -> None:
        for name in ("linear_m_s", "angular_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ModelError(f"SlewLimits.{name}: must be a finite number > 0, got {v!r}")


def slew_step(current: np.ndarray, goal: np.ndarray, max_linear_m: float, max_angle_rad: float) -> np.ndarray:
    """Move the 4x4 ``current`` towards ``goal`` by at most the given translation and rotation."""
    if np.array_equal(current, goal):
        return np.array(current, dtype=float)  # holding: what the general path gives (a zero step), without it
    c = pin.SE3(current[:3, :3], current[:3, 3])
    g = pin.SE3(goal[:3, :3], goal[:3, 3])
    dp = g.translation - c.translation
    dist = float(np.linalg.norm(dp))
    rot = pin.log3(c.rotation.T @ g.rotation)
    ang = float(np.linalg.norm(rot))
    frac = 1.0
    if dist > max_linear_m:
        frac = min(frac, max_linear_m / dist)
    if ang > max_angle_rad:
        frac = min(frac, max_angle_rad / ang)
    out = np.eye(4)
    out[:3, 3] = c.translation + frac * dp
    out[:3, :3] = c.rotation @ pin.exp3(frac * rot)
    return out


def make_controller(name: ControllerName, period_s: float, model: NominalModel) -> JointController:
    """A joint controller by name; the error lists the known names."""
    if name == "pi":
        return JointPI(period_s=period_s)
    if name in ("bsc", "bsc+gec"):
        from .bsc import BSCGains, BaseSensorControl

        # the in-position band is six tenths of a count of the model's resolvers (12-bit: the BSCGains default)
        return BaseSensorControl(BSCGains(hold_band_rad=0.6 * model.resolver_step_rad), model=model, period_s=period_s)
    raise ModelError(f"unknown controller {name!r}; known controllers: {', '.join(CONTROLLERS)}")


class PositionLayer:
    """Cartesian control of the tool over a :class:`RobotInterface` (PI, BSC or BSC+GEC)."""

    def __init__(
        self,
        robot: RobotInterface,
        controller: ControllerName = "bsc+gec",
        *,
        gec: GECModel | None = None,
        payload: str = "plate",
        model: NominalModel | None = None,
        slew: SlewLimits | None = None,
    ) -> None:
        self.model = model or default_model()
        if controller == "bsc+gec" and gec is None:
            raise ModelError("controller 'bsc+gec' needs a GEC calibration (autoinsert calibrate gec ...)")
        self.robot = robot
        self.controller_name = controller
        self.controller = make_controller(controller, robot.period_s, self.model)
        self.gec = gec if controller == "bsc+gec" else None
        self.payload = payload
        self.kin = Kinematics(self.model, payload)
        self.slew = slew or SlewLimits()
        self.state: RobotState | None = None
        self._q_cmd: np.ndarray | None = None
        self._set: np.ndarray | None = None
        self._goal: np.ndarray | None = None
        self.displacement = np.eye(4)  # tool-frame displacement of the set-point (the admittance's offset)
        self.refusal = ""  # why the set-point last stopped short of its goal (a pose out of reach), or ""
        self._observers: list[Callable[[RobotState], None]] = []
        self.last_command: ValveCommand | None = None  # the valve voltages written on the last tick

    @property
    def period_s(self) -> float:
        return self.robot.period_s

    def start(self) -> RobotState:
        """Read the current state, hold it: the set-point and goal start where the tool is."""
        self.state = self.robot.read()
        self.controller.reset(self.state)
        self._q_cmd = self.state.q_rad.copy()
        self._set = self.tool_pose()
        self._goal = self._set.copy()
        return self.state

    def tool_pose(self) -> np.ndarray:
        """The tool pose the layer believes: nominal FK of the readings, plus the GEC correction (position, and
        orientation when the model was fitted on three targets per pose)."""
        assert self.state is not None, "call start() first"
        pose = self.kin.frame_pose(self.state.q_rad)
        T = np.eye(4)
        T[:3, :3] = pose.rotation
        T[:3, 3] = pose.position_m
        if self.gec is not None:
            return apply_twist(T, self.gec.predict_twist(self.state.q_rad, self.payload))
        return T

    def joints_for(self, target: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """Resolver targets that put the (predicted real) tool at ``target``; raises TargetError."""
        try:
            if self.gec is not None:
                return self.gec.corrected_joints(self.kin, target, seed, self.payload, iterations=2)
            return solve_ik(self.kin, target, seed).q_rad
        except (IKError, JointLimitError) as exc:
            raise TargetError(f"target pose is out of reach: {exc}") from None

    def check_target(self, target: np.ndarray) -> np.ndarray:
        """Refuse a goal outside the workspace or limits before any motion; returns its joint angles."""
        T = np.asarray(target, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise TargetError("target pose must be a finite 4x4 matrix")
        seed = self._q_cmd if self._q_cmd is not None else np.zeros(6)
        return self.joints_for(T, seed)

    def command(self, target: np.ndarray) -> None:
        self.check_target(target)
        self._goal = np.asarray(target, dtype=float).copy()
        self.refusal = ""

    def hold(self) -> None:
        self._goal = None if self._set is None else self._set.copy()

    def absorb_displacement(self) -> None:
        """Make the displaced set-point the set-point (and move the goal with it): the arm stays where the
        displacement put it when the displacement is then cleared (bumpless leaving of a compliant mode)."""
        if self._set is not None and self._goal is not None and not np.array_equal(self.displacement, _EYE4):
            self._set = self._set @ self.displacement
            self._goal = self._goal @ self.displacement
        self.displacement = np.eye(4)

    def recentre(self) -> None:
        """Make the measured tool pose the set-point and the goal (the displacement cleared): the joint loops
        then hold where the arm is, instead of winding up towards a set-point a surface keeps it from."""
        self._set = self.tool_pose()
        self._goal = self._set.copy()
        self.displacement = np.eye(4)

    def at_goal(self, tol_m: float = 1e-6) -> bool:
        """Has the set-point reached the goal (the arm may still be settling)?"""
        assert self._set is not None and self._goal is not None
        return bool(np.linalg.norm(self._set[:3, 3] - self._goal[:3, 3]) < tol_m
                    and np.linalg.norm(pin.log3(self._set[:3, :3].T @ self._goal[:3, :3])) < 1e-6)

    def tick(self) -> RobotState:
        """One control period: advance the set-point, control, write, read.

        A set-point on the way to an accepted goal can still be out of reach
        (the straight line to it crosses a joint limit, or the GEC-corrected aim
        lies just beyond one): the set-point then stays at the last reachable
        pose, the goal becomes it, and :attr:`refusal` says why, so that what
        commanded the goal can tell (the tick itself never raises for it).
        """
        assert self.state is not None and self._set is not None and self._goal is not None, "call start() first"
        dt = self.period_s
        new_set = slew_step(self._set, self._goal, self.slew.linear_m_s * dt, self.slew.angular_rad_s * dt)
        try:
            self._q_cmd = self._joints_for_set_point(new_set)
            self._set = new_set
        except IKError as exc:
            self._goal = self._set.copy()
            self.refusal = f"target pose is out of reach: {exc}"
        self.last_command = self.controller.step(self.state, self._q_cmd)
        self.robot.write(self.last_command)
        self.state = self.robot.read()
        for obs in self._observers:
            obs(self.state)
        return self.state

    def _joints_for_set_point(self, set_point: np.ndarray) -> np.ndarray:
        """Resolver targets for ``set_point`` (displaced by :attr:`displacement`), one GEC fixed-point step from
        the last ones: the correction converges as the set-point moves slowly."""
        assert self._q_cmd is not None
        aim = set_point if np.array_equal(self.displacement, _EYE4) else set_point @ self.displacement
        if self.gec is not None:
            aim = apply_twist(aim, -self.gec.predict_twist(self._q_cmd, self.payload))
        return solve_ik(self.kin, aim, self._q_cmd).q_rad

    def move(self, target: np.ndarray, settle_s: float = 2.0, timeout_s: float = 60.0) -> RobotState:
        """Blocking convenience for scripts and the CLI: go to ``target``, then dwell ``settle_s``."""
        self.command(target)
        t = 0.0
        while not self.at_goal() and t < timeout_s:
            self.tick()
            t += self.period_s
        for _ in range(int(round(settle_s / self.period_s))):
            self.tick()
        assert self.state is not None
        return self.state
