"""The nominal model loader: values, and errors that name the field and the value."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from autoinsert.robot import ModelError, default_model, load_model, urdf_from_model
from autoinsert.robot.model import DEFAULT_MODEL_RESOURCE

DEFAULT_YAML = Path(__file__).parents[2] / "autoinsert" / "data" / DEFAULT_MODEL_RESOURCE


def _write(tmp_path, raw) -> Path:
    p = tmp_path / "model.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def _raw():
    return yaml.safe_load(DEFAULT_YAML.read_text())


def test_embedded_model_values():
    m = default_model()
    assert m.joint_names[0] == "j1_azimuth_yaw" and len(m.joints) == 6
    assert m.joints[1].lower_rad == pytest.approx(np.radians(-70))
    assert m.joints[5].max_torque_nm == 68
    assert m.payload("plate").mass_kg == 18.0
    assert m.resolver_step_rad == pytest.approx(2 * np.pi / 4096)
    assert m.period_s == 0.010


def test_unknown_payload_lists_the_known_ones():
    with pytest.raises(ModelError, match="unknown payload 'anvil'; known payloads: empty, heavy, plate"):
        default_model().payload("anvil")


def test_missing_field_is_named(tmp_path):
    raw = _raw()
    del raw["joints"][2]["max_torque_nm"]
    with pytest.raises(ModelError, match=r"joints\[2\] \(j3_elbow_pitch\)\.max_torque_nm: missing"):
        load_model(_write(tmp_path, raw))


def test_bad_value_is_named(tmp_path):
    raw = _raw()
    raw["joints"][0]["limit_deg"] = [10, -10]
    with pytest.raises(ModelError, match=r"joints\[j1_azimuth_yaw\]\.limit_deg: lower must be below upper"):
        load_model(_write(tmp_path, raw))
    raw = _raw()
    raw["joints"][4]["axis"] = [0, 0, 2]
    with pytest.raises(ModelError, match="axis: must be a unit vector"):
        load_model(_write(tmp_path, raw))
    raw = _raw()
    raw["payloads"]["plate"]["mass"] = "heavy"
    with pytest.raises(ModelError, match=r"payloads\.plate\.mass: expected a finite number, got 'heavy'"):
        load_model(_write(tmp_path, raw))


def test_not_yaml_and_missing_file(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("joints: [unclosed\n")
    with pytest.raises(ModelError, match="not valid YAML"):
        load_model(p)
    with pytest.raises(ModelError, match="cannot read model file"):
        load_model(tmp_path / "absent.yaml")


def test_urdf_carries_limits_efforts_and_frames():
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf_from_model(default_model()))
    joints = {j.get("name"): j for j in root.iter("joint")}
    j2 = joints["j2_shoulder_pitch"].find("limit")
    assert float(j2.get("effort")) == 2900 and float(j2.get("lower")) == pytest.approx(np.radians(-70))
    assert float(j2.get("velocity")) == pytest.approx(np.radians(64))
    assert joints["tool_joint"].get("type") == "fixed" and joints["wrist_sensor_joint"].get("type") == "fixed"
    links = {link.get("name") for link in root.iter("link")}
    assert {"base", "wrist_sensor", "tool"} <= links
