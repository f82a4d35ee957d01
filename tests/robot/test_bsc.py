"""Base Sensor Control: the eq. 3-7 torque estimate against pinocchio, the gains, and the closed loop."""

import inspect
import math

import numpy as np
import pinocchio as pin
import pytest

from autoinsert.robot import Kinematics, ModelError
from autoinsert.robot import bsc as bsc_module
from autoinsert.robot.bsc import BaseSensorControl, BSCGains, joint_axes_and_origins, joint_torques_from_base_wrench
from autoinsert.robot.interface import RobotState, ValveCommand
from autoinsert.robot.pi import JointPI
from sims.testbed import PybulletTestbed, TestbedConfig

Q_READY = np.array([0.0, -0.6, 2.0, -1.35, 0.0, 0.0])
Q_TWISTED = np.array([0.4, -0.3, 1.6, -0.9, 0.5, 0.7])
G = np.array([0.0, 0.0, -9.81])


@pytest.fixture(scope="module")
def kin() -> Kinematics:
    return Kinematics(payload="plate")


def _base_wrench(kin: Kinematics, q: np.ndarray, f_tool: np.ndarray | None = None) -> np.ndarray:
    """Static wrench the arm exerts on its base (pinocchio RNEA), optionally with a wrench on the tool.

    ``f_tool`` = [F; M]: acting on the arm at the tool point, base axes.
    """
    m, d = kin.pin_model, kin.data
    fext = [pin.Force.Zero() for _ in range(m.njoints)]
    if f_tool is not None:
        p = kin.frame_pose(q, "tool").position_m
        f_world = pin.Force(f_tool[:3], f_tool[3:] + np.cross(p, f_tool[:3]))
        pin.forwardKinematics(m, d, q)
        fext[6] = d.oMi[6].actInv(f_world)
    pin.rnea(m, d, q, np.zeros(m.nv), np.zeros(m.nv), fext)
    w = -d.oMi[1].act(d.f[1])
    return np.concatenate([w.linear, w.angular])


# ---------------------------------------------------------------- the estimate (pure numpy)
def test_estimate_by_hand():
    """Two joints, wrenches whose moments are worked out on paper."""
    origins = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.5]])
    axes = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    # A pure base moment: only the joint whose axis it lies along carries it (with the holding sign).
    np.testing.assert_allclose(joint_torques_from_base_wrench([0, 0, 0, 0, 0, 5.0], origins, axes), [-5.0, 0.0])
    # 100 N down, applied 2 m out along x (moment about the base origin p x F = (0, 200, 0)):
    # about joint 2 at x = 1 m the lever is 1 m, so the joint holds -(1 m x -100 N) . y = -100 Nm.
    F = np.array([0.0, 0.0, -100.0])
    w = np.concatenate([F, np.cross([2.0, 0.0, 0.0], F)])
    np.testing.assert_allclose(joint_torques_from_base_wrench(w, origins, axes), [0.0, -100.0])


def test_estimate_refuses_bad_shapes():
    with pytest.raises(ValueError, match="wrench: expected 6"):
        joint_torques_from_base_wrench(np.zeros(5), np.zeros((6, 3)), np.zeros((6, 3)))
    with pytest.raises(ValueError, match="matching n x 3"):
        joint_torques_from_base_wrench(np.zeros(6), np.zeros((6, 3)), np.zeros((5, 3)))


def test_axes_and_origins_are_the_pinocchio_joint_frames(kin):
    """Origins are the joint placements; axes the angular columns of pinocchio's world Jacobian."""
    origins, axes = joint_axes_and_origins(kin, Q_TWISTED)
    m, d = kin.pin_model, kin.data
    pin.computeJointJacobians(m, d, Q_TWISTED)
    J = pin.getJointJacobian(m, d, 6, pin.ReferenceFrame.WORLD)
    for i in range(1, 7):
        np.testing.assert_allclose(origins[i - 1], d.oMi[i].translation, atol=1e-12)
    np.testing.assert_allclose(axes, J[3:].T, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0)


@pytest.mark.parametrize("q", [Q_READY, Q_TWISTED], ids=["ready", "twisted"])
def test_static_estimate_is_gravity_torque_plus_the_inboard_links(kin, q):
    """At rest: joint 1 (vertical axis) carries no gravity torque; joint i carries pinocchio's g_i
    plus the moment of the links inboard of it about its axis (which the constant-gravity reference removes)."""
    origins, axes = joint_axes_and_origins(kin, q)
    tau_hat = joint_torques_from_base_wrench(_base_wrench(kin, q), origins, axes)
    g = kin.gravity_torque(q)
    assert tau_hat[0] == pytest.approx(0.0, abs=1e-9) and g[0] == pytest.approx(0.0, abs=1e-9)
    kin.update(q)
    m, d = kin.pin_model, kin.data
    for i in range(1, 7):
        inboard = 0.0
        for k in range(1, i):  # bodies carried by joints 1 .. i-1 only
            com = d.oMi[k].act(m.inertias[k].lever)
            inboard += -axes[i - 1] @ np.cross(com - origins[i - 1], m.inertias[k].mass * G)
        assert tau_hat[i - 1] == pytest.approx(g[i - 1] + inboard, abs=1e-6), f"joint {i}"
    assert abs(g[1]) > 100.0  # a real check: the shoulder carries hundreds of Nm


@pytest.mark.parametrize("q", [Q_READY, Q_TWISTED], ids=["ready", "twisted"])
def test_estimate_of_a_tool_wrench_is_minus_j_transpose(kin, q):
    """A wrench on the tool, the arm's own weight subtracted: the estimate is the holding torque -J^T W."""
    w_tool = np.array([40.0, -25.0, 120.0, 6.0, -3.0, 9.0])
    dW = _base_wrench(kin, q, w_tool) - _base_wrench(kin, q)
    origins, axes = joint_axes_and_origins(kin, q)
    tau_hat = joint_torques_from_base_wrench(dW, origins, axes)
    J = kin.jacobian(q, "tool")  # [v; w], base axes at the tool point
    np.testing.assert_allclose(tau_hat, -J.T @ w_tool, atol=1e-9)
    # and it is what pinocchio's RNEA says the joints carry
    fext = [pin.Force.Zero() for _ in range(kin.pin_model.njoints)]
    p = kin.frame_pose(q, "tool").position_m
    fext[6] = kin.data.oMi[6].actInv(pin.Force(w_tool[:3], w_tool[3:] + np.cross(p, w_tool[:3])))
    z = np.zeros(6)
    rnea = pin.rnea(kin.pin_model, kin.data, q, z, z, fext) - pin.rnea(kin.pin_model, kin.data, q, z, z)
    np.testing.assert_allclose(tau_hat, rnea, atol=1e-9)


# ---------------------------------------------------------------- gains and the controller's seams
def test_gains_validation_names_the_field_and_value():
    with pytest.raises(ModelError, match=r"BSCGains.kp_nm_per_rad: expected 6 values"):
        BSCGains(kp_nm_per_rad=(1.0, 2.0, 3.0))
    with pytest.raises(ModelError, match=r"BSCGains.kti_v_per_nm_s\[2\] \(joint 3\).*-0.5"):
        BSCGains(kti_v_per_nm_s=(1.0, 1.0, -0.5, 1.0, 1.0, 1.0))
    with pytest.raises(ModelError, match=r"BSCGains.estimate_weight\[5\] \(joint 6\).*nan"):
        BSCGains(estimate_weight=(1.0, 1.0, 1.0, 1.0, 1.0, float("nan")))
    with pytest.raises(ModelError, match=r"BSCGains.inner_integral_limit_v: expected 0..10 V, got 12"):
        BSCGains(inner_integral_limit_v=12)
    with pytest.raises(ModelError, match=r"BSCGains.hold_band_rad: .*-0.001"):
        BSCGains(hold_band_rad=-0.001)
    with pytest.raises(ModelError, match=r"period_s: expected a positive period"):
        BaseSensorControl(period_s=0.0)


def _state(q=Q_READY, wrench=(0.0, 0.0, -1000.0, 0.0, -700.0, 0.0)) -> RobotState:
    return RobotState(0.0, 0, np.asarray(q, float), np.asarray(wrench, float), np.zeros(8), True)


def _drive_through_the_seam(ctrl, q_des, ticks=3):
    """What every JointController user does: reset on a state, then step it; the valve voltages of each step."""
    ctrl.reset(_state())
    out = []
    for _ in range(ticks):
        cmd = ctrl.step(_state(), q_des)
        assert type(cmd) is ValveCommand and len(cmd.dac_v) == 6
        out.append(np.asarray(cmd.dac_v))
    return np.array(out)


@pytest.mark.parametrize("make", [BaseSensorControl, JointPI])
def test_either_controller_drives_only_the_joints_that_are_off_through_the_seam(make):
    step = 2 * math.pi / 4096
    v = _drive_through_the_seam(make(), Q_READY + np.array([0.0, 3 * step, 0.0, 0.0, 0.0, -3 * step]))
    assert np.all(v[:, [0, 2, 3, 4]] == 0.0)  # joints at their set-points: closed valves
    assert np.all(v[:, 1] > 0.0) and np.all(v[:, 5] < 0.0)  # the valve opens towards each error's sign
    assert np.all(np.diff(v[:, 1]) > 0.0)  # the integrators wind on while the error stays


def test_controller_seams():
    ctrl = BaseSensorControl()
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(_state(), Q_READY)
    with pytest.raises(ValueError, match="base wrench must be 6 finite"):
        ctrl.reset(_state(wrench=(0.0, 0.0, float("nan"), 0.0, 0.0, 0.0)))
    ctrl.reset(_state())
    with pytest.raises(ValueError, match="q_des_rad must be 6 finite"):
        ctrl.step(_state(), np.zeros(5))
    # Model-free: nothing of the simulator (friction, masses, hydraulics) in the controller.
    src = inspect.getsource(bsc_module)
    assert "sims" not in src.replace("simulator", "") and "friction_params" not in src.lower()


def test_at_the_reference_nothing_moves_the_valves_and_a_reset_is_bumpless():
    ctrl = BaseSensorControl()
    s = _state()
    ctrl.reset(s)
    assert np.all(np.asarray(ctrl.step(s, Q_READY).dac_v) == 0.0)  # no error, no torque change
    # An error drives the valve; the estimate of the unchanged wrench stays zero.
    step = 2 * math.pi / 4096
    v = None
    for _ in range(20):
        v = np.asarray(ctrl.step(s, Q_READY + 3 * step).dac_v)
    assert np.all(v > 0) and np.allclose(ctrl.torque_estimate_nm, 0.0)
    # A reset while holding keeps the held voltage (the integrator) instead of dropping the arm.
    ctrl.reset(s)
    v_after = np.asarray(ctrl.step(s, Q_READY).dac_v)
    np.testing.assert_allclose(v_after, ctrl._inner_i)
    assert np.all(v_after > 0)


# ---------------------------------------------------------------- closed loop on the pybullet testbed
def _returns(make, n: int = 4, amp_deg: float = 5.0, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """True tool positions [m] and final resolver errors [counts] after ``n`` returns to the start pose."""
    with PybulletTestbed(TestbedConfig(receptacle=None, seed=seed)) as tb:
        tb.configure()
        tb.activate()
        s = tb.read()
        ctrl = make()
        ctrl.reset(s)
        q_ref = s.q_rad.copy()
        rng = np.random.default_rng(seed)

        def go(q0, q1, ramp_ticks, hold_ticks):
            nonlocal s
            for k in range(1, ramp_ticks + hold_ticks + 1):
                tb.write(ctrl.step(s, q0 + (q1 - q0) * min(1.0, k / ramp_ticks)))
                s = tb.read()

        go(q_ref, q_ref, 1, 150)
        points, counts = [], []
        for _ in range(n):
            q_away = q_ref + np.radians(rng.uniform(-amp_deg, amp_deg, 6))
            go(q_ref, q_away, 60, 40)
            go(q_away, q_ref, 60, 200)
            points.append(tb.truth().tool_pose[:3, 3].copy())
            counts.append((q_ref - s.q_rad) / tb.model.resolver_step_rad)
        return np.array(points), np.array(counts)


@pytest.fixture(scope="module")
def returns_pi():
    return _returns(JointPI)


@pytest.fixture(scope="module")
def returns_bsc():
    return _returns(BaseSensorControl)


def test_bsc_returns_to_the_target_count_where_pi_sticks(returns_pi, returns_bsc):
    """Joints 1-3 (which place the tool) end on their target count under BSC; PI is left counts away."""
    _, c_pi = returns_pi
    _, c_bsc = returns_bsc
    assert np.max(np.abs(c_bsc[:, :3])) <= 1.0 + 1e-9
    assert np.mean(np.abs(c_pi[:, :3])) > 2.0 * np.mean(np.abs(c_bsc[:, :3])) + 1.0


def test_bsc_repeatability_beats_pi_on_the_true_tool_position(returns_pi, returns_bsc):
    def scatter_mm(p):
        return 1000.0 * float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))

    pi_mm, bsc_mm = scatter_mm(returns_pi[0]), scatter_mm(returns_bsc[0])
    assert bsc_mm < 2.5, f"BSC scatter {bsc_mm:.2f} mm"
    assert pi_mm > 3.0 * bsc_mm, f"PI {pi_mm:.2f} mm vs BSC {bsc_mm:.2f} mm"
