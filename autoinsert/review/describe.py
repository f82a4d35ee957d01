"""A py_trees tree as plain data: every node with a stable id, its kind, and the parameters it uses.

The pictures (:mod:`.display`), the BehaviorTree.CPP export (:mod:`.btcpp`),
the trace header (:mod:`.trace`) and the replay page (:mod:`.replay`) all
start from :func:`describe_tree`, so a node is called the same everywhere.

Ids are the pre-order position (root 0, then depth first, children in
order). Kinds: ``sequence``, ``selector``, ``parallel`` (composites, with
``memory``), ``guard`` (EternalGuard: the condition and its arguments),
``timeout``, ``retry``, ``decorator`` (any other), ``skill`` (an
:class:`~autoinsert.skills.base.ArmSkill`: the :class:`InsertionParams`
fields its code reads, found by reading its source, and its constructor
settings), ``behaviour`` (any other leaf).
"""

from __future__ import annotations

import ast
import functools
import inspect
import textwrap
from dataclasses import replace, dataclass, field, fields
from typing import Any

import py_trees

from ..skills.base import ArmSkill
from ..skills.context import NAMESPACE, InsertionParams

__all__ = ["NodeInfo", "describe_tree", "preorder", "skill_parameters", "skill_settings", "short_key", "unit_of"]

_PARAM_FIELDS = tuple(f.name for f in fields(InsertionParams))

_UNITS = (("_m_s", "m/s"), ("_deg_s", "deg/s"), ("_deg", "deg"), ("_nm", "N m"), ("_n", "N"), ("_s", "s"),
          ("_m", "m"))


def unit_of(name: str) -> str:
    """The unit a parameter's name ends with (``_m`` metres, ``_deg_s`` degrees per second, ...), or ''."""
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def short_key(key: str) -> str:
    """A blackboard key without the insertion namespace: ``/insertion/force_n`` -> ``force_n``."""
    prefix = NAMESPACE.rstrip("/") + "/"
    return key[len(prefix):] if key.startswith(prefix) else key.lstrip("/")


@dataclass(frozen=True)
class NodeInfo:
    """One node of a tree, as the review tools show it."""

    id: int
    name: str
    cls: str  # the behaviour's class name
    kind: str
    parent: int | None
    children: tuple[int, ...] = ()
    memory: bool | None = None  # composites
    params: dict[str, Any] = field(default_factory=dict)  # what the node is configured with, in display order
    reads: tuple[str, ...] = ()  # blackboard keys (namespace stripped)
    writes: tuple[str, ...] = ()
    doc: str = ""  # first line of the class docstring

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "NodeInfo":
        """A node as :meth:`as_json` wrote it (a trace header's ``tree.nodes``)."""
        return cls(id=int(d["id"]), name=str(d["name"]), cls=str(d.get("cls", "")), kind=str(d.get("kind", "")),
                   parent=d.get("parent"), children=tuple(d.get("children", ())), memory=d.get("memory"),
                   params=dict(d.get("params", {})), reads=tuple(d.get("reads", ())),
                   writes=tuple(d.get("writes", ())), doc=str(d.get("doc", "")))

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "name": self.name, "cls": self.cls, "kind": self.kind,
                               "parent": self.parent, "children": list(self.children)}
        if self.memory is not None:
            out["memory"] = self.memory
        if self.params:
            out["params"] = dict(self.params)
        if self.reads:
            out["reads"] = list(self.reads)
        if self.writes:
            out["writes"] = list(self.writes)
        if self.doc:
            out["doc"] = self.doc
        return out


def preorder(root: py_trees.behaviour.Behaviour) -> list[py_trees.behaviour.Behaviour]:
    """Every node, root first, depth first, children in order (py_trees' ``iterate()`` is post-order)."""
    out: list[py_trees.behaviour.Behaviour] = []
    stack = [root]
    while stack:
        node = stack.pop()
        out.append(node)
        stack.extend(reversed(node.children))
    return out


def _own_names(tree: ast.AST) -> set[str]:
    """Local names bound to ``self.params`` (``p = self.params``) anywhere in ``tree``."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and _is_self_params(node.value):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    return names


def _is_self_params(node: ast.AST) -> bool:
    return (isinstance(node, ast.Attribute) and node.attr == "params" and isinstance(node.value, ast.Name)
            and node.value.id == "self")


@functools.lru_cache(maxsize=None)
def skill_parameters(cls: type) -> tuple[str, ...]:
    """The :class:`InsertionParams` fields the code of ``cls`` (and its base classes outside py_trees) reads.

    Read from the source: ``self.params.X`` and ``p.X`` where ``p = self.params``;
    in the order the fields are declared in :class:`InsertionParams`.
    """
    used: set[str] = set()
    for klass in cls.__mro__:
        if not isinstance(klass, type) or not issubclass(klass, py_trees.behaviour.Behaviour) or \
                klass.__module__.split(".")[0] == "py_trees":
            continue
        try:
            src = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        tree = ast.parse(src)
        locals_ = _own_names(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in _PARAM_FIELDS:
                v = node.value
                if _is_self_params(v) or (isinstance(v, ast.Name) and v.id in locals_):
                    used.add(node.attr)
    return tuple(f for f in _PARAM_FIELDS if f in used)


def skill_settings(node: py_trees.behaviour.Behaviour) -> dict[str, Any]:
    """A skill's own constructor settings (``axis``, ``keep_axes``, ``lift_m``, ...), not its name."""
    out: dict[str, Any] = {}
    try:
        sig = inspect.signature(type(node).__init__)
    except (TypeError, ValueError):
        return out
    for pname in sig.parameters:
        if pname in ("self", "name") or not hasattr(node, pname):
            continue
        v = getattr(node, pname)
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, (bool, int, float, str, list)) or v is None:
            out[pname] = v
    return out


def _plain(v: Any) -> Any:
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, (bool, int, str)) or v is None:
        return v
    return str(v)


def _guard_params(node: py_trees.decorators.EternalGuard) -> dict[str, Any]:
    cond = node.condition
    func: Any = cond
    args: tuple[Any, ...] = ()
    kwargs: dict[str, Any] = {}
    if isinstance(cond, functools.partial):
        func, args, kwargs = cond.func, cond.args, dict(cond.keywords or {})
    name = getattr(func, "__name__", type(func).__name__)
    out: dict[str, Any] = {"condition": name.strip("_")}
    try:
        pnames = [p for p in inspect.signature(func).parameters if p != "blackboard"]
    except (TypeError, ValueError):
        pnames = []
    for i, a in enumerate(args):
        if isinstance(a, (bool, int, float, str)):
            out[pnames[i] if i < len(pnames) else f"arg{i}"] = _plain(a)
    for k, v in kwargs.items():
        if isinstance(v, (bool, int, float, str)):
            out[k] = _plain(v)
    return out


def _keys(node: py_trees.behaviour.Behaviour) -> tuple[tuple[str, ...], tuple[str, ...]]:
    reads: set[str] = set()
    writes: set[str] = set()
    clients = list(node.blackboards)
    guard_bb = getattr(node, "blackboard", None)
    if isinstance(guard_bb, py_trees.blackboard.Client) and guard_bb not in clients:
        clients.append(guard_bb)
    for c in clients:
        reads.update(c.read)
        writes.update(c.write)
        writes.update(c.exclusive)
    return tuple(sorted(short_key(k) for k in reads)), tuple(sorted(short_key(k) for k in writes))


_KINDS: tuple[tuple[type, str], ...] = (  # most specific first
    (py_trees.composites.Selector, "selector"),
    (py_trees.composites.Sequence, "sequence"),
    (py_trees.composites.Parallel, "parallel"),
    (py_trees.decorators.EternalGuard, "guard"),
    (py_trees.decorators.Timeout, "timeout"),
    (py_trees.decorators.Retry, "retry"),
    (py_trees.decorators.Decorator, "decorator"),
    (py_trees.composites.Composite, "composite"),
    (ArmSkill, "skill"),
)


def _kind(node: py_trees.behaviour.Behaviour) -> str:
    return next((name for cls, name in _KINDS if isinstance(node, cls)), "behaviour")


def _params(node: py_trees.behaviour.Behaviour, kind: str, params: InsertionParams) -> dict[str, Any]:
    if kind == "guard":
        return _guard_params(node)  # type: ignore[arg-type]
    if kind == "timeout":
        clock = "simulated" if type(node) is not py_trees.decorators.Timeout else "wall"
        return {"duration_s": _plain(float(node.duration)), "clock": clock}  # type: ignore[attr-defined]
    if kind == "retry":
        return {"num_failures": int(node.num_failures)}  # type: ignore[attr-defined]
    if kind == "parallel":
        pol = node.policy  # type: ignore[attr-defined]
        out: dict[str, Any] = {"policy": type(pol).__name__, "synchronise": bool(getattr(pol, "synchronise", False))}
        if getattr(pol, "children", None):
            out["selected"] = [node.children.index(c) for c in pol.children]
        return out
    if kind == "skill":
        out = skill_settings(node)
        own = getattr(node, "param_overrides", None)
        mine = replace(params, **own) if own else params
        for f in skill_parameters(type(node)):
            out[f] = _plain(getattr(mine, f))
        return out
    if isinstance(node, py_trees.decorators.Repeat):
        return {"num_success": int(node.num_success)}
    return {}


_MEMORY_COMPOSITES = (py_trees.composites.Sequence, py_trees.composites.Selector)


def describe_tree(root: py_trees.behaviour.Behaviour, params: InsertionParams | None = None) -> list[NodeInfo]:
    """Every node of ``root`` in pre-order (index == id).

    ``params`` are the parameters the tree was built with: skills take theirs
    only at ``setup()``, so the values shown come from here (defaults when None).
    """
    params = params or InsertionParams()
    nodes = preorder(root)
    index = {n.id: i for i, n in enumerate(nodes)}
    out = []
    for i, n in enumerate(nodes):
        kind = _kind(n)
        reads, writes = _keys(n)
        own = vars(type(n)).get("__doc__") if type(n).__module__.startswith("autoinsert.") else None
        doc = inspect.cleandoc(own).splitlines() if isinstance(own, str) and own.strip() else []
        own_doc = doc[0] if doc else ""
        out.append(NodeInfo(
            id=i,
            name=n.name,
            cls=type(n).__name__,
            kind=kind,
            parent=index[n.parent.id] if n.parent is not None and n.parent.id in index else None,
            children=tuple(index[c.id] for c in n.children),
            memory=bool(n.memory) if isinstance(n, _MEMORY_COMPOSITES) else None,
            params=_params(n, kind, params),
            reads=reads,
            writes=writes,
            doc=own_doc,
        ))
    return out


def format_params(params: dict[str, Any]) -> list[str]:
    """``name = value unit`` lines of a node's parameters."""
    lines = []
    for k, v in params.items():
        if isinstance(v, bool):
            text = "yes" if v else "no"
        elif isinstance(v, float):
            text = f"{v:g}"
        else:
            text = str(v)
        unit = unit_of(k) if isinstance(v, (int, float)) and not isinstance(v, bool) else ""
        lines.append(f"{k} = {text}{(' ' + unit) if unit else ''}")
    return lines


__all__ += ["format_params"]
