"""The hardware commissioning path on the emulator: calibrate wrist -> hw theodolite -> calibrate gec -> run.

A real arm must never run on a simulator's calibrations: ``run --robot vme`` requires the arm's own wrist
and GEC files and checks where each was identified (autoinsert.provenance).
"""

import json

import pytest

from autoinsert.cli import main
from sims.vme_emulator import running_emulator


def _err(capsys):
    return capsys.readouterr().err.strip()


def test_a_vme_run_without_the_arms_calibrations_is_refused(capsys):
    assert main(["run", "exploratory", "--robot", "vme", "--link", "tcp://127.0.0.1:9"]) == 2
    assert _err(capsys) == ("autoinsert: error: --robot vme needs the arm's own calibrations: --wrist FILE and --gec "
                            "FILE missing (identify them with autoinsert calibrate wrist --robot vme --link URL and "
                            "autoinsert calibrate gec LOG)")
    assert main(["run", "exploratory", "--robot", "vme", "--link", "tcp://127.0.0.1:9", "--wrist", "w.json"]) == 2
    assert "--gec FILE missing" in _err(capsys)


def test_simulator_calibrations_are_refused_unless_allowed_on_the_emulator(sim_calibration_files, capsys):
    wrist, gec = sim_calibration_files
    argv = ["run", "exploratory", "--robot", "vme", "--wrist", wrist, "--gec", gec]
    assert main(argv + ["--link", "tcp://127.0.0.1:9"]) == 2
    err = _err(capsys)
    assert f"the wrist calibration {wrist} was identified on the testbed (hung-mass experiment on the pybullet " \
           "testbed, seed 0), not on this arm" in err
    assert "or pass --allow-sim-calibration for an emulator run" in err
    assert main(argv + ["--link", "vme:///dev/bus/vme"]) == 2
    assert "not on this arm" in _err(capsys)  # hardware: refused, and no flag can change that
    assert main(argv + ["--link", "vme:///dev/bus/vme", "--allow-sim-calibration"]) == 2
    assert "--allow-sim-calibration is for emulator links only" in _err(capsys)


def test_simulated_receptacle_options_are_refused_on_hardware(sim_calibration_files, capsys):
    wrist, gec = sim_calibration_files
    argv = ["run", "exploratory", "--robot", "vme", "--link", "vme:///dev/bus/vme", "--wrist", wrist, "--gec", gec]
    assert main(argv + ["--misalign", "-3,0,0,0,0,0"]) == 2
    assert "--misalign places a simulated receptacle" in _err(capsys)
    assert main(argv + ["--seed", "3"]) == 2
    assert "--seed seeds a simulator's noise" in _err(capsys)


def test_a_hung_mass_design_that_overloads_the_wrist_is_refused_before_anything_moves(capsys, tmp_path):
    argv = ["calibrate", "wrist", "--robot", "vme", "--link", "tcp://127.0.0.1:9", "--masses", "25",
            "-o", str(tmp_path / "w.json")]
    assert main(argv) == 2
    err = _err(capsys)
    assert "the hung-mass design asks joint 6 for" in err and "of its 68 Nm rating; at most 10%" in err
    assert not (tmp_path / "w.json").exists()


@pytest.mark.slow  # about 2 minutes on one core; benchmarks/commissioning.py runs the whole-size chain
def test_commissioning_on_the_emulator_end_to_end(tmp_path, capsys):
    """calibrate wrist (hung masses through the link) -> hw theodolite -> calibrate gec -> run with those files.

    Each procedure in a short version, and the run cut at 5 s by the tree's own total timeout; the whole
    procedures and a whole run: benchmarks/commissioning.py (docs/benchmarks.md, "Commissioning")."""
    w, log, g, cfg = tmp_path / "wrist.json", tmp_path / "poses.csv", tmp_path / "gec.json", tmp_path / "t.yaml"
    cfg.write_text("total_timeout_s: 5\n")
    with running_emulator() as server:
        link = server.url + "?rt=0"
        assert main(["calibrate", "wrist", "--robot", "vme", "--link", link, "--orientations", "3",
                     "--readings", "5", "-o", str(w), "--json"]) == 0
        cal = json.loads(capsys.readouterr().out)
        assert cal["provenance"] == {"source": "emulator", "detail": f"hung-mass procedure through {link}"}
        assert cal["n_samples"] == 24
        assert cal["payload"]["mass_kg"] == pytest.approx(18.0, abs=0.3)  # the plate, identified through the link
        assert main(["hw", "theodolite", "--link", link, "-n", "12", "-o", str(log)]) == 0
        capsys.readouterr()
        assert main(["calibrate", "gec", str(log), "--order", "0", "--holdout-fraction", "0", "-o", str(g),
                     "--json"]) == 0
        fit = json.loads(capsys.readouterr().out)
        assert fit["provenance"]["source"] == "emulator" and fit["targets"] == 3 and fit["n_fit"] == 12
        assert fit["rms_fit_after_m"] < 0.25 * fit["rms_fit_before_m"]
        assert main(["run", "exploratory", "--robot", "vme", "--link", link, "--wrist", str(w), "--gec", str(g),
                     "--config", str(cfg), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
    assert out["link"] == "emulator" and out["fault"] is None and out["failure_mode"] == "timeout"
    assert out["verified_by"] == ["the tree's VerifySeated", "the emulator's truth"]
    assert 4.5 <= out["sim_time_s"] <= 6.0 and out["peak_force_n"] < out["force_limit_n"]
