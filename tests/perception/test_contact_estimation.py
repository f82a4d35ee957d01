"""Contact estimation: eq. 5-13..5-15 on the plate's boxes, ranking, multi-contact verdicts, bad input."""

import math

import fcl
import numpy as np
import pytest

from autoinsert.fixture import PlateGeometry, ReceptacleGeometry
from autoinsert.perception.contact import (
    ContactEstimator,
    angle_to_cone,
    boxes_in_frame,
    line_entries,
    line_of_action,
    plate_in_sensor,
    surface_groups,
    transform_wrench,
)
from autoinsert.perception.records import ContactCandidate, ContactEstimate
from autoinsert.perception.wrist import WristReading
from autoinsert.robot.urdf import Box

PLATE = PlateGeometry()
REC = ReceptacleGeometry(clearance_m=0.005)
T_SP = plate_in_sensor(PLATE)  # the plate frame in the sensor frame
BOXES = boxes_in_frame(PLATE.boxes_in_plate())
S = PLATE.tube_m  # tube height: the plate's lower face is at z = 0, the plate between S and S + thickness
COV_100 = np.diag(np.square([4.54, 3.67, 5.94, 0.264, 0.333, 0.157]) / 100)  # Table 2, 100 readings


def _reading(forces: list[tuple[tuple[float, float, float], tuple[float, float, float]]], cov=COV_100) -> WristReading:
    """The sensor-frame wrench of forces (point in P, force on the plate in P)."""
    R, t = T_SP[:3, :3], T_SP[:3, 3]
    w = np.zeros(6)
    for p, f in forces:
        ps, fs = R @ np.asarray(p) + t, R @ np.asarray(f)
        w += np.concatenate([fs, np.cross(ps, fs)])
    return WristReading(w, cov, 100)


def _pose(x=0.0, y=0.0, z=0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _estimator(extra=(), **kw) -> ContactEstimator:
    kw.setdefault("pose_std_m", 0.015)
    kw.setdefault("vertical_std_m", 0.004)
    kw.setdefault("orientation_std_rad", 0.045)
    kw.setdefault("tilt_std_rad", 0.004)
    return ContactEstimator(PLATE.boxes_in_plate(), T_SP, REC.boxes_in_receptacle() + tuple(extra), **kw)


def _probe_under(p: np.ndarray, T_RP: np.ndarray) -> Box:
    """A 40 mm cube with a vertex pointing up, touching the plate's lower face at ``p`` (P) from below."""
    import pinocchio as pin

    diag = np.ones(3) / math.sqrt(3)
    n = np.array([0.0, 0.0, -1.0])
    v = np.cross(diag, n)
    R = pin.exp3(v / np.linalg.norm(v) * math.acos(diag @ n))
    centre = T_RP[:3, :3] @ (p + n * 0.02 * math.sqrt(3)) + T_RP[:3, 3]
    return Box("probe", (0.04, 0.04, 0.04), tuple(centre), tuple(pin.rpy.matrixToRpy(R)))


def test_line_of_action_is_eq_5_13():
    rng = np.random.default_rng(0)
    p, f = rng.normal(size=3), rng.normal(size=3) * 50
    r0, d = line_of_action(f, np.cross(p, f))
    assert abs(r0 @ f) < 1e-9  # the point nearest the origin
    np.testing.assert_allclose(np.cross(r0 - p, d), 0, atol=1e-12)  # and the contact point is on the line
    with pytest.raises(ValueError, match="has no direction"):
        line_of_action(np.zeros(3), np.ones(3))


def test_wrench_transform_moves_the_moment_reference():
    w = _reading([((0.1, 0.2, 0.0), (0.0, 0.0, 50.0))]).wrench
    W = transform_wrench(w, T_SP)
    np.testing.assert_allclose(W[:3], [0, 0, 50.0], atol=1e-12)
    np.testing.assert_allclose(W[3:], np.cross([0.1, 0.2, 0.0], [0, 0, 50.0]), atol=1e-12)


def test_entries_of_the_non_convex_plate():
    up = line_entries(np.array([0.18, 0.2, -1.0]), np.array([0, 0, 1.0]), BOXES)
    assert [h.face for h in up] == ["tube_xpos-z"]  # the tube's top is a shared face, not a surface
    across = line_entries(np.array([-1.0, 0.0, S / 2]), np.array([1.0, 0, 0]), BOXES)
    assert [h.face for h in across] == ["tube_xneg-x", "tube_xpos-x"]  # outer face, then the opposite inner face
    assert all(h.normal @ np.array([1.0, 0, 0]) < 0 for h in across)  # eq. 5-15
    assert line_entries(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0]), BOXES) == []


def test_entries_agree_with_fcl():
    """The analytic slab test against python-fcl: a thin long box along the line collides with the same boxes."""
    rng = np.random.default_rng(2)
    objs = [b.fcl_object() for b in BOXES]
    for _ in range(60):
        r0 = rng.uniform(-0.3, 0.3, 3) * [1, 2, 0.2] + [0, 0, 0.02]
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        hits = {h.box for h in line_entries(r0 - 2 * d, d, BOXES)}
        z = np.array([0.0, 0, 1])
        axis = np.cross(z, d)
        import pinocchio as pin

        R = pin.exp3(axis / np.linalg.norm(axis) * math.acos(z @ d))
        line = fcl.CollisionObject(fcl.Box(1e-6, 1e-6, 8.0), fcl.Transform(R, r0))
        touched = {k for k, o in enumerate(objs) if fcl.collide(line, o, fcl.CollisionRequest(), fcl.CollisionResult())}
        assert hits <= touched  # an entry point inside another box is dropped, so hits can be fewer
        for k in touched - hits:
            assert any(j != k for j in touched)


def test_cones_and_surfaces():
    b = BOXES[1]  # tube_xpos
    assert angle_to_cone(np.array([0, 0, -1.0]), b, ((2, -1),)) == pytest.approx(0.0)
    assert angle_to_cone(np.array([1.0, 0, -1.0]) / math.sqrt(2), b, ((0, 1), (2, -1))) == pytest.approx(0.0, abs=1e-6)
    assert angle_to_cone(np.array([0, 0, 1.0]), b, ((2, -1),)) == pytest.approx(math.pi)
    groups = set(surface_groups(BOXES).values())
    assert "plate+x|tube_xpos+x" in groups  # the plate's side: plate and tube outer face are one flat face
    assert "tube_xpos-z|tube_xneg-z|tube_ypos-z|tube_yneg-z" in groups  # the lower face


def test_point_on_the_tube_underside_from_a_probe():
    T_RP = _pose(z=0.15)
    p = np.array([0.178, -0.21, 0.0])
    est = _estimator([_probe_under(p, T_RP)]).estimate(_reading([(tuple(p), (3.0, -4.0, 100.0))]), T_RP)
    assert est.kind == "point", est.detail
    assert est.face == "tube_xpos-z" and est.surface.startswith("tube_xpos-z|")
    assert np.linalg.norm(np.asarray(est.point_plate_m) - p) < 2e-3
    assert est.candidates[0].mating == "vertex probe-x-y-z"
    cov = np.asarray(est.covariance_m2)
    assert np.all(np.linalg.eigvalsh(cov) >= 0) and math.sqrt(np.max(np.linalg.eigvalsh(cov))) < 0.02
    assert abs(est.residual_sigma) < 1.0


def test_corner_on_the_floor_is_a_vertex_contact():
    # the plate tilted so that its (+x, +y) lower corner touches the floor; believed pose close to it
    import pinocchio as pin

    T_RP = np.eye(4)
    T_RP[:3, :3] = pin.exp3(np.array([0.04, -0.06, 0.0]))
    corner = np.array([PLATE.width_m / 2, PLATE.length_m / 2, 0.0])
    T_RP[2, 3] = -(T_RP[:3, :3] @ corner)[2]
    f_plate = T_RP[:3, :3].T @ np.array([5.0, 0.0, 100.0])
    est = _estimator().estimate(_reading([(tuple(corner), tuple(f_plate))]), T_RP)
    assert est.kind == "point", est.detail
    assert np.linalg.norm(np.asarray(est.point_plate_m) - corner) < 1e-3
    assert est.candidates[0].feature.startswith("vertex")


def test_ambiguous_side_push_reports_both_candidates_and_geometry_decides():
    p = np.array([-PLATE.width_m / 2, 0.3, S / 2])
    reading = _reading([(tuple(p), (100.0, 2.0, 0.0))])
    free = ContactEstimator(PLATE.boxes_in_plate(), T_SP)  # no mating geometry: friction alone
    est = free.estimate(reading)
    faces = {c.face: c.likelihood for c in est.candidates}
    assert {"tube_xneg-x", "tube_xpos-x"} <= set(faces)
    assert 0.2 < faces["tube_xneg-x"] < 0.8 and est.ambiguous
    # a probe against the outer face: the inner face of the far tube has nothing that could touch it
    import pinocchio as pin

    T_RP = _pose(z=0.15)
    diag = np.ones(3) / math.sqrt(3)
    n = np.array([-1.0, 0.0, 0.0])
    v = np.cross(diag, n)
    R = pin.exp3(v / np.linalg.norm(v) * math.acos(diag @ n))
    c = p + n * 0.02 * math.sqrt(3) + T_RP[:3, 3]
    probe = Box("probe", (0.04,) * 3, tuple(c), tuple(pin.rpy.matrixToRpy(R)))
    est = _estimator([probe]).estimate(reading, T_RP)
    assert est.kind == "point" and est.face == "tube_xneg-x", est.detail


def test_two_points_off_one_line_leave_a_residual_torque():
    est = _estimator().estimate(
        _reading([((0.19, 0.5, 0.0), (0.0, 0.0, 120.0)), ((-0.19, -0.1, 0.02), (120.0, 0.0, 0.0))]), _pose(z=0.03)
    )
    assert est.kind == "multi" and est.multi_cause == "torque_residual", est.detail
    assert est.point_plate_m is None and abs(est.residual_sigma) > 4


def test_jam_is_a_couple():
    half_w, half_l = PLATE.width_m / 2, PLATE.length_m / 2
    est = _estimator().estimate(
        _reading([((half_w, -half_l, 0.01), (-150.0, 0.0, 0.0)), ((-half_w, half_l, 0.01), (150.0, 0.0, 0.0))]), _pose()
    )
    assert est.kind == "multi" and est.multi_cause == "couple", est.detail


def test_edge_flush_against_the_rail_is_a_distributed_contact():
    """The plate's +y end pushed flush against the rail: pressure along the whole side."""
    y = PLATE.length_m / 2
    T_RP = _pose(y=(REC.opening_m[1] - PLATE.length_m) / 2, z=0.006)
    pts = [((x, y, 8e-3), (0.0, -w, 0.0)) for x, w in ((0.17, 30.0), (-0.17, 45.0), (0.0, 25.0))]
    est = _estimator().estimate(_reading(pts), T_RP)
    assert est.kind == "multi" and est.multi_cause == "distributed", est.detail
    plate_feature, mating = est.flush
    assert "+y" in plate_feature and mating.startswith(("face rail_ypos", "edge rail_ypos"))


@pytest.mark.parametrize(
    "wrench, kind, text",
    [
        (np.array([np.nan, 0, 100, 0, 0, 0]), "ill_conditioned", "non-finite components (Fx)"),
        (np.array([2.0, -1.0, 3.0, 0.3, 0.2, -0.1]), "no_contact", "below the noise floor"),
    ],
)
def test_bad_or_empty_readings_give_a_verdict_not_a_point(wrench, kind, text):
    one_reading = COV_100 * 100
    est = _estimator().estimate(WristReading(wrench, one_reading, 1), _pose())
    assert est.kind == kind and text in est.detail
    assert est.point_plate_m is None and est.candidates == ()


def test_bad_pose_and_bad_parameters():
    est = _estimator().estimate(_reading([((0.1, 0.1, 0.0), (0, 0, 50.0))]), np.full((4, 4), np.nan))
    assert est.kind == "ill_conditioned" and "believed plate pose" in est.detail
    with pytest.raises(ValueError, match="ContactEstimator.friction"):
        ContactEstimator(PLATE.boxes_in_plate(), T_SP, friction=-1)
    with pytest.raises(ValueError, match="plate_in_sensor"):
        ContactEstimator(PLATE.boxes_in_plate(), np.eye(3))


def test_records_validate_their_fields():
    with pytest.raises(ValueError, match="ContactEstimate.kind"):
        ContactEstimate(kind="maybe", detail="")
    with pytest.raises(ValueError, match="a 'point' estimate needs a point"):
        ContactEstimate(kind="point", detail="", force_n=(0, 0, 1.0))
    with pytest.raises(ValueError, match="carries no point"):
        ContactEstimate(kind="no_contact", detail="", point_plate_m=(0, 0, 0))
    with pytest.raises(ValueError, match="multi_cause"):
        ContactEstimate(kind="multi", detail="", multi_cause="bad luck")
    c = ContactCandidate((0, 0, 0), "plate+z", "face plate+z", 0.6, np.eye(3) * 1e-6)
    with pytest.raises(ValueError, match="likelihoods must sum to 1"):
        ContactEstimate(kind="multi", detail="", multi_cause="couple", candidates=(c,))
    with pytest.raises(ValueError, match="ContactCandidate.likelihood"):
        ContactCandidate((0, 0, 0), "plate+z", "face plate+z", 1.5, np.eye(3))
    est = _estimator().estimate(_reading([((0.1, 0.1, 0.0), (0, 0, 50.0))]), _pose(z=0.15))
    d = est.as_dict()
    assert d["kind"] == est.kind and isinstance(d["candidates"], list)
