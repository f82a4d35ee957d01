"""Fuzzing BehaviorTree.CPP v4 XML trees (as Groot2 edits them): ``load_btcpp_tree`` raises ``ModelError`` naming
the file, or builds a tree; ``tree show FILE.xml`` exits 0 or refuses with exit 2 and one line."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import py_trees
import pytest
from fuzzlib import WEIRD_NUMBERS, Fuzz, assert_cli_error, bounded, documented, input_file, mutated_bytes, \
    mutated_text, unchanged
from hypothesis import given
from hypothesis import strategies as st

from autoinsert.robot.model import ModelError
from autoinsert.trees.btcpp_import import CONTROLS, DECORATORS, GUARDS, LEAVES, SKILLS, load_btcpp_tree

DATA = Path(__file__).resolve().parents[1] / "data" / "btcpp-4.10"
TAGS = sorted(set(SKILLS) | set(GUARDS) | set(CONTROLS) | set(DECORATORS) | set(LEAVES)) + \
    ["SubTree", "BehaviorTree", "root", "Unknown", "SquareToRail", "RotateIntoPlace", "VerifySeated"]


@functools.cache
def seeds() -> tuple[str, ...]:
    from autoinsert.review.btcpp import to_btcpp
    from autoinsert.trees.registry import build_tree

    ours = tuple(to_btcpp(build_tree(name)).xml for name in ("compliant",))
    return ((DATA / "direct.input.xml").read_text(), (DATA / "exploratory.input.xml").read_text()) + ours


@st.composite
def mutated_xml(draw: st.DrawFn, seed: str) -> bytes:
    """The tree XML with elements dropped, doubled, renamed or moved, attributes made weird, added or removed,
    SubTrees pointing anywhere (themselves too), or a node wrapped in a deep chain of Sequences."""
    try:
        root = ET.fromstring(seed)
    except ET.ParseError:  # an earlier mutation left it not XML: that is the case
        return seed.encode()
    for _ in range(draw(st.integers(1, 3))):
        elems = list(root.iter())
        e = draw(st.sampled_from(elems))
        parents = {c: p for p in elems for c in p}
        op = draw(st.sampled_from(("drop", "dup", "rename", "attr", "attr", "attr", "del_attr", "add_attr",
                                   "subtree", "deep", "move")))
        parent = parents.get(e)
        if op == "drop" and parent is not None:
            parent.remove(e)
        elif op == "dup" and parent is not None:
            parent.insert(list(parent).index(e), ET.fromstring(ET.tostring(e)))
        elif op == "rename":
            e.tag = draw(st.sampled_from(TAGS))
        elif op == "attr" and e.attrib:
            key = draw(st.sampled_from(sorted(e.attrib)))
            e.set(key, draw(st.sampled_from(WEIRD_NUMBERS) | st.text(max_size=8) | st.sampled_from(
                ("{}", "{x", "true", "false", "1;2;9", ";", "force", "motion+force", "direct", "-1", "1e400"))))
        elif op == "del_attr" and e.attrib:
            del e.attrib[draw(st.sampled_from(sorted(e.attrib)))]
        elif op == "add_attr":
            e.set(draw(st.sampled_from(("ID", "name", "msec", "num_attempts", "limit_n", "contact_sensing",
                                        "main_tree_to_execute", "BTCPP_format", "axis", "roll_deg", "bogus"))),
                  draw(st.sampled_from(WEIRD_NUMBERS) | st.text(max_size=8)))
        elif op == "subtree" and parent is not None:
            ids = [t.get("ID") or "" for t in root.iter("BehaviorTree")] + ["nope"]
            sub = ET.Element("SubTree", {"ID": draw(st.sampled_from(ids))})
            parent.insert(list(parent).index(e), sub)
        elif op == "deep" and parent is not None and _depth(root) < 90:
            # at most ~1000 levels in all: ElementTree's serializer is recursive too (and must not depend on
            # how deep the stack already is, or generation would not repeat)
            wrapped = e
            for _ in range(draw(st.sampled_from((5, 300, 900)))):
                s = ET.Element("Sequence")
                s.append(wrapped)
                wrapped = s
            parent.remove(e)
            parent.append(wrapped)
        elif op == "move" and parent is not None:
            target = draw(st.sampled_from(elems))
            if target is not e and e not in list(target.iter()):
                parent.remove(e)
                target.append(e)
    return ET.tostring(root)


def _depth(root: ET.Element) -> int:
    """Levels of the element tree (without recursion)."""
    deepest, todo = 0, [(root, 1)]
    while todo:
        e, d = todo.pop()
        deepest = max(deepest, d)
        todo.extend((c, d + 1) for c in e)
    return deepest


WEIRD_XML = (
    b"", b"<root/>", b'<root BTCPP_format="4"/>', b'<root BTCPP_format="4"><BehaviorTree ID="a"/></root>',
    b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
    b'<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;"><!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">'
    b'<!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;"><!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">]>'
    b'<root BTCPP_format="4" main_tree_to_execute="&f;"><BehaviorTree ID="x"><AlwaysSuccess/></BehaviorTree></root>',
    b'<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><root BTCPP_format="4">&x;</root>',
    b'<root BTCPP_format="4"><BehaviorTree ID="a"><SubTree ID="b"/></BehaviorTree>'
    b'<BehaviorTree ID="b"><SubTree ID="a"/></BehaviorTree></root>',
    b"<root>\xff</root>", b"\xef\xbb\xbf<root/>", b"<a><b></a>",
)


def xml_bytes() -> st.SearchStrategy[bytes]:
    seed = st.sampled_from((0, 1, 2)).map(lambda i: seeds()[i])
    return st.one_of(st.binary(max_size=200), st.sampled_from(WEIRD_XML), seed.flatmap(mutated_xml),
                     seed.flatmap(mutated_xml).flatmap(lambda b: mutated_xml(b.decode())), seed.flatmap(mutated_text),
                     seed.map(str.encode).flatmap(mutated_bytes))


def check_btcpp(data: bytes) -> None:
    with input_file(data, "tree.xml") as p, unchanged(p), bounded():
        with documented(ModelError, names=str(p)) as err:
            tree = load_btcpp_tree(p)
        if not err:
            assert isinstance(tree, py_trees.behaviour.Behaviour)


def check_cli_btcpp(data: bytes) -> None:
    with input_file(data, "tree.xml") as p, unchanged(p):
        assert_cli_error(["tree", "show", str(p)], allowed=(0,))


FUZZ = [
    Fuzz("BT.CPP XML", "load_btcpp_tree", xml_bytes, check_btcpp),
    Fuzz("BT.CPP XML", "cli tree show FILE.xml", xml_bytes, check_cli_btcpp),
]


@given(xml_bytes())
def test_fuzz_load_btcpp_tree(data):
    check_btcpp(data)


@given(xml_bytes())
def test_fuzz_cli_btcpp(data):
    check_cli_btcpp(data)


def test_seed_trees_load():
    for text in seeds():
        with input_file(text.encode(), "t.xml") as p:
            assert isinstance(load_btcpp_tree(p), py_trees.behaviour.Behaviour)


# -- regressions: the defects this fuzzing found ------------------------------------------------------------
from fuzzlib import assert_sentence  # noqa: E402


def _deep(levels: int) -> bytes:
    return (b'<root BTCPP_format="4"><BehaviorTree ID="t">' + b"<Sequence>" * levels + b"<AlwaysSuccess/>"
            + b"</Sequence>" * levels + b"</BehaviorTree></root>")


def test_defect_btcpp_nested_too_deeply():
    """900 nested Sequences made the importer raise RecursionError."""
    with input_file(_deep(900), "t.xml") as p:
        with pytest.raises(ModelError, match="nested too deeply") as exc:
            load_btcpp_tree(p)
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["tree", "show", str(p)])


def test_defect_btcpp_error_quotes_huge_id():
    """An entity expanding to a megabyte in main_tree_to_execute was quoted whole in the error."""
    with input_file(WEIRD_XML[4], "t.xml") as p:
        with pytest.raises(ModelError) as exc:
            load_btcpp_tree(p)
        assert_sentence(exc.value, names=str(p))


def _one_node(node: bytes) -> bytes:
    return b'<root BTCPP_format="4"><BehaviorTree ID="t">' + node + b"</BehaviorTree></root>"


@pytest.mark.parametrize("xml", [
    _one_node(b'<VerifySeated name="VerifySeated" contact_sensing="' + b"force" * 600 + b'"/>'),
    _one_node(b'<Timeout name="Total time" msec="1' + b"0" * 5000 + b'"><AlwaysSuccess/></Timeout>'),
    _one_node(b'<TouchRail touch="' + b"x" * 3000 + b'"/>'),
    _one_node(b'<AlwaysSuccess ' + b"b" * 3000 + b'="1"/>'),
], ids=["contact-sensing", "msec-5000-digits", "skill-setting", "port-name"])
def test_defect_btcpp_error_quotes_huge_port_value(xml):
    """A port value of thousands of characters (a contact_sensing mode, a msec of 5000 digits) was quoted whole:
    a ModelError of 3000-5000 characters, and as long an error line from ``tree show``."""
    with input_file(xml, "t.xml") as p:
        with pytest.raises(ModelError) as exc:
            load_btcpp_tree(p)
        assert_sentence(exc.value, names=str(p))
        assert len(str(exc.value)) < 400
        assert_cli_error(["tree", "show", str(p)])


@pytest.mark.parametrize("xml", [
    _one_node(b'<Timeout msec="' + b"9" * 400 + b'"><AlwaysSuccess/></Timeout>'),
    _one_node(b'<ReactiveSequence><ForceBelow limit_n="nan"/><AlwaysSuccess/></ReactiveSequence>'),
    _one_node(b'<ReactiveSequence><ForceBelow limit_n="1e400"/><AlwaysSuccess/></ReactiveSequence>'),
], ids=["msec-400-digits", "limit-nan", "limit-inf"])
def test_defect_btcpp_number_not_finite(xml):
    """A msec of 400 digits (an integer too large for a float) raised OverflowError when the Timeout divided it;
    a force limit of nan or 1e400 (infinite) was accepted; now each is a ModelError naming the port."""
    with input_file(xml, "t.xml") as p:
        with pytest.raises(ModelError, match="port (msec|limit_n): expected") as exc:
            load_btcpp_tree(p)
        assert_sentence(exc.value, names=str(p))
        assert_cli_error(["tree", "show", str(p)])
