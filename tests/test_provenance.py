"""Which calibrations may drive which arm (autoinsert.provenance) and how the files record it."""

import json

import pytest

from autoinsert.provenance import CalibrationRefused, Provenance, check_calibration


@pytest.mark.parametrize("source", ["hardware", "measured"])
def test_the_real_arm_runs_on_its_own_calibrations(source):
    check_calibration("wrist", "w.json", Provenance(source), "hardware")  # no exception


@pytest.mark.parametrize("source", ["testbed", "emulator", "unknown"])
def test_the_real_arm_refuses_anything_else(source):
    with pytest.raises(CalibrationRefused, match=f"the wrist calibration w.json was identified on the {source}"):
        check_calibration("wrist", "w.json", Provenance(source), "hardware")


def test_allow_sim_calibration_is_refused_on_hardware():
    with pytest.raises(CalibrationRefused, match="--allow-sim-calibration is for emulator links only"):
        check_calibration("GEC", "g.json", Provenance("hardware"), "hardware", allow_sim_calibration=True)


@pytest.mark.parametrize("source, ok", [("emulator", True), ("hardware", True), ("measured", True),
                                        ("testbed", False), ("unknown", False)])
def test_the_emulator_takes_link_calibrations_and_sim_ones_only_when_told(source, ok):
    if ok:
        check_calibration("GEC", "g.json", Provenance(source), "emulator")
    else:
        with pytest.raises(CalibrationRefused, match="or pass --allow-sim-calibration for an emulator run"):
            check_calibration("GEC", "g.json", Provenance(source), "emulator")
        check_calibration("GEC", "g.json", Provenance(source), "emulator", allow_sim_calibration=True)


def test_provenance_is_validated_and_old_files_are_unknown():
    with pytest.raises(ValueError, match="Provenance.source: expected one of testbed, emulator, hardware, measured, "
                                         "unknown, got 'moon'"):
        Provenance("moon")
    assert Provenance.from_json(None).source == "unknown"
    with pytest.raises(ValueError, match="cal.json: provenance must be an object with a 'source'"):
        Provenance.from_json("testbed", "cal.json")


def test_gec_files_carry_the_log_source_and_old_files_load_as_unknown(tmp_path):
    import numpy as np

    from autoinsert.measurement_logs import read_pose_log, write_pose_log
    from autoinsert.robot.gec import GECModel, fit_gec
    from autoinsert.robot.model import default_model
    from autoinsert.robot.theodolite import sample_configurations
    from sims.theodolite import theodolite_log

    model = default_model()
    log = theodolite_log(sample_configurations(70, np.random.default_rng(3)), ["plate"] * 70, seed=3)
    path = tmp_path / "poses.csv"
    write_pose_log(path, log)
    back = read_pose_log(path, model)
    assert back.source == "testbed"  # the simulated theodolite says so in the log's source column
    gec = fit_gec(back, 0)
    assert gec.provenance == Provenance("testbed", str(path))
    gec.save(tmp_path / "g.json")
    assert GECModel.load(tmp_path / "g.json").provenance.source == "testbed"
    raw = json.loads((tmp_path / "g.json").read_text())
    del raw["provenance"]
    (tmp_path / "old.json").write_text(json.dumps(raw))
    assert GECModel.load(tmp_path / "old.json").provenance.source == "unknown"
    # a log that names no source (the user's own measurements) gives a "measured" calibration
    write_pose_log(tmp_path / "user.csv", type(log)(log.q_rad, log.payloads, log.xyz_m))
    assert fit_gec(read_pose_log(tmp_path / "user.csv", model), 0).provenance.source == "measured"


def test_a_log_whose_source_column_disagrees_is_refused(tmp_path):
    from autoinsert.measurement_logs import LogError, read_pose_log
    from autoinsert.robot.model import default_model

    p = tmp_path / "mixed.csv"
    p.write_text("q1,q2,q3,q4,q5,q6,payload,x,y,z,source\n"
                 "0,0,0,0,0,0,empty,1,0,0,testbed\n0,0,0,0,0,0,empty,1,0,0,hardware\n")
    with pytest.raises(LogError, match="column source must be the same on every row, got hardware, testbed"):
        read_pose_log(p, default_model())
    p.write_text("q1,q2,q3,q4,q5,q6,payload,x,y,z,source\n0,0,0,0,0,0,empty,1,0,0,moon\n")
    with pytest.raises(LogError, match="column source must be one of testbed, emulator, hardware, got 'moon'"):
        read_pose_log(p, default_model())
