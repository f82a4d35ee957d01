"""``autoinsert discrepancy``: files written, the model overlay round trip, bad input as one clear sentence.

The sub-command's ``func`` is tested directly; through ``autoinsert.cli.main``
(exit code 2) once the CLI wires it in.
"""

import argparse
import json

import numpy as np
import pytest

from autoinsert.discrepancy.commands import add_discrepancy
from autoinsert.discrepancy.overlay import load_overlay
from autoinsert.measurement_logs import PoseLog, write_pose_log, write_wrench_log

from .hidden import arm, pose_log, wrench_log


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="autoinsert")
    add_discrepancy(p.add_subparsers(dest="command", required=True))
    return p


def run(argv: list[str]) -> int:
    args = _parser().parse_args(["discrepancy", *argv])
    return args.func(args)


@pytest.fixture(scope="module")
def pose_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("logs") / "pose.csv"
    write_pose_log(path, pose_log(400, errors=arm(joint_offset={3: 0.003}), seed=71))
    return path


@pytest.fixture(scope="module")
def wrench_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("logs") / "wrench.csv"
    write_wrench_log(path, wrench_log(200, com_delta=(0, 0.003, 0), seed=72))
    return path


def test_report_plots_and_overlay_are_written(pose_csv, tmp_path, capsys):
    # (the 10 s target for a 400-row log is measured in benchmarks/discrepancy.py, not asserted here: timing
    # depends on the machine's load)
    assert run([str(pose_csv), "--report", str(tmp_path / "r.json"), "--plots", str(tmp_path / "plots"),
                "--write-model", str(tmp_path / "ov.yaml")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["verdict"] == "explained" and [(e["id"], e["where"]) for e in r["effects"]] == [("joint_offset", 3)]
    pngs = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert pngs == ["residual_histogram.png", "residual_per_axis.png", "residual_vs_features.png"]
    for p in (tmp_path / "plots").iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ov = load_overlay(tmp_path / "ov.yaml")
    assert ov.totals()[("joint_offset", 3, None)] == pytest.approx(0.003, rel=0.2)
    out = capsys.readouterr().out
    assert "explained" in out and "joint_offset 3" in out
    # the overlay as the current model: nothing is missing any more
    assert run([str(pose_csv), "--report", str(tmp_path / "r2.json"), "--model", str(tmp_path / "ov.yaml")]) == 0
    assert json.loads((tmp_path / "r2.json").read_text())["verdict"] == "none"


def test_a_wrench_log_runs_with_json_output(wrench_csv, tmp_path, capsys):
    assert run([str(wrench_csv), "--report", str(tmp_path / "w.json"), "--json", "--plots", str(tmp_path / "p")]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["kind"] == "wrench" and r["verdict"] == "explained"
    assert [(e["id"], e["where"], e["payload"]) for e in r["effects"]] == [("payload_com", "y", "heavy")]
    assert (tmp_path / "p" / "residual_per_channel.png").exists()


def test_extra_columns_are_ignored_and_said(pose_csv, tmp_path, capsys):
    lines = pose_csv.read_text().splitlines()
    text = "\n".join([lines[0] + ",t,operator"] + [f"{ln},{i}.0,ann" for i, ln in enumerate(lines[1:])]) + "\n"
    (tmp_path / "extra.csv").write_text(text)
    assert run([str(tmp_path / "extra.csv"), "--report", str(tmp_path / "r.json")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["input_notes"] == ["ignored columns: t, operator"]
    assert "ignored columns: t, operator" in capsys.readouterr().err


def _bad_logs(tmp_path, pose_csv, wrench_csv):
    lines = pose_csv.read_text().splitlines()
    header, rows = lines[0], lines[1:]

    def write(name, text):
        p = tmp_path / name
        p.write_text(text)
        return str(p)

    first = rows[0].split(",")
    nan_row = ",".join(first[:7] + ["nan"] + first[8:])
    deg_row = ",".join([str(float(first[0]) * 57.3)] + first[1:])
    return [
        ([write("payload.csv", "\n".join([header, *rows[:-1], rows[-1].replace(rows[-1].split(',')[6], 'anvil')]) + "\n")],
         "unknown payload 'anvil'"),
        ([write("cols.csv", "\n".join([header.replace(",z", ",zz")] + rows) + "\n")],
         "missing column z (a pose log needs q1, q2, q3, q4, q5, q6, payload, x, y, z); unknown column: zz"),
        ([write("abc.csv", "\n".join(["q1,q2,q3,q4,q5,q6,payload,a,b,c"] + rows) + "\n")],
         "missing columns x, y, z (a pose log needs"),
        ([write("neither.csv", "angle,load\n1,2\n")], "neither a pose log (missing q1, q2"),
        ([write("few.csv", "\n".join([header] + rows[:12]) + "\n")], "12 rows; at least 30 are needed"),
        ([write("nan.csv", "\n".join([header, nan_row] + rows[1:]) + "\n")], "line 2: column x is nan"),
        ([write("deg.csv", "\n".join([header] + rows[1:] + [deg_row]) + "\n")], "are the angles in degrees?"),
        ([write("mm.csv", "\n".join([header] + [",".join(r.split(",")[:7] + [str(float(v) * 1000) for v in r.split(",")[7:10]]
                                                       + r.split(",")[10:])
                                              for r in rows]) + "\n")], "millimetres?"),
        ([write("one.csv", "\n".join([header] + [rows[0]] * 40) + "\n")], "only 1 distinct joint configuration"),
        ([str(wrench_csv), "--kind", "pose"], "this is a wrench log"),
        ([str(pose_csv), "--kind", "wrench"], "this is a pose log"),
        ([write("dup.csv", "\n".join([header + ",x"] + [r + ",0" for r in rows]) + "\n")], "column x appears twice"),
        ([str(tmp_path / "missing.csv")], "cannot read log"),
        ([write("empty.csv", "")], "the log is empty"),
        ([str(pose_csv), "--model", write("ov.yaml", "effects: [{id: joint_wobble, where: 1, value: 0.1}]")],
         "unknown effect id 'joint_wobble'"),
        ([str(pose_csv), "--model", str(tmp_path / "none.yaml")], "cannot read model overlay"),
        ([str(pose_csv), "--plots", write("afile", "x")], "is a file, not a directory"),
        ([str(pose_csv), "--holdout-fraction", "0.9"], "--holdout-fraction must be between 0.05 and 0.5"),
    ]


def test_bad_input_is_one_clear_sentence(tmp_path, pose_csv, wrench_csv):
    for argv, msg in _bad_logs(tmp_path, pose_csv, wrench_csv):
        with pytest.raises(ValueError) as exc:
            run([*argv, "--report", str(tmp_path / "r.json")])
        assert msg in str(exc.value), (argv, str(exc.value))
    with pytest.raises(ValueError, match="does not exist"):
        run([str(pose_csv), "--report", str(tmp_path / "no" / "such" / "r.json")])


def test_bad_input_exits_2_through_the_cli(tmp_path, pose_csv, wrench_csv, capsys):
    from autoinsert.cli import main

    for argv, msg in _bad_logs(tmp_path, pose_csv, wrench_csv):
        code = main(["discrepancy", *argv, "--report", str(tmp_path / "r.json")])
        err = capsys.readouterr().err
        assert code == 2 and msg in err and "Traceback" not in err, (argv, err)
    assert main(["discrepancy", str(pose_csv), "--report", str(tmp_path / "ok.json")]) == 0


def test_a_set_column_gives_the_split(tmp_path):
    log = pose_log(120, errors=arm(base_tilt=(0.003, 0.0)), seed=73)
    split = tuple("holdout" if i % 4 == 0 else "fit" for i in range(len(log)))
    path = tmp_path / "set.csv"
    write_pose_log(path, PoseLog(log.q_rad, log.payloads, log.xyz_m, split))
    assert run([str(path), "--report", str(tmp_path / "r.json")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert (r["n_fit"], r["n_holdout"]) == (90, 30) and r["selection"]["split"] == "log set column"
    assert [(e["id"], e["where"]) for e in r["effects"]] == [("base_tilt", "x")]
    assert np.isfinite(r["rms_after"])
