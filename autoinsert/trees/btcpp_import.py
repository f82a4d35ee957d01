"""Trees from BehaviorTree.CPP v4 XML (as Groot2 edits them): the inverse of :mod:`autoinsert.review.btcpp`.

Every node ID is resolved through the registries below: BT.CPP's control and
decorator nodes onto py_trees' composites and decorators (with the mapping of
:mod:`autoinsert.review.btcpp`, read backwards), the guard conditions onto the
guards of :mod:`autoinsert.trees.guards` (a ``ReactiveSequence`` whose first
child is ``ForceBelow``, ``SensorOk`` or ``InWorkspace`` is that guard around
its second child), and the custom actions onto the insertion skills. A
skill's ports are its constructor settings (``axis``, ``keep_axes``,
``lift_m``, ...) and the :class:`~autoinsert.skills.InsertionParams` fields it
reads: a value given in the XML is that skill's own, checked as the
parameters check it; ``{key}`` ports are blackboard bindings and are left to
the blackboard. The main tree is ``main_tree_to_execute`` (or the only one);
``SubTree ID=...`` inlines another ``BehaviorTree`` of the file. The steps of
a phase that is tree structure (:class:`~autoinsert.skills.PhaseStep`) share
the context of the ``Sequence`` they are in.

A file written before the sensing modes became a choice of behaviours (each
skill then had a ``contact_sensing`` port, and ``SquareToRail``,
``RotateIntoPlace`` and ``VerifySeated`` were one action each) still loads:
a skill with a ``contact_sensing`` port is the class for that mode
(:func:`autoinsert.skills.for_sensing`), and those three IDs are the
behaviour or sub-tree the tree builders make for it (without the port, for
the parameters' mode), each of its behaviours taking the node's parameter
ports (any :class:`~autoinsert.skills.InsertionParams` field) as its own.

Every problem is a :class:`~autoinsert.robot.model.ModelError` naming the
file, the line and the node.
"""

from __future__ import annotations

import inspect
import math
import xml.etree.ElementTree as ET
import xml.parsers.expat
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, Callable

import py_trees

from ..robot.model import ModelError
from ..skills import (CONTACT_SENSING, SENSING_VARIANTS, ArmSkill, CheckHeight, FitRailLine, InsertionParams,
                      LevelOverSeat, SquareToRail, TouchRail, for_sensing, link_steps)
from .guards import BackOff, Retry, SimTimeout, force_guard, sensor_guard, workspace_guard
from .ticking import Selector, Sequence
from .phases import rotate_into_place, square_to_rail, verify_seated

__all__ = ["load_btcpp_tree", "SKILLS", "GUARDS"]

#: custom action IDs -> skill classes (both classes of every sensing mode, and those that serve both)
_SKILL_CLASSES: tuple[type[ArmSkill], ...] = (*(c for pair in SENSING_VARIANTS.items() for c in pair), SquareToRail,
                                              TouchRail, FitRailLine, LevelOverSeat, CheckHeight, BackOff)
SKILLS: dict[str, type[ArmSkill]] = {cls.__name__: cls for cls in _SKILL_CLASSES}
#: node IDs of earlier files that stand for what a tree builder makes (a behaviour or a sub-tree) for a mode
LEGACY_PHASES: dict[str, Callable[[InsertionParams], py_trees.behaviour.Behaviour]] = {
    "SquareToRail": square_to_rail, "RotateIntoPlace": rotate_into_place, "VerifySeated": verify_seated}
#: guard condition IDs -> (guard factory, its own ports)
GUARDS: dict[str, tuple[Callable[..., py_trees.behaviour.Behaviour], tuple[str, ...]]] = {
    "ForceBelow": (lambda child, limit_n: force_guard(child, limit_n), ("limit_n",)),
    "SensorOk": (lambda child: sensor_guard(child), ()),
    "InWorkspace": (lambda child: workspace_guard(child), ()),
}
#: BT.CPP's built-in nodes this importer maps (the inverse of :mod:`autoinsert.review.btcpp`)
CONTROLS = ("Sequence", "ReactiveSequence", "Fallback", "ReactiveFallback")
DECORATORS = ("Timeout", "RetryUntilSuccessful", "Inverter", "ForceSuccess", "ForceFailure")
LEAVES = ("AlwaysSuccess", "AlwaysFailure")
_PARAM_TYPES = {f.name: f.type for f in fields(InsertionParams)}
_IGNORED = {"name", "_uid", "_fullpath", "ID"}


class _Element(ET.Element):
    line = 0


def _shown(v: object, limit: int = 60) -> str:
    """``repr(v)``, cut short for an error message."""
    text = repr(v)
    return text if len(text) <= limit else text[:limit] + "..."


def _cut(text: str, limit: int = 300) -> str:
    """``text`` on one line, cut short for an error message."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit] + "..."


def _parse(path: Path) -> ET.Element:
    """The file's elements (comments dropped), each with the line it starts on."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read tree file {str(path)!r}: {exc.strerror}") from None
    parser = xml.parsers.expat.ParserCreate()
    stack: list[_Element] = []
    done: list[_Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        e = _Element(tag, attrs)
        e.line = parser.CurrentLineNumber
        if stack:
            stack[-1].append(e)
        stack.append(e)

    def end(tag: str) -> None:
        e = stack.pop()
        if not stack:
            done.append(e)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise ModelError(f"{path}:{exc.lineno}: not well-formed XML ({xml.parsers.expat.errors.messages[exc.code]}, "
                         f"column {exc.offset})") from None
    return done[0]


class _Importer:
    def __init__(self, path: Path, root: ET.Element, params: InsertionParams) -> None:
        self.path = path
        self.params = params
        self.trees = {t.get("ID"): t for t in root.findall("BehaviorTree")}
        self._stack: list[str] = []

    def fail(self, e: ET.Element, why: str) -> ModelError:
        name = e.get("name")
        tag = _cut(e.tag, 60)
        what = f"{tag} {_shown(name)}" if name else tag
        return ModelError(f"{self.path}:{getattr(e, 'line', 0)}: {what}: {why}")

    def children(self, e: ET.Element) -> list[ET.Element]:
        return list(e)

    def tree(self, tree_id: str, at: ET.Element) -> py_trees.behaviour.Behaviour:
        if tree_id not in self.trees:
            ids = [_shown(t, 40) for t in self.trees]
            more = f" and {len(ids) - 10} more" if len(ids) > 10 else ""
            raise self.fail(at, f"no BehaviorTree with ID {_shown(tree_id)}; the file has "
                                f"{', '.join(ids[:10])}{more}")
        if tree_id in self._stack:
            raise self.fail(at, f"sub-tree {_shown(tree_id)} includes itself")
        body = self.children(self.trees[tree_id])
        if len(body) != 1:
            raise self.fail(self.trees[tree_id], f"a BehaviorTree has one root node, this one has {len(body)}")
        self._stack.append(tree_id)
        try:
            return self.node(body[0])
        finally:
            self._stack.pop()

    def node(self, e: ET.Element) -> py_trees.behaviour.Behaviour:
        tag, kids = e.tag, self.children(e)
        name = e.get("name") or tag
        if tag == "SubTree":
            return self.tree(str(e.get("ID")), e)
        if tag in CONTROLS:
            if tag == "ReactiveSequence" and kids and kids[0].tag in GUARDS:
                return self.guard(e, kids)
            self.ports(e, ())
            cls = Sequence if "Sequence" in tag else Selector
            children = [self.node(k) for k in kids]
            if cls is Sequence:
                link_steps(children)  # the steps of a phase that is tree structure share its context
            return cls(name, memory=not tag.startswith("Reactive"), children=children)
        if tag in DECORATORS:
            return self.decorator(e, name, kids)
        if tag in LEAVES:
            self.ports(e, ())
            self.leaf(e, kids)
            return (py_trees.behaviours.Success if tag == "AlwaysSuccess" else py_trees.behaviours.Failure)(name)
        if tag in SKILLS or tag in LEGACY_PHASES:
            self.leaf(e, kids)
            if e.get("contact_sensing") is not None or tag not in SKILLS:
                return self.legacy(e, tag, name)
            return self.skill(e, SKILLS[tag], name)
        known = sorted(set(SKILLS) | set(LEGACY_PHASES)) + sorted(GUARDS) + \
            sorted(CONTROLS + DECORATORS + LEAVES + ("SubTree",))
        raise self.fail(e, f"unknown node ID {_shown(tag)}; known: {', '.join(known)}")

    def leaf(self, e: ET.Element, kids: list[ET.Element]) -> None:
        if kids:
            raise self.fail(e, f"a leaf node cannot have children (it has {len(kids)})")

    def one_child(self, e: ET.Element, kids: list[ET.Element]) -> py_trees.behaviour.Behaviour:
        if len(kids) != 1:
            raise self.fail(e, f"a decorator has exactly one child, this one has {len(kids)}")
        return self.node(kids[0])

    def decorator(self, e: ET.Element, name: str, kids: list[ET.Element]) -> py_trees.behaviour.Behaviour:
        tag = e.tag
        if tag == "Timeout":
            msec = self.number(e, "msec", int, required=True)
            self.ports(e, ("msec",))
            return SimTimeout(name, self.one_child(e, kids), msec / 1000.0)
        if tag == "RetryUntilSuccessful":
            n = self.number(e, "num_attempts", int, required=True)
            self.ports(e, ("num_attempts",))
            return Retry(name, self.one_child(e, kids), num_failures=n)
        self.ports(e, ())
        cls: Any = {"Inverter": py_trees.decorators.Inverter, "ForceSuccess": py_trees.decorators.FailureIsSuccess,
                    "ForceFailure": py_trees.decorators.SuccessIsFailure}[tag]
        return cls(name=name, child=self.one_child(e, kids))

    def guard(self, e: ET.Element, kids: list[ET.Element]) -> py_trees.behaviour.Behaviour:
        cond = kids[0]
        if len(kids) != 2:
            raise self.fail(e, f"a guard ({cond.tag} first) has its condition and one child, this one has "
                               f"{len(kids) - 1} children")
        self.ports(e, ())
        factory, own = GUARDS[cond.tag]
        self.ports(cond, own)
        args = [self.number(cond, p, float, required=True) for p in own]
        g = factory(self.node(kids[1]), *args)
        g.name = e.get("name") or g.name
        return g

    def number(self, e: ET.Element, port: str, typ: type, required: bool = False) -> Any:
        text = e.get(port)
        if text is None:
            if required:
                raise self.fail(e, f"port {port} is required")
            return None
        # through a float: NaN, infinities and numbers too large for one (they would overflow later) are refused
        try:
            x = float(text)
        except ValueError:
            x = math.nan
        if not math.isfinite(x) or (typ is int and not x.is_integer()):
            raise self.fail(e, f"port {port}: expected {'an integer' if typ is int else 'a finite number'}, got "
                               f"{_shown(text)}")
        v = int(x) if typ is int else x
        if v < 0:
            raise self.fail(e, f"port {port}: expected a number >= 0, got {_shown(text)}")
        return v

    def ports(self, e: ET.Element, own: tuple[str, ...]) -> None:
        """Refuse a port the node does not have (blackboard bindings ``{key}`` excepted)."""
        for k, v in e.attrib.items():
            if k in _IGNORED or k in own or (v.startswith("{") and v.endswith("}")):
                continue
            raise self.fail(e, f"unknown port {_shown(k)}" + (f"; its ports: {', '.join(own)}" if own else
                                                       " (this node has no ports)"))

    def legacy(self, e: ET.Element, tag: str, name: str) -> py_trees.behaviour.Behaviour:
        """A node of an earlier file: the class (or sub-tree) for its ``contact_sensing`` port, or the parameters'
        mode; its parameter ports are every one of its behaviours' own."""
        mode = e.get("contact_sensing") or self.params.contact_sensing
        if mode not in CONTACT_SENSING:
            raise self.fail(e, f"port contact_sensing: expected one of {', '.join(CONTACT_SENSING)}, got "
                               f"{_shown(mode)}")
        cls = SKILLS.get(tag)
        if cls is not None:
            try:
                target = for_sensing(cls, mode)
            except ValueError:  # a class of the other mode with no counterpart: the builders make a sub-tree now
                target = None
            if target is not None:
                return self.skill(e, target, name, any_param=True)
        ports = tuple(f for f in _PARAM_TYPES if f != "contact_sensing")
        self.ports(e, ports + ("contact_sensing",))
        overrides = self.overrides(e, ports)
        root = LEGACY_PHASES[tag](replace(self.params, contact_sensing=mode))
        root.name = name
        for n in root.iterate():
            if isinstance(n, ArmSkill):
                n.param_overrides = dict(overrides)
        return root

    def overrides(self, e: ET.Element, reads: tuple[str, ...]) -> dict[str, Any]:
        """The parameter ports of ``e`` among ``reads``, checked as the parameters check them."""
        overrides: dict[str, Any] = {}
        for f in reads:
            text = e.get(f)
            if text is not None:
                overrides[f] = self.param(e, f, text)
        if overrides:
            try:
                replace(self.params, **overrides)
            except ModelError as exc:
                raise self.fail(e, _cut(str(exc))) from None
        return overrides

    def skill(self, e: ET.Element, cls: type, name: str, any_param: bool = False) -> py_trees.behaviour.Behaviour:
        from ..review.describe import skill_parameters

        sig = inspect.signature(cls)
        settings = [p for p in sig.parameters if p != "name"]
        reads = skill_parameters(cls)
        if any_param:  # an earlier file's node: whatever its class read then
            reads = tuple(f for f in _PARAM_TYPES if f != "contact_sensing")
            self.ports(e, tuple(settings) + reads + ("contact_sensing",))
        else:
            self.ports(e, tuple(settings) + reads)
        kwargs: dict[str, Any] = {}
        for p in settings:
            param = sig.parameters[p]
            if e.get(p) is not None:
                kwargs[p] = self.setting(e, p, param)
            elif param.default is inspect.Parameter.empty:
                raise self.fail(e, f"port {p} is required")
        overrides = self.overrides(e, reads)
        node = cls(name=name, **kwargs)
        node.param_overrides = overrides
        return node

    def setting(self, e: ET.Element, port: str, param: inspect.Parameter) -> Any:
        """A constructor setting of a skill, typed by its default (or, without one, its annotation)."""
        text = str(e.get(port))
        default = param.default
        if default is inspect.Parameter.empty:
            default = 0 if str(param.annotation) in ("int", "<class 'int'>") else 0.0
        if isinstance(default, tuple):
            try:
                return tuple(int(x) for x in text.split(";") if x.strip())
            except ValueError:
                raise self.fail(e, f"port {port}: expected axis numbers separated by ';', got {_shown(text)}") \
                    from None
        if isinstance(default, bool):
            if text not in ("true", "false"):
                raise self.fail(e, f"port {port}: expected true or false, got {_shown(text)}")
            return text == "true"
        typ = int if isinstance(default, int) else float
        return self.number(e, port, typ)

    def param(self, e: ET.Element, f: str, text: str) -> Any:
        typ = _PARAM_TYPES[f]
        if typ in ("str", str):
            return text
        try:
            return int(text) if typ in ("int", int) else float(text)
        except ValueError:
            kind = "an integer" if typ in ("int", int) else "a number"
            raise self.fail(e, f"port {f}: expected {kind}, got {_shown(text)}") from None


def load_btcpp_tree(path: str | Path, params: InsertionParams | None = None) -> py_trees.behaviour.Behaviour:
    """The py_trees tree of a BT.CPP v4 XML file (``main_tree_to_execute``, or its only tree); ``params`` are
    the parameters of every skill whose XML does not set its own."""
    p = Path(path)
    root = _parse(p)
    if root.tag != "root" or root.get("BTCPP_format") != "4":
        raise ModelError(f"{p}:{getattr(root, 'line', 1)}: not a BehaviorTree.CPP v4 file "
                         f"(expected <root BTCPP_format=\"4\">)")
    imp = _Importer(p, root, params or InsertionParams())
    main = root.get("main_tree_to_execute")
    if main is None:
        if len(imp.trees) != 1:
            raise ModelError(f"{p}: {len(imp.trees)} BehaviorTrees and no main_tree_to_execute to choose one")
        main = next(iter(imp.trees))
    try:
        return imp.tree(str(main), root)
    except RecursionError:
        raise ModelError(f"{p}: the tree is nested too deeply to build (more than a few hundred levels)") from None
