"""sims.kinematic: the kinematic insertion simulator's start pose, slew-limited tracking, contacts and truth."""

import math

import numpy as np
import pytest

from autoinsert.fixture import ReceptacleGeometry, misalignment_pose, seat_check
from autoinsert.robot.ik import rpy_matrix
from autoinsert.robot.model import ModelError, default_model
from sims.kinematic import KinematicConfig, KinematicSim, hover_pose

REC = ReceptacleGeometry()  # 1 mm clearance, where the planner is told it is
PLATE_X_IN_TOOL = -REC.plate.tool_origin_in_plate()[0]  # the plate's centre is 288 mm along tool x


def _sim(rec=REC, **kw):
    kw.setdefault("noise", False)
    return KinematicSim(KinematicConfig(receptacle=rec, **kw))


def _run_to_goal(sim, limit=2000):
    """Ticks until the set-point reaches the goal; returns how many."""
    for k in range(1, limit + 1):
        sim.tick()
        if sim.at_goal():
            return k
    raise AssertionError(f"not at the goal after {limit} ticks")


def _lower(sim, depth_m, ticks):
    T = sim.tool_pose()
    T[2, 3] -= depth_m
    sim.command(T)
    samples = [sim.tick() for _ in range(ticks)]
    return samples


def test_the_plate_starts_level_60_mm_above_its_seat():
    sim = _sim()
    s = sim.start()
    assert s.t_s == 0.0 and s.tick == 0 and s.faults == () and s.refused == ""
    np.testing.assert_allclose(s.tool_pose, hover_pose(REC), atol=1e-15)
    # the receptacle centre (1.55, 0, -0.05) plus the grip point above the plate's lower face, plus 60 mm
    np.testing.assert_allclose(s.tool_pose[:3, 3], [1.55 - PLATE_X_IN_TOOL, 0.0, -0.05 + 0.0681 + 0.06], atol=1e-12)
    np.testing.assert_allclose(s.tool_pose[:3, :3], np.eye(3), atol=1e-15)
    P = sim.plate_pose_in_receptacle()
    np.testing.assert_allclose(P[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(P[:3, 3], [0.0, 0.0, 0.06], atol=1e-12)
    assert sim.contacts == [] and not sim.seated()
    np.testing.assert_array_equal(s.wrench_tool, np.zeros(6))  # free space, no noise
    assert sim.at_goal()


def test_the_misalignment_is_where_the_true_receptacle_is_and_the_planner_is_not_told():
    mis = (0.004, -0.003, 0.002, 0.0, 0.0, 0.01)
    rec = ReceptacleGeometry(misalign=mis)
    sim = _sim(rec)
    np.testing.assert_allclose(sim.tool_pose(), hover_pose(REC), atol=1e-15)  # it starts over the nominal one
    expected = np.linalg.inv(misalignment_pose(mis)) @ np.linalg.inv(REC.pose_in_base()) @ hover_pose(REC) \
        @ REC.plate.plate_in_tool()
    np.testing.assert_allclose(sim.plate_pose_in_receptacle(), expected, atol=1e-12)
    yaw = math.atan2(sim.plate_pose_in_receptacle()[1, 0], sim.plate_pose_in_receptacle()[0, 0])
    assert yaw == pytest.approx(-0.01, abs=1e-12)


def test_a_move_goes_at_the_linear_slew_limit_and_arrives_exactly():
    sim = _sim()
    p0 = sim.start().tool_pose[:3, 3].copy()
    goal = sim.tool_pose()
    goal[0, 3] += 0.020
    sim.command(goal)
    assert not sim.at_goal()
    s = sim.tick()
    np.testing.assert_allclose(s.tool_pose[:3, 3] - p0, [0.0005, 0.0, 0.0], atol=1e-15)  # 50 mm/s x 10 ms
    assert s.t_s == pytest.approx(0.01) and s.tick == 1
    assert _run_to_goal(sim) == 39  # 20 mm at 0.5 mm a tick: 40 ticks in all
    np.testing.assert_allclose(sim.tool_pose(), goal, atol=1e-12)


def test_a_turn_goes_at_the_angular_slew_limit():
    sim = _sim()
    sim.start()
    goal = sim.tool_pose()
    goal[:3, :3] = goal[:3, :3] @ rpy_matrix(0.0, 0.0, 0.05)
    sim.command(goal)
    assert _run_to_goal(sim) == 50  # 0.05 rad at 0.1 rad/s: 50 ticks
    np.testing.assert_allclose(sim.tool_pose(), goal, atol=1e-15)
    # turning about the grip swings the plate's centre: 288 mm x (cos, sin) of 0.05 rad
    P = sim.plate_pose_in_receptacle()
    np.testing.assert_allclose(P[:3, 3], [PLATE_X_IN_TOOL * (math.cos(0.05) - 1.0), PLATE_X_IN_TOOL * math.sin(0.05),
                                          0.06], atol=1e-12)
    assert math.atan2(P[1, 0], P[0, 0]) == pytest.approx(0.05, abs=1e-12)


def test_a_move_and_turn_together_take_the_slower_one_and_keep_to_the_straight_line():
    sim = _sim()
    start = sim.start().tool_pose.copy()
    goal = start.copy()
    goal[:3, 3] += [0.0, 0.020, 0.0]
    goal[:3, :3] = rpy_matrix(0.08, 0.0, 0.0)
    sim.command(goal)
    for _ in range(40):
        sim.tick()
    np.testing.assert_allclose(sim.tool_pose()[:3, 3] - start[:3, 3], [0.0, 0.010, 0.0], atol=1e-12)  # halfway
    roll = math.atan2(sim.tool_pose()[2, 1], sim.tool_pose()[2, 2])
    assert roll == pytest.approx(0.04, abs=1e-12)
    assert _run_to_goal(sim) == 40  # 0.08 rad at 1 mrad a tick: 80 ticks, not the translation's 40
    np.testing.assert_allclose(sim.tool_pose(), goal, atol=1e-12)


def test_a_slower_slew_limit_or_period_changes_the_tick_count_as_expected():
    from autoinsert.robot.cartesian import SlewLimits

    sim = _sim(slew=SlewLimits(linear_m_s=0.01, angular_rad_s=0.1), period_s=0.02)
    sim.start()
    goal = sim.tool_pose()
    goal[2, 3] += 0.004
    sim.command(goal)
    assert _run_to_goal(sim) == 20  # 4 mm at 0.2 mm a tick
    assert sim.tick().t_s == pytest.approx(21 * 0.02)


def test_lowering_onto_the_floor_stops_there_and_reads_the_constant_contact_force():
    sim = _sim()
    sim.start()
    samples = _lower(sim, 0.100, 200)  # 100 mm down: 40 mm through the floor
    first = next(k for k, s in enumerate(samples, 1) if s.wrench_tool.any())
    assert first == 120  # 60 mm at 0.5 mm a tick: the first contact is on the floor, exactly
    assert abs(sim.plate_pose_in_receptacle()[2, 3]) <= sim.config.max_penetration_m
    s = samples[-1]
    # 50 N straight up, shared over the contacts, about the plate's centre: a pitch moment about the grip
    np.testing.assert_allclose(s.wrench_tool, [0.0, 0.0, 50.0, 0.0, -50.0 * PLATE_X_IN_TOOL, 0.0], atol=1e-9)
    assert {(c.plate_box, c.fixture_box) for c in sim.contacts} == {
        ("tube_xneg", "base_plate"), ("tube_xpos", "base_plate"), ("tube_yneg", "base_plate"), ("tube_ypos", "base_plate")}
    for c in sim.contacts:
        np.testing.assert_allclose(c.normal, [0.0, 0.0, 1.0], atol=1e-12)
        assert c.depth_m <= sim.config.max_penetration_m
    assert not sim.at_goal()  # the goal is below the floor; the set-point stayed with the plate
    assert sim.seated()  # centred, level, down: seated
    assert seat_check(sim.plate_pose_in_receptacle(), REC).max_height_above_floor_m < 1e-9


def test_the_contact_force_magnitude_is_the_configured_one():
    sim = _sim(force_n=80.0)
    sim.start()
    s = _lower(sim, 0.070, 140)[-1]
    assert s.wrench_tool[2] == pytest.approx(80.0, abs=1e-9)
    assert s.wrench_tool[4] == pytest.approx(-80.0 * PLATE_X_IN_TOOL, abs=1e-9)


def test_sliding_on_the_floor_meets_friction_and_the_rail_stops_the_plate():
    sim = _sim()
    sim.start()
    _lower(sim, 0.065, 130)
    goal = sim.tool_pose()
    goal[0, 3] += 0.0003  # 0.3 mm along the floor towards the +x rail (0.5 mm away: 1 mm clearance) ...
    goal[2, 3] -= 0.002  # ... pressing down
    sim.command(goal)
    for _ in range(3):
        s = sim.tick()
        # friction mu = 0.2 against the slide, the floor's 50 N up, the plate on the floor's surface
        np.testing.assert_allclose(s.wrench_tool[:3], [-0.2 * 50.0, 0.0, 50.0], atol=1e-9)
        assert abs(sim.plate_pose_in_receptacle()[2, 3]) <= sim.config.max_penetration_m
    x = sim.plate_pose_in_receptacle()[0, 3]
    assert 0.0001 < x < 0.0003  # the set-point stays with the blocked plate: the slide is the step's x share
    goal = sim.tool_pose()
    goal[0, 3] += 0.002  # now 2 mm on, into the rail
    sim.command(goal)
    for _ in range(10):
        s = sim.tick()
    x = sim.plate_pose_in_receptacle()[0, 3]
    assert 0.0005 <= x <= 0.0005 + sim.config.max_penetration_m  # at the rail, not through it
    assert "rail_xpos_inner" in {c.fixture_box for c in sim.contacts}
    assert s.wrench_tool[0] < 0.0 and s.wrench_tool[2] > 0.0  # the rail pushes back along -x, the floor up
    # not moving, so no friction: the 50 N shared over the floor's and the rail's contacts (axis-aligned normals)
    assert abs(s.wrench_tool[0]) + abs(s.wrench_tool[2]) == pytest.approx(50.0) and s.wrench_tool[1] == 0.0


def test_defect_a_slide_pressed_into_the_floor_sticks_short_of_the_rail_it_is_sliding_to():
    """A plate pressed down onto the floor and slid towards a rail should slide until it touches the rail.

    sims/kinematic.py KinematicSim._move_towards: once the pressed plate is at the penetration tolerance, the
    step is cut at s = 0 and the remaining translation, less its component into the floor, is tried whole; when
    that slide would cross the rail it is refused outright (``return slide if ... else reached``) instead of being
    cut where the plate meets the rail. The plate then stays 65 um short of the rail for ever, touching only the
    floor, with the goal 1.6 mm beyond: the wrist never feels the rail it was sent to.
    """
    sim = _sim()
    sim.start()
    _lower(sim, 0.065, 130)
    goal = sim.tool_pose()
    goal[0, 3] += 0.002  # 2 mm towards the +x rail, 0.5 mm away ...
    goal[2, 3] -= 0.002  # ... pressing down, as a slide that is to stay on the floor does
    sim.command(goal)
    for _ in range(20):
        s = sim.tick()
    x = sim.plate_pose_in_receptacle()[0, 3]
    assert "rail_xpos_inner" in {c.fixture_box for c in sim.contacts}, f"stuck at x = {x * 1e3:.4f} mm, no rail"
    assert x >= 0.0005 - 1e-9
    assert s.wrench_tool[0] < 0.0  # the rail's push


def test_a_plate_lowered_over_a_misaligned_receptacle_hangs_on_the_rail():
    rec = ReceptacleGeometry(misalign=(0.004, 0.0, 0.0, 0.0, 0.0, 0.0))  # 4 mm: more than the 0.5 mm each side
    sim = _sim(rec)
    sim.start()
    samples = _lower(sim, 0.065, 150)
    first = next(k for k, s in enumerate(samples, 1) if s.wrench_tool.any())
    assert first == 70  # (60 - 25.4) mm at 0.5 mm a tick: the rail top, not the floor
    P = sim.plate_pose_in_receptacle()
    assert rec.rail_m - sim.config.max_penetration_m <= P[2, 3] <= rec.rail_m
    np.testing.assert_allclose(P[:2, 3], [-0.004, 0.0], atol=1e-12)  # no sideways slip
    assert {(c.plate_box, c.fixture_box) for c in sim.contacts} == {("tube_xneg", "rail_xneg")}
    w = samples[-1].wrench_tool
    assert w[2] == pytest.approx(50.0)
    assert -50.0 * PLATE_X_IN_TOOL < w[4] < 0.0  # the rail is nearer the grip than the plate's centre
    check = seat_check(P, rec)
    assert not check.seated and check.max_height_above_floor_m > 0.025
    assert check.max_xy_outside_m == pytest.approx(0.0035, abs=1e-9)  # 4 mm less the 0.5 mm clearance


def test_hold_stops_the_plate_where_it_is():
    sim = _sim()
    sim.start()
    goal = sim.tool_pose()
    goal[1, 3] -= 0.03
    sim.command(goal)
    for _ in range(10):
        sim.tick()
    here = sim.tool_pose()
    sim.hold()
    assert sim.at_goal()
    for _ in range(10):
        sim.tick()
    np.testing.assert_array_equal(sim.tool_pose(), here)
    np.testing.assert_allclose(here[1, 3] - hover_pose(REC)[1, 3], -0.005, atol=1e-15)


def test_a_non_finite_or_malformed_target_is_refused():
    from autoinsert.robot.arm import TargetError

    sim = _sim()
    sim.start()
    bad = sim.tool_pose()
    bad[0, 3] = float("nan")
    with pytest.raises(TargetError, match="finite 4x4"):
        sim.command(bad)
    with pytest.raises(TargetError, match="finite 4x4"):
        sim.command(np.eye(3))
    assert sim.at_goal()  # the old goal stands


def test_the_wrist_noise_is_the_models_and_is_seeded():
    std = np.asarray(default_model().wrist_noise.stddev, float)

    def run(seed):
        sim = KinematicSim(KinematicConfig(seed=seed))
        out = [sim.start()]
        goal = sim.tool_pose()
        goal[2, 3] -= 0.07
        sim.command(goal)
        out += [sim.tick() for _ in range(150)]
        return out

    a, b, c = run(5), run(5), run(6)
    for sa, sb in zip(a, b):  # the same seed: the same run, reading for reading
        np.testing.assert_array_equal(sa.wrench_tool, sb.wrench_tool)
        np.testing.assert_array_equal(sa.tool_pose, sb.tool_pose)
    np.testing.assert_array_equal(a[-1].wrench_std, std)
    assert not np.array_equal(a[0].wrench_tool, c[0].wrench_tool)  # another seed: other noise ...
    np.testing.assert_array_equal(a[-1].tool_pose, c[-1].tool_pose)  # ... the same motion
    free = np.array([s.wrench_tool for s in a[:100]])  # in free space the reading is the noise alone
    np.testing.assert_allclose(free.std(axis=0) / std, 1.0, atol=0.2)
    assert np.all(np.abs(free.mean(axis=0)) < 3 * std / 10)  # zero mean: 3 sigma of a 100-reading mean


@pytest.mark.parametrize("kw, message", [
    ({"force_n": 0.0}, "force_n: must be > 0"),
    ({"friction": 2.5}, "friction: expected 0..2"),
    ({"max_penetration_m": 0.0}, "max_penetration_m: expected"),
    ({"period_s": 0.2}, r"period_s: expected \(0, 0.1\]"),
])
def test_bad_settings_are_refused_with_a_sentence(kw, message):
    with pytest.raises(ModelError, match=message):
        KinematicConfig(**kw)
