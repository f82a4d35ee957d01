"""SlideToRail and the VerifySeated phase against scripted rails: where the rail is believed to be, when the plate is
in."""


import numpy as np
import pytest
from arm_doubles import PlateWorld, ScriptedArm, belief, failure_mode, run_skill, tracking_params
from py_trees.common import Status

from autoinsert.skills import SlideToRail
from autoinsert.skills.context import extreme_below
from autoinsert.trees.phases import verify_seated


def _tilted_on_floor(world: PlateWorld, inset_x: float, inset_y: float) -> np.ndarray:
    """The tool pose with the plate tilted as the exploratory tree tilts it, its corner on the believed floor."""
    return world.tilted(tracking_params(), inset_x, inset_y)


@pytest.mark.parametrize("axis, offset", [(0, 0.007), (0, -0.004), (1, 0.012)])
def test_slide_localizes_the_rail_it_is_stopped_by(axis, offset):
    world = PlateWorld()
    ox, oy = world.rec.opening_m
    face = -(ox, oy)[axis] / 2 + offset  # the true rail face: offset from where the belief puts it
    constrain, wrench = world.floor_and_rails(0.0, rails=((axis, -1.0, face),))
    arm = ScriptedArm(_tilted_on_floor(world, 0.040, 0.045), constrain, wrench)
    B0 = world.B.copy()
    status, _, _ = run_skill(SlideToRail(axis), arm, world)
    assert status is Status.SUCCESS
    rel = np.linalg.inv(B0) @ belief()
    shift = np.zeros(3)
    shift[axis] = offset
    np.testing.assert_allclose(rel[:3, 3], shift, atol=1e-4)  # the belief moved by where the rail truly is
    np.testing.assert_allclose(rel[:3, :3], np.eye(3), atol=1e-12)  # and nothing else
    P = world.plate(arm.pose)
    assert extreme_below(P, world.rec, axis, -1.0, world.rec.rail_m) == pytest.approx(face, abs=1e-4)
    assert abs(world.points(arm.pose)[:, 2].min()) < 1e-4  # it stayed on the floor


def test_slide_retries_then_fails_lost_contact_when_no_rail_is_there():
    world = PlateWorld()
    constrain, wrench = world.floor_and_rails(0.0)  # a floor, no rail
    start = _tilted_on_floor(world, 0.040, 0.045)
    arm = ScriptedArm(start, constrain, wrench)
    p = tracking_params(max_slide_m=0.03, max_attempts=2)
    skill = SlideToRail(0)
    status, _, _ = run_skill(skill, arm, world, params=p)
    assert status is Status.FAILURE and failure_mode() == "lost_contact"
    assert skill.attempt == 2
    xs = [world.plate(T)[0, 3] - world.plate(start)[0, 3] for T in arm.commands]
    assert min(xs) > -(p.max_slide_m * 1.5 + 0.002)  # the slide is bounded (longer on the second attempt)
    assert any(abs(x) < 1e-9 for x in xs[5:])  # it went back to the start between attempts


def _flat(world: PlateWorld, z: float = 0.0, x: float = 0.0, y: float = 0.0) -> np.ndarray:
    P = np.eye(4)
    P[:3, 3] = [x, y, z]
    return world.tool(P)


def _rails(world: PlateWorld) -> tuple[tuple[int, float, float], ...]:
    ox, oy = world.rec.opening_m
    return ((0, -1.0, -ox / 2), (0, 1.0, ox / 2), (1, -1.0, -oy / 2), (1, 1.0, oy / 2))


def test_verify_succeeds_in_the_receptacle_and_returns_home():
    world = PlateWorld()
    c = world.rec.clearance_m
    constrain, wrench = world.floor_and_rails(0.0, rails=_rails(world))
    home = _flat(world, x=-c / 2, y=-c / 2)  # in the rails' corner, as RotateIntoPlace leaves it
    arm = ScriptedArm(home, constrain, wrench)
    status, _, _ = run_skill(verify_seated(tracking_params()), arm, world)
    assert status is Status.SUCCESS
    np.testing.assert_allclose(arm.pose, home, atol=1e-9)
    xs = [world.plate(T)[0, 3] for T in arm.commands]
    assert max(xs) == pytest.approx(c / 2, abs=1e-4)  # it probed as far as the +x rail, no further


def test_verify_fails_hung_when_no_rail_is_met():
    world = PlateWorld()
    constrain, wrench = world.floor_and_rails(0.0)  # on a floor, but nothing around it: not in the receptacle
    arm = ScriptedArm(_flat(world), constrain, wrench)
    p = tracking_params()
    status, _, _ = run_skill(verify_seated(p), arm, world, params=p)
    assert status is Status.FAILURE and failure_mode() == "hung"
    travel = max(world.plate(T)[0, 3] for T in arm.commands)
    assert travel == pytest.approx(world.rec.clearance_m + p.probe_m, abs=2e-4)  # it stopped at the probe limit


def test_verify_fails_hung_when_the_plate_is_not_down():
    world = PlateWorld()
    constrain, wrench = world.floor_and_rails(0.025)  # resting flat on something 25 mm up: the rail tops
    arm = ScriptedArm(_flat(world, z=0.025), constrain, wrench)
    status, _, ticks = run_skill(verify_seated(tracking_params()), arm, world)
    assert status is Status.FAILURE and failure_mode() == "hung" and ticks < 5
