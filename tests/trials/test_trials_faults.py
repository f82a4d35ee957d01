"""Fault-injected campaigns: each trial's fault is drawn from its seed, kept in the store, counted in the table."""

from __future__ import annotations

import json
import sqlite3

import pytest

from autoinsert.cli import main
from autoinsert.trials.fault_table import fault_table


def test_a_fault_campaign_stores_each_trials_record_and_summarises_them(tmp_path, capsys):
    db = tmp_path / "f.db"
    argv = ["trials", "exploratory", "--n", "8", "--faults", "wrist_dropout,overrun", "--store", str(db),
            "--workers", "1", "--no-progress", "--json"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    with sqlite3.connect(db) as con:
        records = [json.loads(r) for (r,) in con.execute("SELECT fault_json FROM trial ORDER BY trial_index")]
    assert len(records) == 8 and {r["kind"] for r in records} <= {"wrist_dropout", "overrun"}
    assert s["faults"] == fault_table(records)
    for kind, row in s["faults"].items():
        assert row["trials"] == sum(r["kind"] == kind for r in records)
        assert row["detected"] == row["injected"] and row["unsafe"] == 0  # both kinds are seen at once
        assert row["latency_ticks_max"] <= 2
    assert s["failure_modes"].get("fault", 0) == sum(r["ending"] == "hydraulics off" for r in records)
    assert main(argv) == 0  # the same command again: resumed, nothing run twice
    again = json.loads(capsys.readouterr().out)
    assert (again["ran"], again["skipped"], again["faults"]) == (0, 8, s["faults"])


def test_the_faults_are_part_of_the_campaigns_identity(tmp_path, capsys):
    db = tmp_path / "f.db"
    base = ["trials", "exploratory", "--n", "2", "--store", str(db), "--workers", "1", "--no-progress", "--json"]
    assert main(base) == 0
    plain = json.loads(capsys.readouterr().out)
    assert main(base + ["--faults", "all"]) == 0
    faulty = json.loads(capsys.readouterr().out)
    assert plain["config_hash"] != faulty["config_hash"] and "faults" not in plain and faulty["ran"] == 2


@pytest.mark.parametrize("argv, words", [
    (["trials", "exploratory", "--faults", "valve_stuck", "--n", "2"], "the kinematic backend cannot take 'valve_stuck'"),
    (["trials", "exploratory", "--faults", "gremlins", "--n", "2"], "unknown fault kind 'gremlins'"),
    (["run", "exploratory", "--fault", "link_loss"], "the kinematic backend cannot take 'link_loss'"),
    (["run", "exploratory", "--robot", "vme", "--link", "vme:///dev/bus/vme", "--fault", "wrist_dropout"],
     "never into the real arm"),
    (["trials", "exploratory", "--robot", "vme", "--sim", "pybullet", "--n", "2"],
     "--robot vme runs every trial through the VME link to an emulator of its own; leave out --sim pybullet"),
])
def test_bad_fault_options_are_one_sentence_and_exit_2(tmp_path, capsys, argv, words):
    assert main(argv + (["--store", str(tmp_path / "x.db")] if argv[0] == "trials" else [])) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_run_with_a_fault_reports_its_record(capsys):
    assert main(["run", "exploratory", "--fault", "wrist_stuck", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rec = out["injected_fault"]
    assert out["failure_mode"] == "fault" and out["faults"] == [rec["detected_by"]]
    assert (rec["kind"], rec["ending"], rec["unsafe"]) == ("wrist_stuck", "hydraulics off", [])
    assert rec["latency_ticks"] == 3 and rec["detected_tick"] == rec["injected_tick"] + 3


def test_a_campaign_through_the_vme_link_injects_each_trials_fault_in_the_emulator(tmp_path, capsys):
    """--robot vme: each trial through the link to an emulator of its own, which injects the trial's fault; the
    detection is timed on the emulated world's clock (a count jump is seen on the tick it shows). Lock-step
    kinds only: the link's own (timed) kinds run on the real-time loop, which a loaded machine makes late; the
    fault benchmark runs those."""
    db = tmp_path / "v.db"
    argv = ["trials", "exploratory", "--robot", "vme", "--faults", "resolver_jump,base_dropout", "--n", "2",
            "--store", str(db), "--workers", "2", "--no-progress", "--json"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT sim FROM campaign").fetchone() == ("emulator",)
    assert set(s["faults"]) == {"resolver_jump", "base_dropout"} and s["failure_modes"] == {"fault": 2}
    jump, base = s["faults"]["resolver_jump"], s["faults"]["base_dropout"]
    assert (jump["detected"], jump["latency_ticks_max"], jump["unsafe"]) == (1, 0, 0)
    assert (base["detected"], base["unsafe"], base["endings"]) == (1, 0, {"hydraulics off": 1})
    assert base["latency_ticks_max"] <= 5
