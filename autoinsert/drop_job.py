"""The position-control drop: lower the gripped plate straight into the receptacle.

This is the testbed's main job before any insertion tree exists: the legacy PI
controller follows a slew-limited straight line (nominal inverse kinematics
every tick) from the hover pose to the nominal seated pose, holds, and the
simulator's truth judges the result. With 1 mm clearance the yaw must be below
about 1 mrad, finer than one resolver count on joint 1, so a pure position
drop is expected to hang on a rail as often as it seats: contact must do the
aligning (the later insertion trees).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .fixture import ReceptacleGeometry, seat_check
from .robot.ik import solve_ik
from .robot.interface import RobotInterface
from .robot.kinematics import Kinematics
from .robot.pi import JointPI

__all__ = ["DropOutcome", "seated_tool_pose", "run_drop"]


@dataclass(frozen=True)
class DropOutcome:
    seated: bool
    outcome: str
    detail: str
    lower_face_height_mm: float
    outside_rails_mm: float
    plate_yaw_mrad: float
    peak_contact_force_n: float
    sim_time_s: float
    wall_time_s: float
    ticks: int

    def as_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


def seated_tool_pose(receptacle: ReceptacleGeometry) -> np.ndarray:
    """Where the tool is (4x4, base frame) when the plate sits centred on the receptacle floor."""
    T = np.eye(4)
    T[:3, 3] = receptacle.plate.tool_origin_in_plate()
    return receptacle.pose_in_base() @ T


def _line(start: np.ndarray, goal: np.ndarray, speed_m_s: float, period_s: float) -> list[np.ndarray]:
    n = max(1, int(np.ceil(np.linalg.norm(goal[:3, 3] - start[:3, 3]) / (speed_m_s * period_s))))
    out = []
    for k in range(1, n + 1):
        T = goal.copy()
        T[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * k / n
        out.append(T)
    return out


def run_drop(robot: RobotInterface, receptacle: ReceptacleGeometry, truth: object, *, press_m: float = 0.003,
             speed_m_s: float = 0.01, hold_s: float = 1.0) -> DropOutcome:
    """Drive ``robot`` from its current pose down to the seated pose and judge it with ``truth()``.

    ``truth`` is the simulator's ground-truth callable; the controller itself
    only uses ``robot.read()``: resolver angles and the nominal model.
    """
    wall0 = time.perf_counter()
    kin = Kinematics(payload="plate")
    pi = JointPI(period_s=robot.period_s)
    state = robot.read()
    q_cmd = state.q_rad.copy()
    start = kin.frame_pose(q_cmd).rotation, kin.frame_pose(q_cmd).position_m
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = start
    goal = seated_tool_pose(receptacle)
    goal[2, 3] -= press_m
    hover = goal.copy()
    hover[2, 3] = T0[2, 3]
    path = _line(T0, hover, speed_m_s, robot.period_s) + _line(hover, goal, speed_m_s, robot.period_s)
    path += [goal] * int(hold_s / robot.period_s)
    peak = 0.0
    for T in path:
        q_cmd = solve_ik(kin, T, q_cmd).q_rad
        robot.write(pi.step(state.q_rad, q_cmd))
        state = robot.read()
        tr = truth()  # type: ignore[operator]
        peak = max(peak, float(np.linalg.norm(tr.contact_wrench_tool[:3])))
    tr = truth()  # type: ignore[operator]
    check = seat_check(tr.plate_pose_in_receptacle, receptacle)
    outcome = "seated" if check.seated else ("hung" if check.max_height_above_floor_m > 0.002 else "not_seated")
    return DropOutcome(
        seated=check.seated,
        outcome=outcome,
        detail=check.detail,
        lower_face_height_mm=check.max_height_above_floor_m * 1e3,
        outside_rails_mm=check.max_xy_outside_m * 1e3,
        plate_yaw_mrad=check.yaw_rad * 1e3,
        peak_contact_force_n=peak,
        sim_time_s=state.t_s,
        wall_time_s=time.perf_counter() - wall0,
        ticks=state.tick,
    )
