"""Trees from BT.CPP v4 XML (Groot2): export then import gives the same tree; an edited file runs as edited;
every problem is one sentence naming the file, the line and the node."""

import json
import re
from pathlib import Path

import pytest

from autoinsert.cli import main
from autoinsert.review.btcpp import to_btcpp_xml
from autoinsert.review.describe import describe_tree
from autoinsert.robot.model import ModelError
from autoinsert.skills.context import backend_params
from autoinsert.trees import build_tree
from autoinsert.trees.btcpp_import import load_btcpp_tree

KIN = backend_params("kinematic")


def _shape(root, params):
    return [(n.name, n.cls, n.kind, n.children, n.memory, n.params) for n in describe_tree(root, params)]


def _export(name: str, tmp_path, params=KIN):
    path = tmp_path / f"{name}.xml"
    path.write_text(to_btcpp_xml(build_tree(name, params), params, tree_id=name))
    return path


@pytest.mark.parametrize("name", ["exploratory", "direct", "compliant"])
@pytest.mark.parametrize("sim, other", [("pybullet", "kinematic"), ("kinematic", "pybullet")])
def test_export_then_import_gives_the_same_tree(name, sim, other, tmp_path) -> None:
    path = _export(name, tmp_path, backend_params(sim))
    # imported over another backend's defaults: the file's own behaviours and values win, node for node
    assert _shape(load_btcpp_tree(path, backend_params(other)), backend_params(other)) == \
        _shape(build_tree(name, backend_params(sim)), backend_params(sim))


def test_the_steps_of_an_imported_phase_share_its_context(tmp_path) -> None:
    root = load_btcpp_tree(_export("exploratory", tmp_path, backend_params("pybullet")), KIN)
    for phase in ("SquareToRailByTouches", "RotateIntoPlace", "VerifySeated"):
        node = next(n for n in root.iterate() if n.name == phase)
        assert len({id(c.context) for c in node.children}) == 1, phase


@pytest.mark.parametrize("params", [backend_params("pybullet"), KIN], ids=["pybullet", "kinematic"])
def test_a_file_written_before_the_sensing_modes_were_tree_structure_still_loads(params) -> None:
    # exported on 2026-12-17: every skill with a contact_sensing="force" port, RotateIntoPlace and VerifySeated
    # one action each; it is the force-only tree the builder makes now, whatever the defaults it is loaded over
    path = Path(__file__).parent.parent / "data" / "btcpp-4.10" / "exploratory.input.xml"
    old = [(n.cls, n.kind, n.children, n.memory, n.params) for n in describe_tree(load_btcpp_tree(path, params), params)]
    force = backend_params("pybullet")
    new = [(n.cls, n.kind, n.children, n.memory, n.params) for n in describe_tree(build_tree("exploratory", force), force)]
    assert old == new


def test_an_edited_tree_runs_as_edited(tmp_path, capsys) -> None:
    path = _export("exploratory", tmp_path)
    text = path.read_text()
    # re-parameterise one skill, and swap the force and sensor guards
    text = re.sub(r'(<SlideToRail name="SlideToRail -x"[^>]*?) slide_speed_m_s="[^"]*"', r'\1 slide_speed_m_s="0.015"',
                  text)
    force = re.search(r'<ReactiveSequence name="Force &lt; 400 N">\s*<ForceBelow [^>]*/>', text).group(0)
    sensor = re.search(r'<ReactiveSequence name="Sensors sane">\s*<SensorOk [^>]*/>', text).group(0)
    text = text.replace(force, "@F@").replace(sensor, force).replace("@F@", sensor)
    path.write_text(text)
    nodes = describe_tree(load_btcpp_tree(path, KIN), KIN)
    assert [n.name for n in nodes[1:3]] == ["Sensors sane", "Force < 400 N"]
    slide = next(n for n in nodes if n.name == "SlideToRail -x")
    other = next(n for n in nodes if n.name == "SlideToRail -y")
    assert slide.params["slide_speed_m_s"] == 0.015 and other.params["slide_speed_m_s"] == KIN.slide_speed_m_s
    assert main(["run", str(path), "--sim", "kinematic", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] is True, out


def test_sub_trees_are_inlined(tmp_path) -> None:
    import xml.etree.ElementTree as ET

    path = _export("direct", tmp_path)
    root = ET.fromstring(path.read_text())
    parent = root.find(".//Sequence[@name='Direct placement']/..")
    body = parent.find("Sequence")
    parent.remove(body)
    parent.append(ET.Element("SubTree", ID="placement"))
    sub = ET.Element("BehaviorTree", ID="placement")
    sub.append(body)
    root.insert(1, sub)
    path.write_text(ET.tostring(root, encoding="unicode"))
    assert _shape(load_btcpp_tree(path, KIN), KIN) == _shape(build_tree("direct", KIN), KIN)


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("<SquareToRail ", '<SquareToRails ', 1).replace("</SquareToRail>", "</SquareToRails>"),
     r"\.xml:\d+: SquareToRails 'SquareToRail': unknown node ID 'SquareToRails'; known: BackOff, "),
    (lambda t: re.sub(r'(<SquareToRail name="SquareToRail") rotate_speed_deg_s="[^"]*"', r'\1 rotate_speed_deg_s="fast"',
                      t),
     r"\.xml:\d+: SquareToRail 'SquareToRail': port rotate_speed_deg_s: expected a number, got 'fast'"),
    (lambda t: re.sub(r'(<SquareToRail name="SquareToRail") rotate_speed_deg_s="[^"]*"', r'\1 rotate_speed_deg_s="99"',
                      t),
     r"SquareToRail 'SquareToRail': InsertionParams.rotate_speed_deg_s: expected a number in \[0.01, 10\], got 99.0"),
    (lambda t: re.sub(r'(name="PitchCornerContact timeout") msec="\d+"', r'\1 msec="soon"', t),
     r"Timeout 'PitchCornerContact timeout': port msec: expected an integer, got 'soon'"),
    (lambda t: t.replace('<SensorOk name="Sensors sane?"', '<SensorOk name="Sensors sane?" gain="2"'),
     r"SensorOk 'Sensors sane\?': unknown port 'gain' \(this node has no ports\)"),
    (lambda t: t.replace("</Fallback>", "</Fallbak>"), r"\.xml:\d+: not well-formed XML \(mismatched tag"),
    (lambda t: t.replace('main_tree_to_execute="exploratory"', 'main_tree_to_execute="other"'),
     r"no BehaviorTree with ID 'other'; the file has 'exploratory'"),
])
def test_problems_name_the_file_line_and_node(edit, message, tmp_path) -> None:
    path = _export("exploratory", tmp_path)
    path.write_text(edit(path.read_text()))
    with pytest.raises(ModelError, match=message):
        load_btcpp_tree(path, KIN)


def test_the_cli_says_it_in_one_sentence_and_exits_2(tmp_path, capsys) -> None:
    path = tmp_path / "bad.xml"
    path.write_text('<root BTCPP_format="4"><BehaviorTree ID="t"><Teleport name="Beam me up"/></BehaviorTree></root>')
    assert main(["run", str(path), "--sim", "kinematic"]) == 2
    err = capsys.readouterr().err
    assert "bad.xml:1: Teleport 'Beam me up': unknown node ID 'Teleport'" in err and "Traceback" not in err


def test_a_campaign_runs_a_tree_file(tmp_path, capsys) -> None:
    path = _export("exploratory", tmp_path)
    store = tmp_path / "t.db"
    assert main(["trials", str(path), "--n", "2", "--sim", "kinematic", "--workers", "1", "--seed", "1",
                 "--store", str(store), "--no-progress", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 2 and out["errors"] == 0 and out["successes"] == 2
    path.write_text(path.read_text().replace('num_attempts="2"', 'num_attempts="3"', 1))  # an edited file ...
    assert main(["trials", str(path), "--n", "2", "--sim", "kinematic", "--workers", "1", "--seed", "1",
                 "--store", str(store), "--no-progress", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["campaign_id"] != out["campaign_id"]  # ... is another campaign
