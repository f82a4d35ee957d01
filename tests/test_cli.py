"""The command line: JSON outputs against known answers, and bad input as exit code 2."""

import json
from pathlib import Path

import numpy as np
import pytest

from autoinsert.cli import main

CASE = json.loads((Path(__file__).parent / "data" / "titan2_fk_vectors.json").read_text())["cases"][1]


def test_robot_fk_json_matches_the_vector(capsys):
    assert main(["robot", "fk", *map(str, CASE["q_rad"]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(out["tool_position_m"], CASE["tool_position_m"], atol=1e-9)
    np.testing.assert_allclose(out["tool_rotation"], CASE["tool_rotation"], atol=1e-9)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["robot", "fk", "0", "0", "0", "0", "0", "4"], "j6_wrist_roll: 229.183 deg is outside its limits"),
        (["robot", "fk", "0", "0", "0", "0", "0"], "the following arguments are required"),
        (["robot", "fk", "0", "0", "x", "0", "0", "0"], "'x' is not a number"),
        (["robot", "fk", "0", "0", "0", "0", "0", "0", "--model", "/nonexistent.yaml"], "cannot read model file"),
        (["robot", "fk", "0", "0", "0", "0", "0", "0", "--payload", "anvil"], "unknown payload 'anvil'"),
        (["drop", "--clearance-mm", "-3"], "--clearance-mm must be between 0 and 50 mm"),
    ],
)
def test_bad_input_exits_2_with_a_sentence(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_drop_reports_an_outcome(capsys):
    assert main(["drop", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # seeded: legacy PI position control lowers the plate onto a rail's top edge (README: it cannot place it)
    assert out["outcome"] == "hung" and out["seated"] is False
    assert out["detail"].startswith("a corner is") and out["outside_rails_mm"] > 1.0
    assert out["ticks"] == 805 and out["ticks"] == round(out["sim_time_s"] / 0.01)
    assert 100 < out["peak_contact_force_n"] < 400  # measured 237 N: the plate's weight lands on one rail


def test_a_misalignment_may_start_with_a_negative_number(capsys):
    assert main(["run", "exploratory", "--sim", "kinematic", "--misalign", "-3,1,0,0,0,0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] is True and out["failure_mode"] is None


def test_a_misalignment_the_arm_cannot_start_over_is_bad_input(capsys):
    assert main(["run", "exploratory", "--sim", "kinematic", "--misalign", "-130,0,0,0,0,0", "--json"]) == 2
    err = capsys.readouterr().err
    assert "--misalign DX = -130 mm: the arm cannot start that far off" in err


def test_the_registry_lists_four_backends(capsys):
    assert main(["backends", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == ["kinematic", "pybullet", "emulator", "vme"]
    assert [r["simulated"] for r in rows] == [True, True, True, False]
    assert rows[1]["variants"] == {"pybullet16": {"resolver_bits": 16}, "pybullet_compliant": {"structure": "compliant"},
                                   "pybullet16_compliant": {"resolver_bits": 16, "structure": "compliant"}}
    with pytest.raises(SystemExit) as exc:
        main(["run", "exploratory", "--sim", "mujoco"])
    assert exc.value.code == 2
    assert "invalid choice: 'mujoco' (choose from 'kinematic', 'pybullet', 'pybullet16', 'pybullet_compliant', 'pybullet16_compliant', 'emulator')" in capsys.readouterr().err


def test_no_module_of_the_package_imports_the_simulators():
    import pathlib
    import re

    root = pathlib.Path(__file__).resolve().parents[1] / "autoinsert"
    hits = [f"{p.relative_to(root)}:{i}" for p in root.rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if re.search(r"^\s*(import sims|from sims)", line)]
    assert hits == []
