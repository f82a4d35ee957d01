"""BehaviorTree.CPP v4 XML: shape, TreeNodesModel with ports, and the mapping of py_trees' nodes."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET

import py_trees
import pytest

from autoinsert.review.btcpp import BUILTIN_IDS, to_btcpp, to_btcpp_xml
from autoinsert.review.describe import describe_tree
from autoinsert.skills import InsertionParams
from autoinsert.trees.guards import SimTimeout
from autoinsert.trees.registry import build_tree, tree_names


def _parse(xml: str) -> ET.Element:
    root = ET.fromstring(xml)
    assert root.tag == "root"
    assert root.get("BTCPP_format") == "4"
    return root


def _models(root: ET.Element) -> dict[str, ET.Element]:
    models = root.findall("TreeNodesModel")
    assert len(models) == 1
    out = {}
    for m in models[0]:
        assert m.tag in ("Action", "Condition", "Control", "Decorator")
        assert m.get("ID") not in out, f"{m.get('ID')} listed twice"
        out[m.get("ID")] = m
    return out


@pytest.mark.parametrize("name", tree_names())
def test_shape_and_nodes_model(name: str) -> None:
    root = _parse(to_btcpp_xml(build_tree(name), tree_id=name))
    trees = root.findall("BehaviorTree")
    assert len(trees) == 1 and trees[0].get("ID") == name
    assert root.get("main_tree_to_execute") == name
    assert len(list(trees[0])) == 1  # one root node
    models = _models(root)
    custom = set()
    for elem in trees[0].iter():
        if elem is trees[0] or elem.tag in BUILTIN_IDS:
            continue
        custom.add(elem.tag)
        assert elem.tag in models, f"custom node {elem.tag} missing from TreeNodesModel"
        ports = {p.get("name") for p in models[elem.tag]}
        for attr in elem.attrib:
            if attr not in ("name", "_uid"):
                assert attr in ports, f"{elem.tag}.{attr} is not a port of its model"
        for p in models[elem.tag]:
            assert p.tag in ("input_port", "output_port", "inout_port")
    assert custom == set(models), "TreeNodesModel lists a node the tree does not use"
    skills = {i.cls for i in describe_tree(build_tree(name)) if i.kind == "skill"}
    assert skills <= set(models)
    # every custom node has the ports it needs: the skills' parameters and blackboard keys
    for info in describe_tree(build_tree(name)):
        if info.kind == "skill":
            ports = {p.get("name"): p for p in models[info.cls]}
            for k in info.params:
                assert k in ports
            for k in info.reads:
                assert ports[k].tag in ("input_port", "inout_port")
            for k in info.writes:
                assert ports[k].tag in ("output_port", "inout_port")


def test_exploratory_guards_retry_timeout() -> None:
    params = InsertionParams(force_limit_n=450.0, phase_timeout_s=30.0, total_timeout_s=240.0)
    root = _parse(to_btcpp_xml(build_tree("exploratory", params), params, tree_id="exploratory"))
    tree = root.find("BehaviorTree")
    top = tree[0]
    assert top.tag == "Fallback" and top.get("name") == "Insert (exploratory)"  # Selector(memory=True)
    guard = top[0]
    assert guard.tag == "ReactiveSequence" and guard.get("name") == "Force < 450 N"
    assert guard[0].tag == "ForceBelow" and guard[0].get("limit_n") == "450" and guard[0].get("force_n") == "{force_n}"
    assert [g.tag for g in guard[1]][:2] == ["SensorOk", "ReactiveSequence"]
    timeouts = tree.findall(".//Timeout")
    assert {t.get("msec") for t in timeouts} >= {"30000", "240000"}
    retries = tree.findall(".//RetryUntilSuccessful")
    assert retries and all(r.get("num_attempts") == "2" for r in retries)
    assert tree.find(".//AlwaysFailure").get("name") == "Abort"
    for seq in tree.iter("Sequence"):  # a memory sequence: the placement, the abort, and the phases made of steps
        assert seq.get("name") in ("Exploratory placement", "Back off and abort", "SquareToRailByTouches", "RotateIntoPlace",
                                   "VerifySeated")


def _below(limit: float, blackboard) -> bool:
    return True


def test_mapping_of_memory_reactive_retry_timeout_guard() -> None:
    bb = py_trees.blackboard.Client(name="t")
    bb.register_key(key="/insertion/force_n", access=py_trees.common.Access.READ)
    leaf = py_trees.behaviours.Success
    tree = py_trees.composites.Selector("sel-mem", memory=True, children=[
        py_trees.composites.Selector("sel-react", memory=False, children=[leaf("a")]),
        py_trees.composites.Sequence("seq-mem", memory=True, children=[leaf("b")]),
        py_trees.composites.Sequence("seq-react", memory=False, children=[
            py_trees.decorators.Retry("retry", py_trees.decorators.Timeout("wall", leaf("c"), duration=1.5), 3),
            SimTimeout("sim", py_trees.behaviours.Failure("d"), 2.0),
            py_trees.decorators.EternalGuard("guard", leaf("e"), condition=functools.partial(_below, 7.0),
                                             blackboard_keys=["/insertion/force_n"]),
            py_trees.decorators.Inverter("inv", leaf("f")),
            py_trees.decorators.FailureIsSuccess("fis", leaf("g")),
        ]),
    ])
    root = _parse(to_btcpp(tree, tree_id="T").xml)
    by_name = {e.get("name"): e for e in root.find("BehaviorTree").iter() if e.get("name")}
    assert by_name["sel-mem"].tag == "Fallback"
    assert by_name["sel-react"].tag == "ReactiveFallback"
    assert by_name["seq-mem"].tag == "Sequence"
    assert by_name["seq-react"].tag == "ReactiveSequence"
    assert by_name["retry"].tag == "RetryUntilSuccessful" and by_name["retry"].get("num_attempts") == "3"
    assert by_name["wall"].tag == "Timeout" and by_name["wall"].get("msec") == "1500"
    assert by_name["sim"].tag == "Timeout" and by_name["sim"].get("msec") == "2000"
    assert by_name["guard"].tag == "ReactiveSequence"
    cond, child = list(by_name["guard"])
    assert cond.tag == "Below" and cond.get("limit") == "7" and child.get("name") == "e"
    assert by_name["inv"].tag == "Inverter" and by_name["fis"].tag == "ForceSuccess"
    assert by_name["a"].tag == "AlwaysSuccess" and by_name["d"].tag == "AlwaysFailure"
    models = _models(root)
    assert set(models) == {"Below"} and models["Below"].tag == "Condition"
    assert {p.get("name") for p in models["Below"]} == {"limit", "force_n"}


def test_uids_are_preorder_and_cover_every_node() -> None:
    root = build_tree("exploratory")
    bt = to_btcpp(root, tree_id="exploratory", with_uids=True)
    xml = _parse(bt.xml)
    uids = [int(e.get("_uid")) for e in xml.find("BehaviorTree").iter() if e.get("_uid")]
    assert uids == list(range(1, bt.n_nodes + 1))  # document order == pre-order == BT.CPP's numbering
    infos = describe_tree(root)
    assert sorted(bt.uid_of) == [i.id for i in infos]
    guards = [i.id for i in infos if i.kind == "guard"]
    assert sorted(bt.condition_uid_of) == guards
    assert bt.n_nodes == len(infos) + len(guards)
