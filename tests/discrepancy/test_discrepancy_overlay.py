"""Model overlays: the format, the robot model and the testbed load them, and the gap closes with them."""

import numpy as np
import pytest

from autoinsert.discrepancy import (
    Effect,
    Overlay,
    OverlayError,
    analyze,
    apply_to_model,
    load_overlay,
    reading_corrections,
    save_overlay,
)
from autoinsert.discrepancy.overlay import overlay_payload_body, wrist_sensor_errors
from autoinsert.robot import Kinematics, default_model
from sims.overlay import overlay_to_arm_errors, testbed_config
from sims.testbed import PybulletTestbed
from sims.theodolite import sample_configurations
from sims.true_arm import ArmErrors, true_model

from .hidden import arm, pose_log, wrench_log

GEOMETRIC = Overlay((Effect("link_length", 3, 0.004), Effect("base_tilt", "y", 0.002), Effect("tool_offset", "z", 0.003),
                     Effect("joint_offset", 2, 0.001), Effect("joint_compliance", 3, 5e-6)))


def test_overlay_round_trip(tmp_path):
    ov = GEOMETRIC.plus([Effect("payload_mass", "-", 0.5, "plate"), Effect("sensor_bias", "fz", 1.5),
                         Effect("link_length", 3, 0.001)])
    path = tmp_path / "ov.yaml"
    save_overlay(path, ov)
    back = load_overlay(path, default_model())
    assert back.totals() == pytest.approx(ov.totals())
    assert back.totals()[("link_length", 3, None)] == pytest.approx(0.005)  # same key adds up
    assert back.totals()[("payload_mass", "–", "plate")] == 0.5


def test_the_robot_model_with_an_overlay_matches_the_testbeds_true_arm():
    nominal = default_model()
    ours = Kinematics(apply_to_model(nominal, GEOMETRIC))
    errs = overlay_to_arm_errors(GEOMETRIC)
    assert errs.link_length_m[2] == 0.004 and errs.base_tilt_rad == (0.0, 0.002) and errs.tool_offset_m[2] == 0.003
    assert errs.joint_offset_rad[1] == 0.001 and errs.joint_compliance_rad_per_nm[2] == 5e-6
    theirs = Kinematics(true_model(nominal, errs))
    for q in sample_configurations(5, np.random.default_rng(0)):
        np.testing.assert_allclose(ours.frame_pose(q).position_m, theirs.frame_pose(q).position_m, atol=1e-12)
    corr = reading_corrections(GEOMETRIC)
    assert corr.joint_offset_rad[1] == 0.001 and corr.joint_compliance_rad_per_nm[2] == 5e-6


def test_payload_and_wrist_effects_load_into_the_model_and_the_testbed():
    ov = Overlay((Effect("payload_mass", "–", 1.0, "heavy"), Effect("payload_com", "z", 0.01, "heavy"),
                  Effect("sensor_bias", "tx", 0.1), Effect("sensor_rotation", "y", 0.003)))
    spec = apply_to_model(default_model(), ov).payload("heavy")
    assert spec.mass_kg == 46.0 and spec.com_in_tool_m == (0.2, 0.0, 0.01)
    body = overlay_payload_body(default_model(), ov, "heavy")
    assert body.mass_kg == 46.0 and body.com_m == (0.2, 0.0, 0.01)
    bias, rot = wrist_sensor_errors(ov)
    assert bias[3] == 0.1 and rot[1] == 0.003
    cfg = testbed_config(ov, payload="heavy", receptacle=None, noise=False)
    assert cfg.payload.mass_kg == 46.0 and cfg.errors == ArmErrors.none()
    with PybulletTestbed(cfg) as tb:
        tb.configure()
        tb.place(np.array([0.0, -0.5, 1.5, -1.0, 0.0, 0.0]))
        assert np.linalg.norm(tb.truth().wrist_wrench[:3]) == pytest.approx(46.0 * 9.81, rel=1e-6)


def test_bad_overlays_are_refused_with_a_sentence(tmp_path):
    cases = {
        "effects: [{id: joint_wobble, where: 2, value: 1}]": "unknown effect id 'joint_wobble'",
        "effects: [{id: joint_offset, where: 7, value: 1}]": "where must be one of 1, 2, 3, 4, 5, 6",
        "effects: [{id: tool_offset, where: w, value: 0.1}]": "where must be one of x, y, z",
        "effects: [{id: joint_offset, where: 2, value: .nan}]": "value must be a finite number",
        "effects: [{id: payload_mass, value: 1, payload: anvil}]": "unknown payload 'anvil'",
        "effects: [{id: joint_offset, value: 1}]": "missing 'where'",
        "format: something-else": "format must be 'autoinsert-model-overlay'",
        "nominal_model: other_arm\neffects: []": "overlay is for model 'other_arm'",
        "[1, 2": "not valid YAML",
    }
    for text, msg in cases.items():
        p = tmp_path / "bad.yaml"
        p.write_text(text)
        with pytest.raises(OverlayError, match=msg.replace("(", r"\(").replace(".", r"\.")):
            load_overlay(p, default_model())
    with pytest.raises(OverlayError, match="cannot read overlay"):
        load_overlay(tmp_path / "missing.yaml")
    with pytest.raises(OverlayError, match="negative"):
        overlay_to_arm_errors(Overlay((Effect("joint_compliance", 2, -1e-6),)))


def test_with_the_named_effects_added_the_log_agrees_and_the_testbed_reproduces_it():
    errors = arm(joint_offset={3: 0.003}, tool_offset=(0.0, 0.004, 0.0))
    log = pose_log(400, errors=errors, seed=51)
    res = analyze(log)
    assert res.report["verdict"] == "explained"
    # 1. the same log, compared with nominal + the overlay, now agrees
    again = analyze(log, overlay=res.overlay).report
    assert again["verdict"] == "none" and again["rms_before"] == pytest.approx(res.report["rms_after"], rel=0.05)
    # 2. the testbed built from the overlay measures what the hidden arm measured
    rng = np.random.default_rng(52)
    q = sample_configurations(50, rng)
    from sims.testbed import TestbedConfig
    from sims.theodolite import theodolite_log

    hidden = theodolite_log(q, ["plate"] * 50, config=TestbedConfig(errors=errors, receptacle=None), seed=53)
    rebuilt = theodolite_log(q, ["plate"] * 50, config=TestbedConfig(errors=overlay_to_arm_errors(res.overlay),
                                                                     receptacle=None), seed=53)
    nominal = theodolite_log(q, ["plate"] * 50, config=TestbedConfig(errors=ArmErrors.none(), receptacle=None), seed=53)
    gap_rebuilt = np.sqrt(np.mean(np.sum((hidden.xyz_m - rebuilt.xyz_m) ** 2, axis=1)))
    gap_nominal = np.sqrt(np.mean(np.sum((hidden.xyz_m - nominal.xyz_m) ** 2, axis=1)))
    assert gap_rebuilt < 0.1e-3 < 3e-3 < gap_nominal  # the tool offset
    step = default_model().resolver_step_rad
    assert np.max(np.abs(hidden.q_rad - rebuilt.q_rad)) <= step * 1.01  # the joint offset: same readings, to a count
    assert np.max(np.abs(hidden.q_rad[:, 2] - nominal.q_rad[:, 2])) >= step


def test_an_overlay_of_wrench_effects_closes_a_wrench_log():
    log = wrench_log(300, com_delta=(0.0, 0.0, 0.003), bias=(0, 0, 0, 0, 0.05, 0), seed=54)
    res = analyze(log)
    assert res.report["verdict"] == "explained"
    assert analyze(log, overlay=res.overlay).report["verdict"] == "none"
