"""``hw emulate`` as a separate process, a controller run through it, ``hw probe``, and bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from autoinsert.robot.cartesian import PositionLayer
from autoinsert.robot.vme import open_robot
from autoinsert.cli import build_parser

def _parser():
    return build_parser()  # hw probe/theodolite are the CLI's own; hw emulate comes from the pybullet backend


@pytest.fixture
def emulator_process():
    proc = subprocess.Popen([sys.executable, "-m", "autoinsert.cli", "hw", "emulate", "--port", "0", "--once",
                             "--seed", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("tcp://127.0.0.1:"), proc.stderr.read()
        yield proc, url
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)


def test_a_short_run_through_a_separate_emulator_process(emulator_process):
    proc, url = emulator_process
    robot = open_robot(url + "?rt=0")
    robot.configure()
    robot.activate()
    layer = PositionLayer(robot, "bsc")
    layer.start()
    target = layer.tool_pose()
    target[:3, 3] += [0.0, 0.0, -0.005]
    layer.command(target)
    for _ in range(100):
        s = layer.tick()
        assert not s.faults, robot.fault_detail
    believed = layer.tool_pose()[:3, 3]
    assert np.linalg.norm(believed - target[:3, 3]) < 0.002
    assert robot.report()["transfers_per_tick_max"] <= 50
    robot.shutdown()
    assert proc.wait(timeout=10) == 0  # --once: the emulator exits when its controller leaves


def test_hw_probe_reads_the_rack(emulator_process, capsys):
    _, url = emulator_process
    args = _parser().parse_args(["hw", "probe", "--link", url, "--ticks", "5", "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["faults"] == [] and len(out["q_deg"]) == 6 and out["transfers_per_tick_max"] <= 50
    assert -1300 < out["base_wrench"][2] < -1000  # the arm's weight on the AMTI sensor, through the ADC


@pytest.mark.parametrize(
    "argv, message",
    [
        (["hw", "emulate", "--host", "0.0.0.0", "--port", "0"], "listens on loopback only"),
        (["hw", "emulate", "--clearance-mm", "-1"], "--clearance-mm must be between 0 and 50 mm"),
        (["hw", "probe", "--link", "ftp://x", "--ticks", "1"], "unknown scheme 'ftp'"),
        (["hw", "probe", "--link", "tcp://127.0.0.1:7600", "--ticks", "0"], "--ticks must be at least 1"),
    ],
)
def test_bad_input_is_a_value_error_with_a_sentence(argv, message):
    args = _parser().parse_args(argv)
    with pytest.raises(ValueError, match=message):
        args.func(args)


def test_autoinsert_run_drives_an_insertion_through_the_register_path(emulator_process, sim_calibration_files, capsys):
    """`autoinsert run TREE --robot vme --link tcp://...`: the same tree and BSC+GEC layer, over the emulator (with
    the simulator's calibrations, which an emulator run takes only when told to)."""
    from autoinsert.cli import main

    proc, url = emulator_process
    wrist, gec = sim_calibration_files
    assert main(["run", "exploratory", "--robot", "vme", "--link", url + "?rt=0", "--wrist", wrist, "--gec", gec,
                 "--allow-sim-calibration", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verified_by"] == ["the tree's VerifySeated", "the emulator's truth"] and out["fault"] is None
    assert out["ticks"] > 50 and out["sim_time_s"] > 0.5  # it ran through the link, tick by tick
    assert out["transfers_per_tick_max"] <= 50
    # seeded (emulator seed 4): the tree finds the floor and rails but cannot seat the plate on this testbed
    # (README: the arm cannot place it to the 1 mm clearance) and gives up with the plate on a rail's edge
    assert out["success"] is False and out["tree_status"] == "FAILURE"
    assert out["failure_mode"] == "hung"
    assert out["detail"].startswith("tree failed (hung); truth: a corner is")
    assert 8000 <= out["ticks"] <= 10500  # measured 9101 (91.5 s): a whole search, ended long before the timeout
    assert out["peak_force_n"] < out["force_limit_n"] == 400.0
    assert proc.wait(timeout=30) == 0
