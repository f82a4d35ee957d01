"""`autoinsert trials` and `autoinsert report` as subcommands: JSON summary, reruns, bad input as exit 2.

The subcommands are tested through a parser built like the real one (``add_trials``/``add_report`` on the
subparsers, ``ValueError`` printed and turned into exit code 2, as ``autoinsert.cli.main`` does); once
``autoinsert.cli`` wires them, the last test runs the real ``main`` too.
"""

import argparse
import json
import sys

import pytest
from trials_helpers import DOUBLE

from autoinsert.trials.commands import add_report, add_trials


def main(argv):
    p = argparse.ArgumentParser(prog="autoinsert")
    sub = p.add_subparsers(dest="command", required=True)
    add_trials(sub)
    add_report(sub)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, KeyError, OSError) as exc:
        print(f"autoinsert: error: {exc}", file=sys.stderr)
        return 2


def _trials(tmp_path, *extra):
    return ["trials", "exploratory", "--n", "12", "--workers", "2", "--trial", DOUBLE, "--seed", "5",
            "--store", str(tmp_path / "t.db"), "--no-progress", *extra]


def test_trials_json_summary_then_report(tmp_path, capsys):
    assert main(_trials(tmp_path, "--clearance-mm", "0.8,1.6", "--json")) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("n", "successes", "success_rate", "wilson95", "failure_modes", "peak_force_max_n", "wall_s"):
        assert key in out
    assert out["n"] == 24 and out["complete"] and len(out["points"]) == 2
    assert sum(out["failure_modes"].values()) == out["n"] - out["successes"]
    lo, hi = out["wilson95"]
    assert lo <= out["success_rate"] <= hi
    assert main(_trials(tmp_path, "--clearance-mm", "0.8,1.6", "--json")) == 0  # resumed: nothing to do
    again = json.loads(capsys.readouterr().out)
    assert again["ran"] == 0 and again["skipped"] == 24 and again["successes"] == out["successes"]
    assert main(_trials(tmp_path, "--clearance-mm", "0.8,1.6", "--rerun", "3", "--json")) == 0
    entries = json.loads(capsys.readouterr().out)
    assert [e["matches_store"] for e in entries] == [True, True]
    assert main(["report", str(tmp_path / "t.db"), "-o", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "index.html").exists()


def test_trials_text_summary(tmp_path, capsys):
    assert main(_trials(tmp_path, "--sweep", "difficulty=0.5,1.5")) == 0
    text = capsys.readouterr().out
    assert text.startswith("exploratory on kinematic: ") and "Wilson 95 %" in text
    assert 'point 0: 1 mm {"difficulty": 0.5' in text and 'point 1: 1 mm {"difficulty": 1.5' in text


def test_tree_parameters_from_a_yaml_file_are_the_same_campaign_as_json(tmp_path, capsys):
    (tmp_path / "tree.yaml").write_text("difficulty: 0.7\nsleep_s: 0.001\n")
    assert main(_trials(tmp_path, "--config", str(tmp_path / "tree.yaml"), "--json")) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(_trials(tmp_path, "--config", '{"sleep_s": 0.001, "difficulty": 0.7}', "--json")) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["campaign_id"] == first["campaign_id"] and second["ran"] == 0
    (tmp_path / "list.yaml").write_text("- 1\n")
    assert main(_trials(tmp_path, "--config", str(tmp_path / "list.yaml"))) == 2
    assert "must hold a mapping of tree parameters, got list" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--misalign", "x=10,yaw=2deg"], "--misalign: 'x=10' has no unit"),
        (["--misalign", "x=10mm,yaw=2m"], "unit 'm' in 'yaw=2m' is not a angle unit"),
        (["--clearance-mm", "70"], "--clearance-mm must be between 0 and 50 mm, got 70"),
        (["--config", "{not json"], "--config: expected a JSON object of tree parameters"),
        (["--n", "0"], "--n: expected at least 1 trial, got 0"),
        (["--trial", "autoinsert.nonexistent:run"], "cannot import module 'autoinsert.nonexistent'"),
        (["--trial", "autoinsert.trials.spec:no_such"], "has no function 'no_such'"),
        (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler is for --executor dask"),
    ],
)
def test_bad_input_exits_2_and_leaves_no_store(tmp_path, capsys, extra, message):
    assert main(_trials(tmp_path, *extra)) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "t.db").exists()


def test_unreachable_scheduler_exits_2(tmp_path, capsys):
    pytest.importorskip("distributed", reason="the dask extra: pip install 'autoinsert[dask]' (make test installs it)")
    rc = main(_trials(tmp_path, "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1"))
    assert rc == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in capsys.readouterr().err
    assert not (tmp_path / "t.db").exists()


def test_report_of_a_missing_store_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none.db"), "-o", str(tmp_path / "r")]) == 2
    assert "no trial store at" in capsys.readouterr().err


def test_the_real_cli(tmp_path, capsys):
    from autoinsert import cli

    assert cli.main(_trials(tmp_path, "--json")) == 0
    assert json.loads(capsys.readouterr().out)["n"] == 12
    assert cli.main(_trials(tmp_path, "--misalign", "x=1parsec")) == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["trials", "no_such_tree"], "unknown tree 'no_such_tree'; known trees: "),
        (["trials", "exploratory", "--config", '{"nonsense_key": 1}'], "unknown tree parameter 'nonsense_key'"),
        (["trials", "exploratory", "--sweep", "nonsense_key=1,2"], "unknown tree parameter 'nonsense_key'"),
    ],
)
def test_the_tree_registry_refuses_a_bad_tree_before_anything_runs(tmp_path, capsys, argv, message):
    assert main([*argv, "--store", str(tmp_path / "t.db"), "--no-progress"]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "t.db").exists()
