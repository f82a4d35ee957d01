"""The fault monitors on scripted signals: each fault shows within its ticks, fault-free signals never trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autoinsert.robot.model import default_model
from autoinsert.robot.monitors import (ADC_FULL_SCALE_V, LIVE_TICKS, VALVE_FULL_OPEN_V, ChannelMonitor,
                                       ForceAgreementMonitor, JointMonitor, MonitorLimits)

RNG = np.random.default_rng(11)
MODEL = default_model()
COUNT = 2 * math.pi / MODEL.resolver_counts_per_rev


def _noisy(n, k=8):
    return [RNG.normal(0.0, 0.01, k) for _ in range(n)]


def _first(monitor, readings):
    """Index and names of the first reading with faults (None, () when none)."""
    for i, r in enumerate(readings):
        f = monitor.update(r)
        if f:
            return i, f
    return None, ()


def test_noisy_readings_never_trip():
    assert _first(ChannelMonitor("wrist", ADC_FULL_SCALE_V), _noisy(2000)) == (None, ())


def test_a_repeated_whole_reading_is_frozen_within_two_ticks():
    r = _noisy(30)
    readings = r + [r[-1]] * 5
    i, f = _first(ChannelMonitor("wrist", ADC_FULL_SCALE_V), readings)
    assert (i, f) == (31, ("wrist_frozen",))  # the 2nd repeat


def test_one_channel_held_is_stuck_within_three_ticks():
    r = _noisy(40)
    for k in range(30, 40):
        r[k] = r[k].copy()
        r[k][4] = r[29][4]
    i, f = _first(ChannelMonitor("wrist", ADC_FULL_SCALE_V), r)
    assert f == ("wrist_stuck ch5",) and 32 <= i <= 33  # 3 repeats, 4 while the channel's history is short


def test_a_quantized_channel_that_repeats_often_needs_a_longer_run():
    rng = np.random.default_rng(5)
    lsb = 0.01
    quiet = [np.round(np.concatenate([rng.normal(0, 0.01, 5), rng.normal(0, 0.4 * lsb, 1)]) / lsb) * lsb
             for _ in range(5000)]  # channel 6: noise under one count, repeats about half the time
    assert _first(ChannelMonitor("base", None), quiet) == (None, ())


def test_a_source_that_never_changed_every_tick_is_not_watched_for_repeats():
    steps = [np.zeros(6)] * 30 + [np.full(6, 900.0)] * 30  # a scripted double: constant, one step
    assert _first(ChannelMonitor("wrist", None), steps) == (None, ())
    assert LIVE_TICKS > 1


def test_full_scale_held_is_saturated_on_its_second_tick_and_one_spike_is_not():
    r = _noisy(20)
    r[8] = r[8].copy()
    r[8][2] = 1.3 * ADC_FULL_SCALE_V  # an impact's spike: one reading
    for k in (12, 13, 14):
        r[k] = r[k].copy()
        r[k][2] = ADC_FULL_SCALE_V
    assert _first(ChannelMonitor("wrist", ADC_FULL_SCALE_V), r) == (13, ("wrist_saturated ch3",))


def _joint_run(n, q_step=None, u=None):
    """A joint monitor fed ``n`` ticks at rest (or stepping by ``q_step`` rad/tick, commanded ``u`` V)."""
    jm = JointMonitor(MODEL, 0.01)
    q = np.zeros(6)
    out = []
    for k in range(n):
        if q_step is not None:
            q = q + q_step(k)
        out.append(jm.update(0.01 * k, np.round(q / COUNT) * COUNT, None if u is None else u(k)))
    return out


def test_a_count_jump_no_joint_can_make_is_seen_in_its_tick():
    steps = _joint_run(20, lambda k: np.array([0, 0, 44 * COUNT, 0, 0, 0]) if k == 10 else np.zeros(6),
                       lambda k: np.zeros(6))
    assert next(k for k, f in enumerate(steps) if f) == 10 and steps[10][0].startswith("resolver_jump j3 +44")


def test_the_top_speed_commanded_is_no_jump():
    w = np.array([j.max_speed_rad_s for j in MODEL.joints])
    steps = _joint_run(50, lambda k: w * 0.01, lambda k: np.full(6, VALVE_FULL_OPEN_V))
    assert not any(steps)


def test_a_joint_moving_against_its_valve_is_uncommanded_within_three_ticks():
    w = MODEL.joints[1].max_speed_rad_s
    moving = lambda k: np.array([0, 0.3 * w * 0.01, 0, 0, 0, 0]) if k >= 10 else np.zeros(6)  # noqa: E731
    steps = _joint_run(30, moving, lambda k: np.array([0, -2.0, 0, 0, 0, 0]))
    first = next(k for k, f in enumerate(steps) if f)
    assert 10 <= first <= 13 and steps[first][0].startswith("joint_uncommanded j2 +")


def test_a_joint_as_fast_as_its_valve_opens_is_fine():
    w = MODEL.joints[1].max_speed_rad_s
    steps = _joint_run(60, lambda k: np.array([0, 0.3 * w * 0.01, 0, 0, 0, 0]),
                       lambda k: np.array([0, 0.3 * VALVE_FULL_OPEN_V, 0, 0, 0, 0]))
    assert not any(steps)


def test_a_joint_that_does_not_move_under_a_full_command_is_not_following():
    lim = MonitorLimits()
    steps = _joint_run(60, lambda k: np.zeros(6), lambda k: np.array([0, 0, 10.0, 0, 0, 0]))
    first = next(k for k, f in enumerate(steps) if f)
    assert first == lim.lag_ticks and steps[first] == ("joint_not_following j3",)


def test_a_long_period_is_an_overrun():
    jm = JointMonitor(MODEL, 0.01)
    assert jm.update(0.00, np.zeros(6), None) == ()
    assert jm.update(0.01, np.zeros(6), None) == ()
    assert jm.update(0.05, np.zeros(6), None) == ("overrun 40 ms",)


WEIGHT_N = np.array([0.0, 0.0, -1137.0])  # the arm's weight on its base


def _agreement(contact, wrist_extra, n=600):
    """Tick of the first verdict (None) and the verdicts, for a contact force profile ``contact(k)`` that both
    sensors feel and ``wrist_extra(k)`` that only the wrist reads; the wrist's noise is its 5 N a reading."""
    m = ForceAgreementMonitor()
    for k in range(n):
        c = np.asarray(contact(k), dtype=float)
        base = WEIGHT_N + c + RNG.normal(0.0, 1.0, 3)
        wrist = c + np.asarray(wrist_extra(k), dtype=float) + RNG.normal(0.0, 5.0, 3)
        f = m.update(base, wrist)
        if f:
            return k, f
    return None, ()


def test_contact_both_sensors_feel_is_no_disagreement():
    onset = lambda k: [0.0, 0.0, 0.0] if k < 200 else [30.0, -20.0, 250.0]  # noqa: E731
    assert _agreement(onset, lambda k: 0.0) == (None, ())


def test_a_wrist_bias_step_the_base_does_not_feel_is_told_within_the_window():
    k, f = _agreement(lambda k: [0.0, 0.0, 80.0], lambda k: [0.0, -40.0, 0.0] if k >= 300 else 0.0)
    w = MonitorLimits().agreement_window_ticks
    # the newer window's mean reaches the 25 N limit once 25/40 of it holds the bias
    assert k is not None and 300 + 0.5 * w <= k <= 300 + 0.8 * w and f[0].startswith("wrist_base_disagree")


def test_a_bias_under_the_limit_passes():
    assert _agreement(lambda k: 0.0, lambda k: [15.0, 0.0, 0.0] if k >= 300 else 0.0) == (None, ())


@pytest.mark.parametrize("field, value", [("frozen_ticks", 0), ("lag_volts", -1.0), ("motion_margin_speed", math.inf),
                                          ("agreement_window_ticks", 0), ("agreement_limit_n", 0.0)])
def test_limits_name_the_bad_field(field, value):
    with pytest.raises(ValueError, match=f"MonitorLimits.{field}"):
        MonitorLimits(**{field: value})


@pytest.mark.parametrize("slip_mrad, fault", [(5.0, False), (8.0, True)])
def test_the_slip_margin_is_in_12_bit_counts_with_16_bit_resolvers(slip_mrad, fault):
    """A slip of a joint against its (closed) valve is judged in radians: 2 counts of the 12-bit converters
    (3.07 mrad) plus the load droop (2.9 mrad for joint 3 over the window), whatever the converters' resolution.
    With the margin in 16-bit counts (0.19 mrad) the 5 mrad slip, 52 of those counts, was a fault."""
    from dataclasses import replace

    model = replace(MODEL, resolver_counts_per_rev=2 ** 16)
    count = 2.0 * math.pi / 2 ** 16
    jm = JointMonitor(model, 0.01)
    q = np.zeros(6)
    found = []
    for k in range(20):
        if k == 10:
            q = q + np.array([0, 0, slip_mrad * 1e-3, 0, 0, 0])
        found.extend(jm.update(0.01 * k, np.round(q / count) * count, np.zeros(6)))
    assert bool(found) is fault
    if fault:
        assert found[0].startswith("joint_uncommanded j3 +")
