"""The arm's structure lumped at the grip: its maths against known values, and the testbed's plate on it."""

import numpy as np
import pytest

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot import ModelError
from sims.structure import TWIST_AXES, StructureParams, deflection_torques, lumped_stiffness, modal_damping, payload_load
from sims.testbed import PybulletTestbed, TestbedConfig
from sims.testbed_arm import start_joints
from sims.true_arm import ArmErrors

C = np.array([1e-6, 5e-6, 8e-6, 12e-6, 2e-6, 3e-6])


def test_the_stiffness_of_independent_axes_is_one_over_their_compliance():
    K = lumped_stiffness(np.eye(6), C)  # joint i moves twist component i alone
    np.testing.assert_allclose(K, np.diag(1.0 / C[list(TWIST_AXES)]))


def test_the_stiffness_inverts_the_projected_cartesian_compliance():
    J = np.random.default_rng(0).normal(size=(6, 6))
    K = lumped_stiffness(J, C)
    S = (J @ np.diag(C) @ J.T)[np.ix_(TWIST_AXES, TWIST_AXES)]
    np.testing.assert_allclose(K @ S, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(K, K.T, rtol=1e-9)


def test_modal_damping_of_uncoupled_modes_is_two_zeta_sqrt_km():
    M = np.diag([18.0, 2.0, 18.0, 0.5, 0.3, 0.4])  # (x, z, ry) blocks: 18 kg, 18 kg, 0.3 kg m^2
    K = np.diag([4e5, 1e5, 2e4])
    D = modal_damping(K, M, 0.05)
    np.testing.assert_allclose(D, np.diag(2 * 0.05 * np.sqrt([4e5 * 18.0, 1e5 * 18.0, 2e4 * 0.3])), rtol=1e-9)


def test_the_payload_weight_loads_the_deflection_joints_along_z_and_about_y():
    # 18 kg with its CoM 0.25 m along tool x and 35 mm below the tool origin, tool axes level
    load = payload_load(np.eye(3), np.array([0.25, 0.0, -0.035]), np.array([0.0, 0.0, -176.58]))
    np.testing.assert_allclose(load, [0.0, -176.58, 0.25 * 176.58])
    np.testing.assert_allclose(deflection_torques(np.zeros(3), np.zeros(3), np.eye(3), np.eye(3), load), -load)


def test_a_deflection_is_resisted_by_the_spring_and_the_damper():
    K, D = np.diag([1e5, 2e5, 3e4]), np.diag([10.0, 20.0, 3.0])
    tau = deflection_torques(np.array([1e-3, 0, 0]), np.array([0, 0, 0.1]), K, D, np.zeros(3))
    np.testing.assert_allclose(tau, [-100.0, 0.0, -0.3])


def test_a_bad_damping_ratio_names_the_field():
    with pytest.raises(ModelError, match=r"StructureParams.damping_ratio.*-0.1"):
        StructureParams(damping_ratio=-0.1)


def test_a_structure_without_pitch_compliance_is_refused():
    with pytest.raises(ModelError, match=r"TestbedConfig.structure.*joints 2-4"):
        TestbedConfig(structure=StructureParams(), errors=ArmErrors.none())


def _locked(structure: StructureParams | None) -> PybulletTestbed:
    """The default testbed over the receptacle, hydraulics off (the check valves lock the joints), noise off."""
    rec = ReceptacleGeometry()
    base = TestbedConfig(receptacle=rec, noise=False, structure=structure)
    tb = PybulletTestbed(TestbedConfig(receptacle=rec, noise=False, structure=structure,
                                       q0_rad=start_joints(base, rec)))
    tb.configure()
    tb.set_hydraulics(False)
    for _ in range(20):
        tb.read()
    return tb


def _plate_centre(tb: PybulletTestbed) -> np.ndarray:
    rec = tb.config.receptacle
    return (rec.pose_in_base() @ tb.truth().plate_pose_in_receptacle)[:3, 3]


def test_the_plate_hangs_where_the_rigid_arm_holds_it():
    """The structure carries the payload's weight undeflected: the calibrations see the same arm."""
    rigid, flexible = _locked(None), _locked(StructureParams())
    np.testing.assert_allclose(_plate_centre(flexible), _plate_centre(rigid), atol=2e-5)
    np.testing.assert_allclose(flexible.read().q_rad, rigid.read().q_rad)


def _pushed(tb: PybulletTestbed, force_n: float) -> tuple[np.ndarray, np.ndarray]:
    """The plate centre's displacement [m] under a downward push on it, and the resolvers' change [rad]."""
    p0, q0 = _plate_centre(tb), tb.read().q_rad
    tb.push_payload(np.array([0.0, 0.0, -force_n]), p0)
    for _ in range(100):
        s = tb.read()
    tb.push_payload(None)
    return _plate_centre(tb) - p0, s.q_rad - q0


def test_a_push_bends_the_structure_as_its_compliance_says_and_the_resolvers_do_not_see_it():
    tb = _locked(StructureParams())
    K = tb._stiffness
    tool = tb.truth().tool_pose
    r = tool[:3, :3].T @ (_plate_centre(tb) - tool[:3, 3])  # the push's point, tool axes
    f = tool[:3, :3].T @ np.array([0.0, 0.0, -100.0])
    wrench = np.concatenate([f, np.cross(r, f)])[list(TWIST_AXES)]
    dx, dz, ry = np.linalg.solve(K, wrench)
    expected = tool[:3, :3] @ (np.array([dx, 0.0, dz]) + np.cross([0.0, ry, 0.0], r))
    give, dq = _pushed(tb, 100.0)
    np.testing.assert_allclose(give, expected, atol=0.05 * np.linalg.norm(expected))
    assert 1e-3 < -give[2] < 5e-3  # millimetres per 100 N: the arm's compliance (about 50 N/mm at the plate)
    np.testing.assert_array_equal(dq, 0.0)


def test_the_rigid_arm_gives_nothing_and_its_resolvers_read_the_load():
    give, dq = _pushed(_locked(None), 400.0)
    assert np.linalg.norm(give) < 1e-5
    assert np.any(dq != 0.0)  # the old model: the joint's elastic term in the reading


def test_a_push_on_the_payload_must_be_a_finite_force():
    tb = _locked(None)
    with pytest.raises(ValueError, match="finite 3-vector"):
        tb.push_payload(np.array([np.nan, 0.0, 0.0]))


def test_the_testbed_drives_the_deflection_joints_with_the_structures_torques(monkeypatch):
    """Its plain-float loop gives what :func:`deflection_torques` gives for the joints' state."""
    import pybullet as pb

    tb = _locked(StructureParams())
    x = np.array([2e-4, -1e-4, 3e-4, 0.01, -0.02, 0.005])  # (q, v) of the three deflection joints
    monkeypatch.setattr(pb, "getJointStates", lambda *a, **k: [(x[i], x[i + 3], None, 0.0) for i in range(3)])
    sent = {}
    monkeypatch.setattr(pb, "setJointMotorControlArray", lambda *a, forces, **k: sent.setdefault("tau", forces))
    tb._drive_structure()
    expected = deflection_torques(x[:3], x[3:], tb._stiffness, tb._damping, np.array(tb._static_load_l))
    np.testing.assert_allclose(sent["tau"], expected, rtol=1e-12, atol=1e-9)
