"""PitchCornerContact's decisions against a scripted floor: where it lands, what it believes, when it gives up."""

import math

import numpy as np
import pytest
from arm_doubles import PlateWorld, ScriptedArm, belief, failure_mode, run_skill, tracking_params
from py_trees.common import Status

from autoinsert.skills import PitchCornerContact
from autoinsert.skills.context import lowest_corner


def _hover(world: PlateWorld) -> np.ndarray:
    P = np.eye(4)
    P[2, 3] = 0.06
    return world.tool(P)


def _corner_B(world: PlateWorld, tool: np.ndarray) -> np.ndarray:
    P = world.plate(tool)
    return P[:3, :3] @ lowest_corner(world.rec) + P[:3, 3]


@pytest.mark.parametrize("tilt", [(0.0, 0.0), (0.006, -0.004)])
def test_lands_on_the_floor_and_rebases_the_belief_on_it(tilt):
    world = PlateWorld()
    gx, gy = tilt  # floor slope along x and y (believed frame), and 4 mm below the belief at the origin
    constrain, wrench = world.floor_and_rails(lambda xy: -0.004 + gx * xy[:, 0] + gy * xy[:, 1])
    arm = ScriptedArm(_hover(world), constrain, wrench)
    status, _, _ = run_skill(PitchCornerContact(), arm, world)
    assert status is Status.SUCCESS
    B = world.B.copy()
    Bn = belief()
    rel = np.linalg.inv(B) @ Bn
    # the new belief's floor is the scripted floor: its normal, and its height under the corner
    n = np.array([-gx, -gy, 1.0]) / math.sqrt(1 + gx * gx + gy * gy)
    assert np.linalg.norm(rel[:3, 2] - n) < 2e-4
    c = _corner_B(world, arm.pose)
    assert c[2] == pytest.approx(-0.004 + gx * c[0] + gy * c[1], abs=2e-5)  # resting on the floor
    in_new = np.linalg.inv(rel) @ np.append(c, 1.0)
    assert abs(in_new[2]) < 3e-5  # ... and the new belief says so
    # the corner landed well inside the believed rails, the plate tilted as asked
    p = tracking_params()
    ox, oy = world.rec.opening_m
    assert c[0] > -ox / 2 + p.corner_inset_m - 0.001 and c[1] > -oy / 2 + p.corner_inset_y_m - 0.001
    R = world.plate(arm.pose)[:3, :3]
    assert math.degrees(math.atan2(R[2, 1], R[2, 2])) == pytest.approx(p.roll_deg, abs=0.3)


def test_backs_off_from_a_touch_far_above_the_floor_and_tries_further_in():
    world = PlateWorld()
    ox = world.rec.opening_m[0]
    first_x = -ox / 2 + tracking_params().corner_inset_m

    def floor(xy):  # a "rail top" 25 mm up under the first landing spot only, the floor elsewhere
        return np.where(xy[:, 0] < first_x + 0.005, 0.025, 0.0)

    constrain, wrench = world.floor_and_rails(floor)
    arm = ScriptedArm(_hover(world), constrain, wrench)
    skill = PitchCornerContact()
    status, _, _ = run_skill(skill, arm, world)
    assert status is Status.SUCCESS
    assert skill.attempt == 1  # one back-off
    c = _corner_B(world, arm.pose)
    assert c[0] > first_x + 0.005 and abs(c[2]) < 2e-5  # on the real floor, further in
    heights = [_corner_B(world, T)[2] for T in arm.commands]
    top = max(range(len(heights)), key=lambda i: heights[i] if i > 3 else -1)
    assert heights[top] > 0.025 + 0.010  # it lifted well clear of what it had touched before moving in


def test_fails_hung_when_every_touch_is_far_above_the_floor():
    world = PlateWorld()
    constrain, wrench = world.floor_and_rails(0.030)
    arm = ScriptedArm(_hover(world), constrain, wrench)
    skill = PitchCornerContact()
    status, _, _ = run_skill(skill, arm, world)
    assert status is Status.FAILURE
    assert failure_mode() == "hung"
    assert skill.attempt == tracking_params().max_attempts


def test_fails_lost_contact_after_its_attempts_when_nothing_is_there():
    world = PlateWorld()
    arm = ScriptedArm(_hover(world))  # no floor at all
    p = tracking_params(max_attempts=2)
    skill = PitchCornerContact()
    status, _, ticks = run_skill(skill, arm, world, params=p)
    assert status is Status.FAILURE
    assert failure_mode() == "lost_contact"
    assert skill.attempt == 2
    lowest = min(_corner_B(world, T)[2] for T in arm.commands)
    assert lowest > -(p.max_descent_m + 0.002)  # the descent is bounded
    assert arm.holds >= 1  # and the arm was stopped
