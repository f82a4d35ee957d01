"""The pybullet testbed behind the robot interface: lifecycle, sensors, contacts, bad input."""

import math

import numpy as np
import pinocchio as pin
import pytest

from autoinsert.robot import Kinematics, ModelError
from autoinsert.robot.interface import Lifecycle, LifecycleError, ValveCommand
from autoinsert.robot.pi import JointPI
from sims.sensors import combination_matrix
from sims.testbed import PybulletTestbed, TestbedConfig
from sims.true_arm import ArmErrors


def _testbed(**kw) -> PybulletTestbed:
    """A configured testbed; a perfect arm unless ``errors`` is given, so known answers stay exact."""
    kw.setdefault("errors", ArmErrors.none())
    tb = PybulletTestbed(TestbedConfig(**kw))
    tb.configure()
    return tb


def test_lifecycle_and_simulated_time():
    tb = PybulletTestbed()
    assert tb.lifecycle is Lifecycle.UNCONFIGURED
    with pytest.raises(LifecycleError, match="read\\(\\) needs state"):
        tb.read()
    tb.configure()
    with pytest.raises(LifecycleError, match="write\\(\\) needs state active"):
        tb.write(ValveCommand.zero())
    with pytest.raises(LifecycleError, match="cannot deactivate from state 'inactive'"):
        tb.deactivate()
    states = [tb.read() for _ in range(3)]
    assert [s.t_s for s in states] == pytest.approx([0.01, 0.02, 0.03])
    assert [s.tick for s in states] == [1, 2, 3]
    tb.activate()
    tb.write(ValveCommand.zero())
    tb.error("test fault")
    assert tb.lifecycle is Lifecycle.ERROR and tb.error_reason == "test fault"
    assert tb.read().hydraulics_on is False
    tb.configure()
    assert tb.lifecycle is Lifecycle.INACTIVE and tb.error_reason is None
    tb.shutdown()
    assert tb.lifecycle is Lifecycle.FINALIZED


def test_inactive_arm_is_locked_and_resolvers_quantized():
    tb = _testbed()
    q0 = tb.truth().q_rad
    for _ in range(50):
        s = tb.read()
    np.testing.assert_allclose(tb.truth().q_rad, q0, atol=1e-5)
    counts = s.q_rad / (2 * math.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.max(np.abs(s.q_rad - q0)) <= math.pi / 4096 + 1e-12


def test_nan_and_out_of_range_commands_are_refused_and_change_nothing():
    a, b = _testbed(noise=False), _testbed(noise=False)
    for tb in (a, b):
        tb.activate()
        tb.write(ValveCommand.clipped([0, 1.0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"dac_v\[2\] \(joint 3\): not a finite number"):
        a.write(ValveCommand((0.0, 0.0, float("nan"), 0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"joint 5\): 12.0 V is outside \+-10 V"):
        a.write(ValveCommand((0.0, 0.0, 0.0, 0.0, 12.0, 0.0)))
    for _ in range(20):
        sa, sb = a.read(), b.read()
    np.testing.assert_array_equal(sa.q_rad, sb.q_rad)
    np.testing.assert_allclose(a.truth().q_rad, b.truth().q_rad, atol=1e-12)


def test_bad_config_names_the_field():
    with pytest.raises(ModelError, match="unknown payload 'anvil'; known payloads: empty, heavy, plate"):
        TestbedConfig(payload="anvil")
    with pytest.raises(ModelError, match="q0_rad: joint j4_wrist_pitch: 120.000 deg is outside"):
        TestbedConfig(q0_rad=tuple(np.radians([0, -40, 110, 120, 0, 0])))


def test_static_base_wrench_is_the_weight_of_the_arm_and_payload():
    tb = _testbed(noise=False, receptacle=None, payload="heavy")
    for _ in range(20):  # the check valves take up a few micro-radians of slack first
        s = tb.read()
    kin = Kinematics(payload=tb._payload)  # the same mass distribution, built independently of the sensor code
    q = tb.truth().q_rad
    com = pin.centerOfMass(kin.pin_model, kin.data, q)
    mass = sum(i.mass for i in kin.pin_model.inertias)
    weight = mass * np.array([0, 0, -9.81])
    np.testing.assert_allclose(s.base_wrench[:3], weight, atol=1e-3)
    np.testing.assert_allclose(s.base_wrench[3:], np.cross(com, weight), atol=1e-3)
    assert mass == pytest.approx(98.0 + 45.0)


def test_friction_does_not_show_in_the_base_wrench():
    """The actuator pushes joint 1 below its stiction: nothing moves, the base sees no torque about z."""
    tb = _testbed(noise=False, receptacle=None)
    tb.activate()
    stiction = tb._stiction[0]
    volts = 0.5 * stiction / (4.0 * 2169) / (8.30e-4 / 8e-3)  # half the stiction torque at stall
    q0 = tb.truth().q_rad.copy()
    for _ in range(30):
        tb.write(ValveCommand.clipped([volts, 0, 0, 0, 0, 0]))
        s = tb.read()
    assert abs(tb.truth().q_rad[0] - q0[0]) < 1e-6
    assert abs(s.base_wrench[5]) < 1e-2  # against 65 Nm pushed by the actuator


def test_wrist_bridges_are_linear_in_the_wrench_through_eq_2_2():
    """Without noise the combination vector K v is an affine function of the true wrench."""
    tb = _testbed(noise=False, receptacle=None)
    wm = tb._wrist
    K = combination_matrix()
    w1, w2 = np.array([10.0, -5, 30, 1, 2, -0.5]), np.array([-40.0, 15, 5, -2, 0.5, 1])
    c0, c1, c2 = (K @ wm.bridges(w, None) for w in (np.zeros(6), w1, w2))
    np.testing.assert_allclose(wm.calibration @ (c1 - c0), w1, atol=1e-9)
    np.testing.assert_allclose(wm.calibration @ (c2 - c0), w2, atol=1e-9)
    assert np.linalg.cond(wm.calibration - np.diag(np.diag(wm.calibration))) > 1  # coupled, not diagonal


def test_wrist_sensor_sees_the_plate_weight_in_its_own_axes():
    tb = _testbed(noise=False, receptacle=None)
    tb.read()
    tr = tb.truth()
    kin = Kinematics(payload="plate")
    R = kin.frame_pose(tr.q_rad, "wrist_sensor").rotation
    np.testing.assert_allclose(tr.wrist_wrench[:3], R.T @ np.array([0, 0, -18.0 * 9.81]), atol=1e-6)


def _press(tb: PybulletTestbed, depth_m: float, ticks: int = 300):
    """Hold the ready pose with PI but command the tool ``depth_m`` lower (into the fixture)."""
    from autoinsert.robot.ik import solve_ik

    kin = Kinematics(payload="plate")
    tb.activate()
    s = tb.read()
    T = np.eye(4)
    pose = kin.frame_pose(s.q_rad)
    T[:3, :3], T[:3, 3] = pose.rotation, pose.position_m - [0, 0, depth_m]
    q_goal = solve_ik(kin, T, s.q_rad).q_rad
    pi = JointPI()
    for k in range(ticks):
        q_cmd = s.q_rad + (q_goal - s.q_rad) * min(1.0, k / 100) if k < 100 else q_goal
        tb.write(pi.step(s.q_rad, q_cmd))
        s = tb.read()
    return s


def test_pressing_on_the_fixture_shows_in_base_and_wrist_sensors():
    tb = _testbed(noise=False)
    s = _press(tb, 0.04)
    tr = tb.truth()
    f_contact = tr.contact_wrench_tool[:3]
    assert np.linalg.norm(f_contact) > 50.0, "the plate should be pushing on the fixture"
    total = 116.0 * 9.81
    assert s.base_wrench[2] == pytest.approx(-total + f_contact[2], abs=0.05 * abs(f_contact[2]) + 5)
    kin = Kinematics(payload="plate")
    R = kin.frame_pose(tr.q_rad, "wrist_sensor").rotation
    expected = R.T @ (np.array([0, 0, -18.0 * 9.81]) + f_contact)
    np.testing.assert_allclose(tr.wrist_wrench[:3], expected, atol=1e-6)


def test_contact_force_under_a_position_held_arm_is_bounded_by_the_joint_torques():
    """Commanded 40 mm into the fixture, the arm can only push as hard as its torque limits allow.

    (Deeper, a joint reaches its mechanical stop, which takes any load, as on the real arm.)
    """
    tb = _testbed(noise=False)
    _press(tb, 0.04, ticks=400)
    tr = tb.truth()
    lo, hi = np.array(tb.model.lower_rad), np.array(tb.model.upper_rad)
    assert np.all(np.minimum(tr.q_rad - lo, hi - tr.q_rad) > np.radians(1)), "precondition: no joint on its stop"
    kin = Kinematics(payload=tb._payload)
    J = kin.jacobian(tr.q_rad, "tool")
    tau_contact = J.T @ tr.contact_wrench_tool
    tau_g = kin.gravity_torque(tr.q_rad)
    tmax = np.array([j.max_torque_nm for j in tb.model.joints])
    assert np.all(np.abs(tau_contact) <= tmax + np.abs(tau_g) + tb._stiction + 1e-6)
    # measured 594 N (noise off): hundreds of newtons for 40 mm of commanded intrusion, far from a crushing push
    assert 400.0 < np.linalg.norm(tr.contact_wrench_tool[:3]) < 800.0


def test_hidden_errors_reach_the_resolvers_but_not_the_interface():
    """The default testbed arm is imperfect: readings differ from the true angles by the hidden offsets."""
    tb = _testbed(errors=ArmErrors.testbed_default(), noise=False, receptacle=None)
    s = tb.read()
    diff = tb.truth().q_rad - s.q_rad
    assert np.max(np.abs(diff)) > np.radians(0.3)
    assert not hasattr(s, "q_true") and set(vars(s)) == {
        "t_s", "tick", "q_rad", "base_wrench", "wrist_bridges_v", "hydraulics_on", "faults"
    }


def test_place_teleports_only_an_inactive_arm():
    tb = _testbed(receptacle=None)
    q = np.radians([10, -30, 90, -40, 5, 20])
    s = tb.place(q)
    np.testing.assert_allclose(tb.truth().q_rad, q, atol=1e-12)
    assert np.max(np.abs(s.q_rad - q)) <= math.pi / 4096 + 1e-12
    tb.activate()
    with pytest.raises(LifecycleError, match="place\\(\\) needs state inactive"):
        tb.place(q)


def test_sixteen_bit_resolvers_read_in_finer_counts():
    from sims.testbed_arm import resolver_model

    model = resolver_model(16)
    assert model.resolver_counts_per_rev == 65536
    with PybulletTestbed(TestbedConfig(model=model, receptacle=None)) as tb:
        tb.configure()
        q = tb.place(np.array([0.1, -0.5, 1.9, -1.3, 0.2, 0.3])).q_rad
    counts = q / model.resolver_step_rad
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert not np.allclose(q / (2 * np.pi / 4096), np.round(q / (2 * np.pi / 4096)), atol=1e-3)


def test_resolver_bits_other_than_12_or_16_are_refused():
    from sims.testbed_arm import resolver_model

    with pytest.raises(ModelError, match="resolver_bits: expected one of 12, 16, got 14"):
        resolver_model(14)
