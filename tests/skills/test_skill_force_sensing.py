"""The skills under force-only sensing (the hydraulic arm's mode): no "did it follow", only the wrist's push.

The double is :class:`arm_doubles.StiffArm`: blocked, its set-point runs on
and the push grows; its reported tool pose can carry an orientation error, the
way the testbed arm's does after GEC (a position correction). The claims: a
rail is found by its push alone and backed off from; the floor found with
three different corners levels the plate *truly* even when the arm's believed
orientation is off; the x rail's heading taken with two parts of the plate
squares the plate *truly* to the rail even when the arm's believed yaw is off.
"""

import math

import numpy as np
import pytest
from arm_doubles import STD, PlateWorld, StiffArm, belief, failure_mode, run_skill
from py_trees.common import Status

from autoinsert.robot.arm import ArmSample
from autoinsert.skills import InsertionParams, LowerIntoOpeningByForce, PitchCornerContactByForce, SlideToRailByForce
from autoinsert.skills.context import edge_heading, extreme_below, points_below, rotation_about, tool_target
from autoinsert.trees.phases import square_to_rail

FORCE = InsertionParams(average_window=1, pushed_ticks=2)  # the double has no noise: decide on each reading
DEG = math.pi / 180


def _tilted(world: PlateWorld, inset_x: float, inset_y: float, height: float = 0.0) -> np.ndarray:
    return world.tilted(FORCE, inset_x, inset_y, height)


def _error(roll_deg: float = 0.0, pitch_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    return rotation_about(np.array([0.0, 0, 1]), yaw_deg * DEG) @ rotation_about(np.array([0, 1.0, 0]), pitch_deg * DEG) \
        @ rotation_about(np.array([1.0, 0, 0]), roll_deg * DEG)


@pytest.mark.parametrize("axis, offset", [(0, 0.006), (1, -0.008)])
def test_slide_finds_the_rail_by_its_push_hovering_over_the_floor_and_backs_off(axis, offset):
    world = PlateWorld()
    face = -world.rec.opening_m[axis] / 2 + offset
    world.floor_and_rails(0.0, rails=((axis, -1.0, face),))
    arm = StiffArm(_tilted(world, 0.030, 0.030, height=0.0005), world.push, world)
    B0 = world.B.copy()
    status, _, _ = run_skill(SlideToRailByForce(axis), arm, world, params=FORCE)
    assert status is Status.SUCCESS
    shift = np.zeros(3)
    shift[axis] = offset
    np.testing.assert_allclose((np.linalg.inv(B0) @ belief())[:3, 3], shift, atol=2e-4)
    lowest = world.points(arm.true_pose)[:, 2].min()
    assert lowest == pytest.approx(FORCE.slide_hover_m, abs=1e-6)  # it slid clear of the floor
    # the last command backs the set-point off the rail, out of contact
    P_cmd = world.plate(arm.commands[-1])
    assert extreme_below(P_cmd, world.rec, axis, -1.0, world.rec.rail_m) > face + 0.001


@pytest.mark.parametrize("error", [(0.0, 0.0, 0.0), (0.9, -2.0, 0.0), (-0.7, 1.2, 1.5)])
def test_floor_touched_with_three_corners_levels_the_plate_truly(error):
    world = PlateWorld()
    world.floor_and_rails(0.0)
    E = _error(*error)
    arm = StiffArm(world.tool(np.eye(4) @ _lift(0.06)), world.push, world, orientation_error=E)
    status, _, _ = run_skill(PitchCornerContactByForce(), arm, world, params=FORCE, max_ticks=60000)
    assert status is Status.SUCCESS
    # command the plate level in the new belief: the true plate is level (the arm's error is absorbed)
    B = belief()
    tool = B @ _lift(0.05) @ np.linalg.inv(world.rec.plate.plate_in_tool())
    true_plate = np.linalg.inv(world.B) @ (tool @ arm.E) @ world.rec.plate.plate_in_tool()
    tilt = math.degrees(math.acos(min(1.0, true_plate[2, 2])))
    size = float(np.linalg.norm(error))  # degrees
    # the same corner touched thrice would leave the whole of the arm's tilt error; three corners absorb it to
    # first order (the touches' own 6 and 3 degree tilts and differing insets leave a little)
    assert tilt < 0.2 * size + 0.01, f"truly tilted {tilt:.3f} deg (the arm's error: {size:.2f} deg)"


@pytest.mark.parametrize("rail_deg, yaw_error_deg", [(0.0, 0.0), (0.6, 0.0), (0.0, 2.4), (-0.8, -1.5)])
def test_rail_heading_from_two_parts_of_the_face_squares_the_plate_truly(rail_deg, yaw_error_deg):
    world = PlateWorld()
    ox = world.rec.opening_m[0]
    psi = rail_deg * DEG
    # the -x rail face, turned by psi about the vertical through the believed corner region
    normal = np.array([math.cos(psi), math.sin(psi)])
    through = np.array([-ox / 2 + 0.004, -0.3])

    def push(tool):
        out = tool.copy()
        for _ in range(3):
            P = world.plate(out)
            low = points_below(P, world.rec, world.rec.rail_m)
            if low.size == 0:
                return out
            pen = float(np.max((through - low[:, :2]) @ normal))
            if pen <= 0:
                return out
            out = world.shift_B(out, np.array([normal[0], normal[1], 0.0]) * pen)
        return out

    E = _error(yaw_deg=yaw_error_deg)
    E4 = np.eye(4)
    E4[:3, :3] = E
    start = _tilted(world, 0.020, 0.040, height=FORCE.slide_hover_m) @ np.linalg.inv(E4)
    arm = StiffArm(start, push, world, orientation_error=E)
    status, _, _ = run_skill(square_to_rail(FORCE), arm, world, params=FORCE, max_ticks=60000)
    assert status is Status.SUCCESS
    B = belief()
    tool = B @ _lift(0.05) @ np.linalg.inv(world.rec.plate.plate_in_tool())
    true_plate = np.linalg.inv(world.B) @ (tool @ arm.E) @ world.rec.plate.plate_in_tool()
    # square: the plate's long edge (its y axis) along the rail (heading psi from +y, positive towards -x)
    off = edge_heading(true_plate[:3, :3]) - psi
    assert abs(off) < 1.0e-3, f"{off * 1e3:.2f} mrad off the rail"  # c/L at 1 mm clearance (testbed.md)


def _lift(h: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = h
    return T


class _SlowRelease(StiffArm):
    """A stiff arm whose push follows its set-point ``lag`` ticks late, as the hydraulic arm lets go of a push
    long after the position layer's set-point has moved (its ``at_goal`` is the set-point's)."""

    def __init__(self, *args: object, lag: int, **kw: object) -> None:
        self.lag = lag
        super().__init__(*args, **kw)
        self.past = [self.goal.copy()] * (lag + 1)

    def tick(self):
        self.past = self.past[1:] + [self.goal.copy()]
        late = self.past[0]
        self.true_pose = self.push(late @ self.E)
        self.pose = self.true_pose @ np.linalg.inv(self.E)
        self.ticks += 1
        into_B = self.world.B[:3, :3].T @ (self.true_pose[:3, 3] - (late @ self.E)[:3, 3])
        return ArmSample(self.ticks * self.period_s, self.ticks, self.pose.copy(),
                         self.world.wrench_B(self.true_pose, self.k * into_B), STD.copy())


def test_a_plate_hung_on_a_rail_top_lowers_again_only_once_the_push_has_died():
    """Landed on the -x rail's top, the step lifts and moves away; the next descent waits for the old push to
    die, so it does not "land" on it at once and spend its attempts in a few ticks; the second one seats.
    (The double's wrist reads no moment, so the step tells the side from nothing: it moves +x, away from -x.)"""
    world = PlateWorld()
    ox, oy = world.rec.opening_m
    top = world.rec.rail_m

    def floor(xy: np.ndarray) -> np.ndarray:  # the rail tops outside the opening, the floor inside it
        return np.where((np.abs(xy[:, 0]) > ox / 2) | (np.abs(xy[:, 1]) > oy / 2), top, 0.0)

    world.floor_and_rails(floor)
    believed = world.shift_B(world.B, np.array([-0.0008, 0.0, 0.0]))  # the seat believed 0.8 mm towards -x
    P = np.eye(4)
    P[2, 3] = top + FORCE.lift_clearance_m
    arm = _SlowRelease(tool_target(believed, P, world.rec), world.push, world, lag=30)
    status, _, ticks = run_skill(LowerIntoOpeningByForce(), arm, world, params=FORCE, belief=believed)
    assert status is Status.SUCCESS, failure_mode()
    assert world.points(arm.true_pose)[:, 2].min() == pytest.approx(0.0, abs=1e-6)  # on the floor
    assert world.plate(arm.true_pose)[0, 3] == pytest.approx(0.0002, abs=1e-6)  # 1 mm away from the -x rail
