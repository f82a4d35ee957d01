"""The admittance of the position layer: known answers of the spring-damper, frames, validation."""

import math

import numpy as np
import pinocchio as pin
import pytest

from autoinsert.robot.compliance import (STIFF, Admittance, AdmittanceState, Compliance, admittance_step,
                                         offset_in_tool, wrench_in_frame)
from autoinsert.robot.model import ModelError

DT = 0.01


def _run(c, wrench, ticks):
    st = AdmittanceState()
    for _ in range(ticks):
        st = admittance_step(st, np.asarray(wrench, float), c, DT)
    return st


def test_a_force_regulated_axis_moves_at_the_force_error_over_the_damping():
    c = Compliance(damping=(STIFF, STIFF, 1e4, STIFF, STIFF, STIFF), wrench_n=(0, 0, 50.0, 0, 0, 0), filter_s=0.0)
    st = _run(c, np.zeros(6), 100)  # nothing pushes back yet: the set-point descends at 50 N / 1e4 N s/m = 5 mm/s
    assert st.offset[2] == pytest.approx(-0.005, rel=1e-12)
    assert np.count_nonzero(st.offset) == 1  # stiff axes never move
    held = _run(c, [0, 0, 50.0, 0, 0, 0], 100)  # the floor pushes back with the wanted 50 N: it stays
    assert held.offset[2] == 0.0


def test_a_spring_axis_settles_at_the_force_over_the_stiffness():
    c = Compliance(damping=(200.0,) + (STIFF,) * 5, stiffness=(1e3, 0, 0, 0, 0, 0), filter_s=0.0)
    st = _run(c, [5.0, 0, 0, 0, 0, 0], 2000)  # time constant D / K = 0.2 s, 20 s of it
    assert st.offset[0] == pytest.approx(5.0 / 1e3, rel=1e-9)  # inside the 10 mm clamp


def test_offsets_are_clamped_and_the_filter_lags_a_step():
    c = Compliance(damping=(1.0,) * 6, max_offset_m=0.002, max_offset_rad=0.01, filter_s=0.05)
    st = _run(c, [100.0, 0, 0, 0, 0, 50.0], 50)
    assert np.linalg.norm(st.offset[:3]) == pytest.approx(0.002)
    assert np.linalg.norm(st.offset[3:]) == pytest.approx(0.01)
    one = admittance_step(AdmittanceState(wrench=np.zeros(6)), np.full(6, 10.0), c, DT)
    assert one.wrench[0] == pytest.approx(10.0 * (1 - math.exp(-DT / 0.05)))


def test_wrench_and_offset_change_frames_consistently():
    C = np.eye(4)
    C[:3, :3] = pin.exp3(np.array([0.0, 0.0, math.pi / 2]))
    C[:3, 3] = [0.3, 0.0, -0.1]
    w = wrench_in_frame(np.array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0]), C)
    np.testing.assert_allclose(w[:3], [2.0, -1.0, 3.0], atol=1e-12)  # axes turned 90 deg about z
    # about C's origin a force through the tool origin has the moment -p x F, in C's axes
    np.testing.assert_allclose(w[3:], C[:3, :3].T @ -np.cross(C[:3, 3], [1.0, 2.0, 3.0]), atol=1e-12)
    # a pure rotation about C leaves C's origin where it was (the plate pivots about it, not about the grip)
    D = offset_in_tool(np.array([0, 0, 0, 0.01, 0.02, 0.0]), C)
    np.testing.assert_allclose(D @ C[:, 3], C[:, 3], atol=1e-12)


def test_admittance_of_an_arm_is_stiff_until_told_and_uses_the_plate_frame():
    frame = np.eye(4)
    frame[:3, 3] = [0.1, 0.0, -0.05]
    adm = Admittance(frame)
    np.testing.assert_array_equal(adm.step(np.ones(6), DT), np.eye(4))
    adm.set(Compliance(damping=(STIFF, STIFF, 1e3, STIFF, STIFF, STIFF), filter_s=0.0))
    D = adm.step(np.array([0, 0, 10.0, 0, 0, 0]), DT)
    np.testing.assert_allclose(D[:3, 3], [0, 0, 10.0 / 1e3 * DT], atol=1e-15)


def _banded():
    """z force-regulated at 50 N, creeping at most 1 mm/s, holding once there until the push leaves 42-95 N."""
    return Compliance(damping=(STIFF, STIFF, 1e3, STIFF, STIFF, STIFF), wrench_n=(0, 0, 50.0, 0, 0, 0), filter_s=0.0,
                      hold_below=(0, 0, 8.0, 0, 0, 0), hold_above=(0, 0, 45.0, 0, 0, 0),
                      max_rate=(STIFF, STIFF, 1e-3, STIFF, STIFF, STIFF))


def test_a_banded_axis_creeps_at_its_rate_limit_then_holds_in_its_band():
    c, st = _banded(), AdmittanceState()
    for _ in range(100):  # nothing pushes back: 50 N / 1e3 N s/m would be 50 mm/s; the limit makes it 1 mm/s
        st = admittance_step(st, np.zeros(6), c, DT)
    assert st.offset[2] == pytest.approx(-1e-3, rel=1e-12) and not st.holding[2]
    st = admittance_step(st, np.array([0, 0, 52.0, 0, 0, 0]), c, DT)  # the push reached 50 N: hold from here
    assert st.holding[2] and st.offset[2] == pytest.approx(-1e-3, rel=1e-12)
    for f in (60.0, 43.0, 94.0, 80.0):  # anywhere in the band the set-point stays
        st = admittance_step(st, np.array([0, 0, f, 0, 0, 0]), c, DT)
        assert st.holding[2] and st.offset[2] == pytest.approx(-1e-3, rel=1e-12)
    st = admittance_step(st, np.array([0, 0, 120.0, 0, 0, 0]), c, DT)  # above it: back off, at the limit
    assert not st.holding[2] and st.offset[2] == pytest.approx(-1e-3 + 1e-5, rel=1e-9)
    st = admittance_step(st, np.array([0, 0, 90.0, 0, 0, 0]), c, DT)  # back in the band, not yet at 50 N: on
    assert not st.holding[2]
    st = admittance_step(st, np.array([0, 0, 48.0, 0, 0, 0]), c, DT)  # crossed 50 N on the way down: hold again
    assert st.holding[2]
    st = admittance_step(st, np.array([0, 0, 20.0, 0, 0, 0]), c, DT)  # fell below the band: creep down again
    assert not st.holding[2] and st.offset[2] < -1e-3 + 2e-5


def test_the_plain_admittance_never_holds():
    c = Compliance(damping=(STIFF, STIFF, 1e4, STIFF, STIFF, STIFF), wrench_n=(0, 0, 50.0, 0, 0, 0), filter_s=0.0)
    assert not c.banded and _banded().banded
    st = AdmittanceState()
    for f in (0.0, 60.0, 40.0):
        st = admittance_step(st, np.array([0, 0, f, 0, 0, 0]), c, DT)
        assert not st.holding.any()


def test_the_arm_admittance_says_when_an_axis_begins_or_ends_holding_and_rebases():
    adm = Admittance(np.eye(4))
    adm.set(_banded())
    adm.step(np.zeros(6), DT)
    adm.step(np.zeros(6), DT)
    assert not adm.switched and adm.state.offset[2] < 0
    adm.step(np.array([0, 0, 55.0, 0, 0, 0]), DT)
    assert adm.switched
    adm.rebase()
    assert np.all(adm.state.offset == 0) and adm.state.holding[2]
    adm.step(np.array([0, 0, 55.0, 0, 0, 0]), DT)
    assert not adm.switched


@pytest.mark.parametrize("kwargs, message", [
    ({"hold_below": (0, 0, -1.0, 0, 0, 0)}, r"Compliance.hold_below\[2\] \(z\): expected a number >= 0, got -1.0"),
    ({"max_rate": (0.0,) * 6}, r"Compliance.max_rate\[0\] \(x\): expected a number > 0 \(inf: stiff\), got 0.0"),
    ({"damping": (0.0,) * 6}, r"Compliance.damping\[0\] \(x\): expected a number > 0 \(inf: stiff\), got 0.0"),
    ({"stiffness": (0, 0, 0, 0, 0, -1.0)}, r"Compliance.stiffness\[5\] \(yaw\): expected a number >= 0, got -1.0"),
    ({"stiffness": (math.inf,) * 6}, r"Compliance.stiffness\[0\] \(x\)"),
    ({"wrench_n": (0.0,) * 5}, r"Compliance.wrench_n: expected 6 finite values"),
    ({"max_offset_m": -1.0}, r"Compliance.max_offset_m: expected a finite number >= 0, got -1.0"),
])
def test_bad_compliance_names_the_field_and_the_value(kwargs, message):
    with pytest.raises(ModelError, match=message):
        Compliance(**kwargs)
