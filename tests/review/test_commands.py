"""The review subcommands on a parser like autoinsert's: tree show --format, trace view/export/check, run --trace."""

from __future__ import annotations

import argparse
import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from review_helpers import cut

from autoinsert.review import commands
from autoinsert.review.btlog import read_btlog
from autoinsert.review.trace import read_trace


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="autoinsert")
    sub = p.add_subparsers(dest="command", required=True)
    tree = sub.add_parser("tree")
    tsub = tree.add_subparsers(dest="tree_command", required=True)
    show = tsub.add_parser("show")
    show.add_argument("tree")
    show.add_argument("--config", default=None)
    commands.add_tree_show_formats(show)
    commands.add_trace(sub)
    run = sub.add_parser("run")
    run.add_argument("tree")
    commands.add_run_trace(run)
    return p


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    return args.func(args)


def test_tree_show_default_is_unicode(capsys) -> None:
    assert _run(["tree", "show", "exploratory"]) == 0
    out = capsys.readouterr().out
    assert "Force < 400 N" in out and "roll_deg=" in out


def test_tree_show_btcpp_xml_to_a_file(tmp_path: Path) -> None:
    out = tmp_path / "tree.xml"
    assert _run(["tree", "show", "direct", "--format", "btcpp-xml", "-o", str(out)]) == 0
    root = ET.parse(out).getroot()
    assert root.get("BTCPP_format") == "4" and root.find("BehaviorTree").get("ID") == "direct"


def test_tree_show_config_reaches_the_picture(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "p.yaml"
    cfg.write_text("force_limit_n: 600\n")
    assert _run(["tree", "show", "direct", "--config", str(cfg), "--format", "dot"]) == 0
    assert "Force &lt; 600 N" in capsys.readouterr().out


def test_tree_show_png_needs_a_file() -> None:
    with pytest.raises(ValueError, match="give the file to write with -o FILE"):
        _run(["tree", "show", "direct", "--format", "png"])


@pytest.mark.skipif(shutil.which("dot") is None,
                    reason="Graphviz's dot is not installed (`make test` installs it via `make system-tools`)")
def test_tree_show_png(tmp_path: Path) -> None:
    out = tmp_path / "tree.png"
    assert _run(["tree", "show", "exploratory", "--format", "png", "-o", str(out)]) == 0
    assert out.read_bytes().startswith(b"\x89PNG")


def test_trace_view_export_check(short_trace, tmp_path: Path, capsys) -> None:
    src = tmp_path / "run.jsonl"
    shutil.copy(short_trace[0], src)
    assert _run(["trace", "view", str(src)]) == 0
    assert (tmp_path / "run.html").is_file()
    assert _run(["trace", "export", str(src)]) == 0
    assert read_btlog(tmp_path / "run.btlog").transitions
    assert _run(["trace", "export", str(src), "--format", "btcpp-xml", "-o", str(tmp_path / "t.xml")]) == 0
    assert ET.parse(tmp_path / "t.xml").getroot().get("BTCPP_format") == "4"
    capsys.readouterr()
    assert _run(["trace", "check", str(src), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["complete"] and info["ticks"] == len(read_trace(src).ticks) and info["truth"]


def test_broken_trace_gives_output_a_warning_and_exit_1(trace_copy: Path, tmp_path: Path, capsys) -> None:
    cut(trace_copy, 80, b"{\"k\":79")
    out = tmp_path / "broken.html"
    assert _run(["trace", "view", str(trace_copy), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "warning:" in err and "line 81" in err and "the 79 ticks before the break" in err
    assert out.is_file()
    assert _run(["trace", "export", str(trace_copy), "-o", str(tmp_path / "b.btlog")]) == 1
    assert "line 81" in capsys.readouterr().err
    assert _run(["trace", "check", str(trace_copy)]) == 1
    assert "BROKEN" in capsys.readouterr().out


def test_unreadable_trace_is_a_user_error(tmp_path: Path) -> None:
    p = tmp_path / "x.jsonl"
    p.write_text("hello\n")
    with pytest.raises(ValueError, match="line 1: not valid JSON"):
        _run(["trace", "view", str(p)])
    with pytest.raises(FileNotFoundError, match="no trace file"):
        _run(["trace", "export", str(tmp_path / "missing.jsonl")])
    with pytest.raises(ValueError, match="does not exist"):
        _run(["trace", "view", str(p), "-o", str(tmp_path / "no" / "such" / "page.html")])


def test_run_trace_recorder(tmp_path: Path) -> None:
    from sims.kinematic import KinematicConfig, KinematicSim

    from autoinsert.fixture import ReceptacleGeometry, seat_check
    from autoinsert.runner import run_insertion

    args = _parser().parse_args(["run", "direct", "--trace", str(tmp_path / "r.jsonl.gz")])
    rec = ReceptacleGeometry()
    ksim = KinematicSim(KinematicConfig(receptacle=rec, seed=0))
    with commands.run_trace(args, rec) as trace:
        trace.bind_truth(ksim.plate_pose_in_receptacle)  # what simulate() will do once wired
        out = run_insertion("direct", ksim, rec, lambda: seat_check(ksim.plate_pose_in_receptacle(), rec),
                            max_time_s=0.3, observers=trace.observers)
        trace.outcome = out
    tr = read_trace(tmp_path / "r.jsonl.gz")
    assert tr.complete and tr.end["outcome"]["ticks"] == out.ticks and tr.header["meta"]["tree"] == "direct"
    none = _parser().parse_args(["run", "direct"])
    with commands.run_trace(none, rec) as trace:
        assert trace.observers == ()
