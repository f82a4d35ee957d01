"""The sensed arm: the Cartesian seam over a robot interface, with the calibrations it is given."""

import numpy as np
import pytest

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.arm import TargetError
from autoinsert.robot.model import ModelError
from autoinsert.robot.sensed_arm import REFERENCE_READINGS, SensedArm
from sims.testbed import PybulletTestbed, TestbedConfig
from sims.testbed_arm import default_gec, default_wrist_calibration, start_joints


@pytest.fixture()
def arm():
    rec = ReceptacleGeometry()
    base = TestbedConfig(receptacle=rec, seed=3)
    tb = PybulletTestbed(TestbedConfig(receptacle=rec, seed=3, q0_rad=start_joints(base, rec)))
    tb.configure()
    tb.activate()
    yield SensedArm(tb, default_wrist_calibration(), default_gec())
    tb.shutdown()


def test_start_zeroes_the_wrist_in_free_space_after_its_reference_readings(arm):
    s = arm.start()
    assert s.tick == REFERENCE_READINGS + 1  # the first read, then the zero over that many free-space ticks
    assert np.all(np.abs(s.wrench_tool[:3]) < 4 * s.wrench_std[:3])  # nothing touches the plate: noise only
    assert s.faults == () and s.refused == ""


def test_it_goes_where_it_is_told_and_feels_the_floor(arm):
    s = arm.start()
    goal = s.tool_pose.copy()
    goal[2, 3] -= 0.01  # 10 mm down, still over the floor
    arm.command(goal)
    for _ in range(300):
        s = arm.tick()
    assert arm.at_goal()
    assert np.linalg.norm(s.tool_pose[:3, 3] - goal[:3, 3]) < 0.004  # believed pose at the resolver limit
    assert abs(s.wrench_tool[2]) < 20.0  # free space: gravity compensated with the identified plate
    true_drop = arm.robot.truth()  # (evaluation only) the plate really went down
    assert true_drop.plate_pose_in_receptacle[2, 3] < 0.06


def test_a_pose_out_of_reach_is_refused_before_any_motion(arm):
    s = arm.start()
    far = s.tool_pose.copy()
    far[0, 3] += 3.0
    with pytest.raises(TargetError, match="out of reach"):
        arm.command(far)
    assert arm.tick().tick == s.tick + 1


def test_calibrations_are_checked(arm):
    from dataclasses import replace

    with pytest.raises(ModelError, match="the wrist calibration carries no identified payload"):
        SensedArm(arm.robot, replace(default_wrist_calibration(), payload=None), default_gec())
    with pytest.raises(ModelError, match="controller 'bsc\\+gec' needs a GEC calibration"):
        SensedArm(arm.robot, default_wrist_calibration(), None)
