"""Drop test of the fixture alone (sims.drop): a free plate lowered level at a fixed yaw seats or hangs."""

from __future__ import annotations

import dataclasses
import math

import pytest

from autoinsert.fixture import PlateGeometry, ReceptacleGeometry
from autoinsert.robot.model import ModelError
from sims.drop import DropResult, drop_plate

RAIL_TOP_M = ReceptacleGeometry().rail_m
SEAT_TOL_M = 0.0005  # testbed.md: lower face on the floor within 0.5 mm


def _yaw(r: DropResult) -> float:
    T = r.pose_in_receptacle
    return math.atan2(T[1, 0], T[0, 0])


@pytest.mark.parametrize(
    ("yaw_deg", "clearance_m"),
    [(0.0, 0.001), (0.05, 0.001), (0.2, 0.005)],
)
def test_plate_below_the_c_over_l_yaw_seats(yaw_deg: float, clearance_m: float) -> None:
    r = drop_plate(math.radians(yaw_deg), clearance_m)
    assert r.seated
    assert r.outcome == "seated"
    assert r.max_height_above_floor_m <= SEAT_TOL_M
    # It went all the way down on the constraint: the rails never stopped it.
    assert abs(r.released_height_m) <= SEAT_TOL_M
    assert abs(_yaw(r) - math.radians(yaw_deg)) < math.radians(0.01)
    assert abs(r.pose_in_receptacle[0, 3]) < clearance_m / 2
    assert abs(r.pose_in_receptacle[1, 3]) < clearance_m / 2


@pytest.mark.parametrize("yaw_deg", [0.5, 1.0])
def test_plate_above_the_c_over_l_yaw_hangs_on_a_rail(yaw_deg: float) -> None:
    r = drop_plate(math.radians(yaw_deg), 0.001)
    assert not r.seated
    assert r.outcome == "hung"
    assert abs(r.released_height_m - RAIL_TOP_M) < 0.001
    assert abs(r.max_height_above_floor_m - RAIL_TOP_M) < 0.001
    assert "outside the rails" in r.detail


def test_the_yaw_limit_is_about_c_over_l() -> None:
    c = 0.001
    limit = c / PlateGeometry().length_m  # 0.98 mrad = 0.056 deg
    below = drop_plate(0.95 * limit, c)
    above = drop_plate(1.25 * limit, c)
    assert abs(below.released_height_m) <= SEAT_TOL_M  # passes between the rails
    assert abs(above.released_height_m - RAIL_TOP_M) < 0.001  # stopped on the rail tops


@pytest.mark.parametrize(("offset_m", "outcome"), [((0.0003, 0.0), "seated"), ((0.0, -0.0003), "seated"), ((0.001, 0.0), "hung")])
def test_lateral_offset_against_half_the_clearance(offset_m: tuple[float, float], outcome: str) -> None:
    r = drop_plate(0.0, 0.001, offset_xy_m=offset_m)
    assert r.outcome == outcome


def test_forces_are_bounded_and_include_the_weight() -> None:
    r = drop_plate(0.0, 0.001, max_force_n=300.0)
    weight = PlateGeometry().mass_kg * 9.81
    assert r.peak_normal_force_n >= weight
    # Quasi-static bound (weight + constraint force) plus the 20 mm/s landing impulse over one 1 ms step.
    assert r.peak_lowering_force_n < weight + 300.0 + PlateGeometry().mass_kg * 0.02 / 0.001 + 100.0
    assert r.sim_time_s > 1.0


def test_result_is_frozen() -> None:
    r = drop_plate(0.0, 0.005, settle_s=0.2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.seated = False  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs",
    [{"yaw_rad": math.nan}, {"yaw_rad": 0.0, "lower_speed_m_s": 0.0}, {"yaw_rad": 0.0, "max_force_n": -1.0}, {"yaw_rad": 0.0, "offset_xy_m": (0.0,)}],
)
def test_bad_arguments_are_refused(kwargs: dict) -> None:
    with pytest.raises(ModelError):
        drop_plate(**kwargs)
