"""The VME backend against the register-level emulator: a move through the registers, the budget, every fault."""

import contextlib
import time

import numpy as np
import pytest

from autoinsert.robot.cartesian import PositionLayer
from autoinsert.robot.interface import Lifecycle, LifecycleError, ValveCommand
from autoinsert.robot.vme import VmeConfig, VmeError, open_robot
from autoinsert.robot.vme.adc import AdcLayout
from autoinsert.robot.vme.link import AddressSpace, Status
from autoinsert.robot.vme.rt_loop import RtLoop
from autoinsert.robot.vme.tcp import ROLE_OBSERVER, TcpLink, parse_tcp_url
from sims.testbed import TestbedConfig
from autoinsert.robot.vme.observer import observer_judge
from sims.vme_emulator import EmulatorConfig, EmulatorServer, VmeEmulator, running_emulator


def _emulator(**kw):
    kw.setdefault("testbed", TestbedConfig(receptacle=None, seed=1))
    return running_emulator(EmulatorConfig(**kw))


@pytest.fixture
def rig():
    """A lock-step emulator and an active VmeRobot on it, unpaced (as fast as the physics)."""
    with _emulator() as srv:
        robot = open_robot(srv.url + "?rt=0")
        robot.configure()
        robot.activate()
        try:
            yield srv, robot
        finally:
            robot.shutdown()


def _drive(robot, volts, ticks):
    s = None
    for _ in range(ticks):
        robot.write(ValveCommand(tuple(volts)))
        s = robot.read()
        if s.faults:
            break
    return s


def _assert_failed_safe(srv, robot, state, fault):
    """Fault named, DACs zero and hydraulics off within one tick, lifecycle error."""
    em = srv.emulator
    assert fault in state.faults and robot.fault_detail.startswith(fault)
    assert state.hydraulics_on is False
    assert robot.lifecycle is Lifecycle.ERROR
    assert em.dac_words() == [0] * 6, "the DAC words were not zeroed in the detecting tick"
    assert not em.energized, "the solenoid was still energized after the detecting tick"
    # the next physics period runs with the solenoid off (and, when the PLCs run, the valves at zero)
    robot.write(ValveCommand((5.0,) * 6))  # ignored in error
    robot.read()
    tick, volts, energized = em.step_log[-1]
    assert energized is False
    if not em.faults.plc_stopped:
        assert volts == (0.0,) * 6
    assert robot.ignored_writes == 1


def test_vme_robot_follows_the_robot_interface_lifecycle_and_reads_the_arm(rig):
    srv, robot = rig
    assert robot.lifecycle is Lifecycle.ACTIVE and robot.period_s == pytest.approx(0.01)
    s1, s2 = robot.read(), robot.read()
    assert (s1.tick, s2.tick) == (1, 2) and s2.t_s == pytest.approx(0.02)
    assert s2.hydraulics_on is True and s2.faults == ()
    counts = s2.q_rad / (2 * np.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # whole resolver counts
    np.testing.assert_allclose(s2.q_rad, srv.emulator.testbed.truth().q_rad, atol=0.05)
    assert -1300 < s2.base_wrench[2] < -1000  # the arm's weight on the base sensor
    assert len(s2.wrist_bridges_v) == 8
    robot.deactivate()
    assert robot.lifecycle is Lifecycle.INACTIVE
    assert robot.read().hydraulics_on is False  # deactivating drops the solenoid; reading goes on
    with pytest.raises(LifecycleError, match=r"write\(\) needs state active, not 'inactive'"):
        robot.write(ValveCommand((0.0,) * 6))
    with pytest.raises(LifecycleError, match="cannot deactivate from state 'inactive'"):
        robot.deactivate()
    robot.activate()
    assert robot.lifecycle is Lifecycle.ACTIVE and robot.read().hydraulics_on is True
    robot.set_hydraulics(False)
    assert robot.read().hydraulics_on is False


def test_position_layer_moves_the_emulated_arm_through_the_registers(rig):
    srv, robot = rig
    tb = srv.emulator.testbed
    layer = PositionLayer(robot, "bsc")
    s0 = layer.start()
    p0 = tb.truth().tool_pose[:3, 3].copy()
    # the registers give whole resolver counts, near the true angles (the hidden arm errors are a degree or two)
    counts = s0.q_rad / (2 * np.pi / 4096)
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    np.testing.assert_allclose(s0.q_rad, tb.truth().q_rad, atol=0.05)
    target = layer.tool_pose()
    target[:3, 3] += [0.0, 0.0, 0.01]
    layer.command(target)
    for _ in range(150):
        s = layer.tick()
        assert not s.faults, robot.fault_detail
    moved = tb.truth().tool_pose[:3, 3] - p0
    assert moved[2] == pytest.approx(0.01, abs=0.0015) and np.linalg.norm(moved[:2]) < 0.002
    rep = robot.report()
    # the budget of the backend's docstring: 2 ADC set-up + 18 counts + heartbeat + 1 poll + 14 channels + 6 DACs + watchdog
    assert rep["transfers_per_tick_max"] == rep["transfers_per_tick_mean"] == 43 <= 50
    assert rep["count_rereads"] == 0  # lock-step: no PLC scan falls inside a tick's transfers
    assert rep["ticks"] == 151 and rep["faults"] == []
    assert s.hydraulics_on and s.wrist_bridges_v.shape == (8,) and np.all(np.isfinite(s.base_wrench))


def test_second_controller_is_refused_and_observers_get_truth_only(rig):
    srv, robot = rig
    host, port = parse_tcp_url(srv.url)
    with pytest.raises(VmeError, match="already has a controller connected") as exc:
        TcpLink(host, port)
    assert exc.value.status == Status.REFUSED and srv.refused == 1
    with TcpLink(host, port, role=ROLE_OBSERVER) as obs:
        truth = obs.truth()
        assert len(truth["q_rad"]) == 6 and truth["energized"] is True
        with pytest.raises(VmeError, match="refused"):
            obs.read16(AddressSpace.A24, 0x700018)  # observers cannot touch the registers
    with pytest.raises(VmeError, match="observers only"):
        robot.counter.link.truth()  # and the controller gets no truth
    s = robot.read()
    assert not s.faults  # the controller's session is unaffected


def test_loopback_only_by_default():
    em = VmeEmulator(EmulatorConfig(testbed=TestbedConfig(receptacle=None)))
    try:
        with pytest.raises(ValueError, match="listens on loopback only; '0.0.0.0' is not a loopback address"):
            EmulatorServer(em, "0.0.0.0", 0)
    finally:
        em.close()


def test_unmapped_addresses_answer_bus_error(rig):
    _, robot = rig
    link = robot.counter.link
    with pytest.raises(VmeError, match="VME read of A24 0x100000 failed \\(bus error\\)") as exc:
        link.read16(AddressSpace.A24, 0x100000)
    assert exc.value.status == Status.BUS_ERROR


def test_link_drop_fails_safe(rig):
    srv, robot = rig
    _drive(robot, [0.5, 0.5, -0.5, 0.3, 0.3, 0.3], 3)
    assert srv.emulator.energized and any(srv.emulator.dac_words())
    srv.drop_controller()
    robot.write(ValveCommand((0.5,) * 6))
    s = robot.read()
    assert "link_error" in s.faults and robot.lifecycle is Lifecycle.ERROR and not s.hydraulics_on
    em = srv.emulator
    assert em.dac_words() == [0] * 6 and not em.energized and np.all(em.applied_volts == 0)  # the emulator went safe at once


def test_bus_error_fails_safe_within_one_tick(rig):
    srv, robot = rig
    _drive(robot, [0.5] * 6, 3)
    srv.emulator.faults.bus_errors.add((AddressSpace.A16, AdcLayout().data_addr(9)))
    s = _drive(robot, [0.5] * 6, 1)
    _assert_failed_safe(srv, robot, s, "link_error")
    assert "bus error" in robot.fault_detail


def test_stale_heartbeat_fails_safe(rig):
    srv, robot = rig
    _drive(robot, [0.4] * 6, 3)
    srv.emulator.faults.plc_stopped = True
    s = _drive(robot, [0.4] * 6, 1)
    _assert_failed_safe(srv, robot, s, "heartbeat_stale")


def test_frozen_encoder_under_a_ramped_valve_fails_safe(rig):
    srv, robot = rig
    s = _drive(robot, [0.0, 1.5, 0, 0, 0, 0], 10)  # joint 2 moving: its count changes
    assert not s.faults
    srv.emulator.faults.frozen_encoders.add(1)
    for k in range(1, 40):  # the valve opens further, the count stays
        s = _drive(robot, [0.0, 1.5 + 0.1 * k, 0, 0, 0, 0], 1)
        if s.faults:
            break
    assert k < 20  # far past its friction with the load unchanged: it must be running
    _assert_failed_safe(srv, robot, s, "encoder_frozen")
    assert "joint 2" in robot.fault_detail


def _bsc_rig(receptacle=False):
    tb = TestbedConfig(seed=1) if receptacle else TestbedConfig(receptacle=None, seed=1)
    return _emulator(testbed=tb)


@pytest.mark.parametrize("joint", range(6))
def test_frozen_encoder_on_any_joint_is_caught_within_half_a_second_of_commanded_motion(joint):
    """BSC asks one joint for 5 deg/s; its counter is stuck from the first tick of the ramp."""
    from autoinsert.robot.bsc import BaseSensorControl

    with _bsc_rig() as srv:
        robot = open_robot(srv.url + "?rt=0")
        robot.configure()
        robot.activate()
        try:
            bsc = BaseSensorControl(period_s=0.01)
            s = robot.read()
            bsc.reset(s)
            q0 = s.q_rad.copy()
            for _ in range(20):
                robot.write(bsc.step(s, q0))
                s = robot.read()
            assert not s.faults
            srv.emulator.faults.frozen_encoders.add(joint)
            for k in range(1, 101):
                qd = q0.copy()
                qd[joint] += np.radians(5.0) * 0.01 * k
                robot.write(bsc.step(s, qd))
                s = robot.read()
                if s.faults:
                    break
            assert "encoder_frozen" in s.faults and k <= 50, f"joint {joint + 1}: not caught in {k} ticks"
            assert f"joint {joint + 1}" in robot.fault_detail
            _assert_failed_safe(srv, robot, s, "encoder_frozen")
        finally:
            robot.shutdown()


def test_no_frozen_encoder_alarm_holding_still_or_pushing_against_the_fixture():
    """Holding, then the plate driven 10-12 cm below the rails' top (it hangs on them): joints stall with their
    valves wound up, and the base sensor sees the load that holds them."""
    with _bsc_rig(receptacle=True) as srv:
        robot = open_robot(srv.url + "?rt=0")
        robot.configure()
        robot.activate()
        try:
            layer = PositionLayer(robot, "bsc")
            layer.start()
            home = layer.tool_pose()
            for _ in range(200):
                assert not layer.tick().faults
            for dz, ticks in ((-0.10, 500), (-0.12, 300)):
                target = home.copy()
                target[2, 3] += dz
                layer.command(target)
                for _ in range(ticks):
                    s = layer.tick()
                    assert not s.faults, robot.fault_detail
            assert srv.emulator.testbed.truth().contact_points, "the plate should be resting on the fixture"
            assert np.max(np.abs(robot._cmd)) > 1.0  # some valve is wound up against the fixture
        finally:
            robot.shutdown()


def test_frozen_encoder_under_the_position_layer_is_caught(rig):
    srv, robot = rig
    tb = srv.emulator.testbed
    layer = PositionLayer(robot, "bsc")
    layer.start()
    target = layer.tool_pose()
    target[:3, 3] += [0.05, 0.0, 0.05]
    layer.command(target)
    for _ in range(30):
        assert not layer.tick().faults
    q0 = tb.truth().q_rad.copy()
    srv.emulator.faults.frozen_encoders.add(1)
    for k in range(200):
        s = layer.tick()
        if s.faults:
            break
    assert k < 60 and "encoder_frozen" in s.faults
    assert abs(np.degrees(tb.truth().q_rad[1] - q0[1])) < 5.0  # how far the joint ran before the trip
    _assert_failed_safe(srv, robot, s, "encoder_frozen")


def test_stalled_encoder_copy_is_caught_in_two_ticks(rig):
    srv, robot = rig
    _drive(robot, [0.2] * 6, 2)
    srv.emulator.faults.stalled_copies.add(4)
    assert not _drive(robot, [0.2] * 6, 1).faults
    s = _drive(robot, [0.2] * 6, 1)
    _assert_failed_safe(srv, robot, s, "encoder_frozen")
    assert "joint 5: the PLC copy of its encoder stalled" in robot.fault_detail


def test_adc_that_never_finishes_fails_safe(rig):
    srv, robot = rig
    _drive(robot, [0.3] * 6, 2)
    srv.emulator.faults.adc_hang = True
    s = _drive(robot, [0.3] * 6, 1)
    _assert_failed_safe(srv, robot, s, "adc_timeout")
    assert robot.report()["transfers_per_tick_max"] <= 50


def test_plc_watchdog_trips_when_the_host_stops_commanding(rig):
    srv, robot = rig
    _drive(robot, [0.3] * 6, 2)
    for k in range(20):  # reads go on, but no new command: PLC 3 times out after 100 ms of open valves
        s = robot.read()
        if s.faults:
            break
    assert 9 <= k <= 11 and srv.emulator.watchdog_tripped
    _assert_failed_safe(srv, robot, s, "plc_watchdog")


def test_count_still_mid_copy_after_the_rereads_fails_safe():
    with _emulator(plc_scan_s=20e-6) as srv:
        robot = open_robot(srv.url + "?rt=0", VmeConfig(max_retries=0))
        robot.configure()
        robot.activate()
        try:
            srv.emulator.faults.word_interleave = True
            srv.emulator.faults.encoder_source = lambda scan: [scan % 2] * 6
            s = _drive(robot, [0.2] * 6, 50)
            _assert_failed_safe(srv, robot, s, "encoder_inconsistent")
        finally:
            robot.shutdown()


@contextlib.contextmanager
def _real_time_robot():
    """An emulator and an active robot on its real-time loop (10 ms), after its first read."""
    with _emulator() as srv:
        robot = open_robot(srv.url)
        robot.configure()
        robot.activate()
        try:
            robot.read()
            yield srv, robot
        finally:
            robot.shutdown()


def test_missed_deadline_with_open_valves_fails_safe():
    with _real_time_robot() as (srv, robot):
        time.sleep(0.05)  # a pause with the valves closed: counted, not a fault
        assert not robot.read().faults and robot.benign_misses == 1
        robot.write(ValveCommand((0.3,) * 6))
        assert not robot.read().faults
        robot.write(ValveCommand((0.3,) * 6))
        time.sleep(0.03)  # the loop stalls with the valves open
        s = robot.read()
        _assert_failed_safe(srv, robot, s, "deadline_miss")
        assert robot.report()["deadline_misses"] >= 2


def test_overrun_whose_write_lands_after_the_next_release_fails_safe():
    """The tick's computation overruns: its write lands after the next release, so the stale command that was in
    effect then (the one before, valves open) ran through the missed deadline: a fault, not a benign miss."""
    with _real_time_robot() as (srv, robot):
        robot.write(ValveCommand((0.3,) * 6))
        assert not robot.read().faults
        time.sleep(0.025)  # the controller's computation overruns by one and a half periods
        robot.write(ValveCommand((0.3,) * 6))
        s = robot.read()
        _assert_failed_safe(srv, robot, s, "deadline_miss")


def test_configure_recovers_from_a_fault(rig):
    srv, robot = rig
    srv.emulator.faults.adc_hang = True
    s = _drive(robot, [0.1] * 6, 1)
    assert "adc_timeout" in s.faults
    srv.emulator.faults.adc_hang = False
    robot.configure()
    robot.activate()
    s = _drive(robot, [0.1] * 6, 3)
    assert s.faults == () and s.hydraulics_on and robot.fault_detail is None


def test_configure_refuses_stopped_plcs_with_a_sentence():
    with _emulator() as srv:
        srv.emulator.faults.plc_stopped = True
        robot = open_robot(srv.url + "?rt=0")
        try:
            with pytest.raises(VmeError, match="the PMAC PLCs are not running .*load and enable PLC 1-3"):
                robot.configure()
            assert robot.lifecycle is Lifecycle.UNCONFIGURED
        finally:
            robot.shutdown()


def test_link_urls_are_validated():
    with pytest.raises(ValueError, match="unknown scheme 'http'"):
        open_robot("http://127.0.0.1:7600")
    with pytest.raises(ValueError, match="unknown option 'speed'"):
        open_robot("tcp://127.0.0.1:7600?speed=9")
    with pytest.raises(ValueError, match="the port must be a number"):
        open_robot("tcp://127.0.0.1")
    with pytest.raises(VmeError, match="no VME emulator answers at tcp://127.0.0.1:1 .*autoinsert hw emulate"):
        open_robot("tcp://127.0.0.1:1")


def test_observer_judge_reads_the_seat_check():
    with _emulator(testbed=TestbedConfig(seed=2)) as srv:
        check = observer_judge(srv.url)()
        assert check.seated is False and check.max_height_above_floor_m > 0.03  # held 60 mm above its seat


def test_rt_loop_keeps_absolute_deadlines_and_counts_misses():
    t = [0.0]
    sleeps = []

    def sleep(d):
        sleeps.append(d)
        t[0] += d

    loop = RtLoop(0.01, spin_s=0.0, gc_mode="normal", clock=lambda: t[0], sleep=sleep)
    loop.start()
    for busy in (0.002, 0.002, 0.004):
        t[0] += busy
        timing = loop.wait()
        assert not timing.missed and timing.release_s == pytest.approx(0.01 * timing.index)
    t[0] += 0.027  # overrun: entered 17 ms after release 4, so release 5 passed entirely
    timing = loop.wait()
    assert timing.missed and timing.index == 4 and timing.late_s == pytest.approx(0.017) and loop.skipped == 1
    t[0] += 0.001
    nxt = loop.wait()
    assert nxt.index == 6 and nxt.release_s == pytest.approx(0.06) and not nxt.missed  # the grid stayed
    s = loop.stats
    assert s.deadline_misses == 1 and s.worst_late_s == pytest.approx(0.017) and s.busy_max_s == pytest.approx(0.027)
    loop.stop()


def test_rt_loop_keeps_gc_out_and_restores_it():
    import gc
    import os

    assert gc.isenabled()
    policy = os.sched_getscheduler(0)
    loop = RtLoop(0.001, fifo_priority=10)
    loop.start()
    assert not gc.isenabled()
    for _ in range(5):
        loop.wait()
    if os.sched_getscheduler(0) == os.SCHED_FIFO:  # the OS let it: the process runs FIFO at the asked priority
        assert loop.sched == "SCHED_FIFO 10" and os.sched_getparam(0).sched_priority == 10
    else:  # refused (no CAP_SYS_NICE / RLIMIT_RTPRIO): said so, and the process's policy was left alone
        assert loop.sched == "SCHED_OTHER (SCHED_FIFO not permitted)"
        assert os.sched_getscheduler(0) == policy
    loop.stop()
    assert gc.isenabled() and loop.sched == "SCHED_OTHER"
    assert os.sched_getscheduler(0) == policy  # restored
