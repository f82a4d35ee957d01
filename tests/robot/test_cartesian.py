"""The position layer: slew limiting, refusal before motion, tracking on the testbed."""

import numpy as np
import pinocchio as pin
import pytest

from autoinsert.robot import ModelError
from autoinsert.robot.arm import TargetError
from autoinsert.robot.cartesian import PositionLayer, SlewLimits, make_controller, slew_step
from autoinsert.robot.ik import rpy_matrix
from sims.testbed import PybulletTestbed, TestbedConfig


def _pose(xyz, rpy_deg=(0, 0, 0)):
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(*np.radians(rpy_deg))
    T[:3, 3] = xyz
    return T


def test_slew_step_respects_both_limits_and_arrives():
    a, b = _pose([0, 0, 0]), _pose([0.3, -0.4, 0.0], (0, 0, 30))
    step = slew_step(a, b, 0.01, 0.02)
    assert np.linalg.norm(step[:3, 3]) <= 0.01 + 1e-12
    assert np.linalg.norm(pin.log3(step[:3, :3])) <= 0.02 + 1e-12
    # translation and rotation advance by the same fraction: a straight line in SE(3) set-point space
    frac = np.linalg.norm(step[:3, 3]) / 0.5
    assert np.linalg.norm(pin.log3(step[:3, :3])) == pytest.approx(frac * np.radians(30), rel=1e-9)
    T = a
    for _ in range(100):
        T = slew_step(T, b, 0.01, 0.02)
    np.testing.assert_allclose(T, b, atol=1e-12)


def test_slew_limits_and_controller_names_are_validated():
    with pytest.raises(ModelError, match="SlewLimits.linear_m_s: must be a finite number > 0, got -1"):
        SlewLimits(linear_m_s=-1)
    with pytest.raises(ModelError, match="unknown controller 'pid'; known controllers: pi, bsc, bsc\\+gec"):
        make_controller("pid", 0.01, None)


@pytest.fixture()
def layer():
    tb = PybulletTestbed(TestbedConfig(receptacle=None))
    tb.configure()
    tb.activate()
    pl = PositionLayer(tb, "pi", payload="plate")
    pl.start()
    yield pl
    tb.shutdown()


def test_unreachable_target_is_refused_before_any_motion(layer):
    tick = layer.state.tick
    with pytest.raises(TargetError, match="out of reach"):
        layer.command(_pose([3.0, 0.0, 0.0]))
    with pytest.raises(TargetError, match="finite 4x4"):
        layer.command(np.full((4, 4), np.nan))
    assert layer.state.tick == tick


def test_pi_layer_tracks_its_belief(layer):
    target = _pose([1.30, 0.10, 0.10])
    layer.move(target, settle_s=2.0)
    believed = layer.tool_pose()[:3, 3]
    assert np.linalg.norm(believed - target[:3, 3]) < 0.015  # within the PI friction band
    true = layer.robot.truth().tool_pose[:3, 3]
    assert np.linalg.norm(true - target[:3, 3]) > 0.015  # uncorrected: the hidden errors show


def test_bsc_gec_needs_a_calibration():
    tb = PybulletTestbed(TestbedConfig(receptacle=None))
    with pytest.raises(ModelError, match="needs a GEC calibration"):
        PositionLayer(tb, "bsc+gec")


def test_a_set_point_out_of_reach_mid_motion_holds_and_says_why(layer):
    """A displaced set-point beyond the reach (what an admittance or a path across a limit can ask) is not an
    exception from tick(): the layer holds the last reachable set-point, and refusal names the cause."""
    start_q = layer._q_cmd.copy()
    far = np.eye(4)
    far[0, 3] = 3.0  # three metres along the tool's x axis: beyond the 1.94 m reach
    layer.displacement = far
    layer.tick()
    assert layer.refusal.startswith("target pose is out of reach: no joint solution within the limits")
    np.testing.assert_array_equal(layer._q_cmd, start_q)
    assert layer.at_goal()  # the goal became the held set-point
    layer.displacement = np.eye(4)
    layer.command(layer.tool_pose())
    assert layer.refusal == ""  # an accepted command clears it


def test_bsc_in_position_band_follows_the_resolver_resolution():
    from dataclasses import replace

    from autoinsert.robot.bsc import BSCGains
    from autoinsert.robot.cartesian import make_controller
    from autoinsert.robot.model import default_model

    twelve = make_controller("bsc", 0.01, default_model())
    assert twelve.gains == BSCGains()  # 12-bit resolvers: exactly the designed defaults
    sixteen = make_controller("bsc", 0.01, replace(default_model(), resolver_counts_per_rev=65536))
    assert sixteen.gains.hold_band_rad == pytest.approx(0.6 * 2 * np.pi / 65536)


def test_recentre_makes_where_the_arm_is_the_set_point_and_the_goal(layer):
    target = _pose([1.30, 0.10, 0.10])
    layer.command(target)
    for _ in range(20):  # on the way: the set-point is ahead of the arm
        layer.tick()
    layer.displacement = _pose([0.0, 0.0, -0.003])
    layer.recentre()
    assert layer.at_goal() and np.array_equal(layer.displacement, np.eye(4))
    np.testing.assert_allclose(layer._set, layer.tool_pose(), atol=1e-12)
