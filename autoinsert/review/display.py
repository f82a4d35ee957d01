"""Pictures of a tree: unicode and ascii text, Graphviz dot, and SVG or PNG rendered by Graphviz.

Text comes from ``py_trees.display.unicode_tree`` / ``ascii_tree`` with each
node's settings added after it (guard conditions, timeouts, retries, and the
:class:`InsertionParams` each skill reads). The dot graph is
``py_trees.display.dot_tree`` with decorators kept as their own nodes (guards,
timeouts and retries visible) and every node's label replaced by one that
names its kind and lists its parameters. SVG and PNG need Graphviz's ``dot``
program: without it :class:`MissingTool` says so and how to install it.
"""

from __future__ import annotations

import html
import shutil
import subprocess
import textwrap
from typing import Any

import py_trees

from ..skills.context import InsertionParams
from .describe import NodeInfo, describe_tree, format_params, preorder, unit_of

__all__ = ["FORMATS", "MissingTool", "render", "text_tree", "dot_graph", "dot_source", "run_dot"]

FORMATS = ("unicode", "ascii", "dot", "svg", "png", "btcpp-xml")
BINARY_FORMATS = ("png",)

GRAPHVIZ_HINT = ("install Graphviz (Debian/Ubuntu: apt-get install graphviz; macOS: brew install graphviz; "
                 "`make system-tools` installs it where missing), or use --format dot and render it elsewhere")


class MissingTool(FileNotFoundError):
    """A program the review tools need is not installed; the message says which and how to get it."""

    def __init__(self, message: str) -> None:
        super().__init__(message)

    def __str__(self) -> str:
        return str(self.args[0])


_STYLE = {  # kind -> (shape, fill colour)
    "selector": ("octagon", "#9be7f0"),
    "sequence": ("box", "#ffc766"),
    "parallel": ("parallelogram", "#ffe066"),
    "composite": ("box", "#dddddd"),
    "guard": ("hexagon", "#f7b2b2"),
    "timeout": ("ellipse", "#fff1a8"),
    "retry": ("ellipse", "#c9ddff"),
    "decorator": ("ellipse", "#f4f4f8"),
    "skill": ("box", "#bfeabf"),
    "behaviour": ("ellipse", "#d0d0d0"),
}


def _summary(info: NodeInfo) -> str:
    """One line: what kind of node this is, with its main setting."""
    p = info.params
    if info.kind in ("sequence", "selector"):
        return f"{info.kind}, {'with memory' if info.memory else 'reactive (no memory)'}"
    if info.kind == "guard":
        args = ", ".join(f"{k}={_value(k, v)}" for k, v in p.items() if k != "condition")
        keys = ", ".join(info.reads)
        return f"guard: {p.get('condition', '?')}({args})" + (f" on {keys}" if keys else "")
    if info.kind == "timeout":
        return f"timeout {p['duration_s']:g} s, {p['clock']} clock"
    if info.kind == "retry":
        return f"retry: up to {p['num_failures']} attempts"
    if info.kind == "parallel":
        return f"parallel, {p.get('policy', '')}"
    if info.kind == "skill":
        return f"skill {info.cls}"
    return info.cls if info.cls != info.name else info.kind


def _value(k: str, v: Any) -> str:
    text = f"{v:g}" if isinstance(v, float) else str(v)
    unit = unit_of(k) if isinstance(v, (int, float)) and not isinstance(v, bool) else ""
    return f"{text} {unit}" if unit else text


def text_tree(root: py_trees.behaviour.Behaviour, params: InsertionParams | None = None, *,
              ascii_only: bool = False, width: int = 100) -> str:
    """py_trees' text picture, each node followed by its kind and parameters."""
    base = (py_trees.display.ascii_tree if ascii_only else py_trees.display.unicode_tree)(root, show_status=False)
    infos = describe_tree(root, params)
    lines = [ln for ln in base.splitlines() if ln.strip()]
    if len(lines) != len(infos):  # collapsed subtrees: keep py_trees' picture, list parameters after it
        return base.rstrip() + "\n\n" + _legend(infos, ascii_only) + "\n"
    out = []
    for line, info in zip(lines, infos):
        extra = ""
        if info.kind in ("guard", "timeout", "retry", "parallel"):
            extra = f"   [{_summary(info)}]"
        out.append(line + extra)
        if info.kind == "skill" and info.params:
            indent = " " * (len(line) - len(line.lstrip()) + 8)
            text = ", ".join(f"{k}={_value(k, v)}".replace(" ", "\u00a0") for k, v in info.params.items())
            out.extend(w.replace("\u00a0", " ") for w in textwrap.wrap(
                text, width=width, initial_indent=indent, subsequent_indent=indent, break_long_words=False))
    return _ascii("\n".join(out)) + "\n" if ascii_only else "\n".join(out) + "\n"


def _ascii(text: str) -> str:
    return text.encode("ascii", "replace").decode("ascii")


def _legend(infos: list[NodeInfo], ascii_only: bool) -> str:
    rows = []
    for info in infos:
        if info.params:
            rows.append(f"{info.name}: {_summary(info)}; " + ", ".join(format_params(info.params)))
    text = "\n".join(rows)
    return _ascii(text) if ascii_only else text


def _dot_names(root: py_trees.behaviour.Behaviour) -> dict[Any, str]:
    """The node names ``py_trees.display.dot_tree`` gives (duplicates get ``*`` appended, in pre-order)."""
    names: dict[Any, str] = {}
    for node in preorder(root):
        name = node.name
        while name in names.values():
            name += "*"
        names[node.id] = name
    return names


def _html_label(info: NodeInfo) -> str:
    e = html.escape
    rows = [f'<tr><td><b>{e(info.name)}</b></td></tr>',
            f'<tr><td><font point-size="8" color="#444444">{e(_summary(info))}</font></td></tr>']
    if info.kind == "skill":
        for line in format_params(info.params):
            rows.append(f'<tr><td align="left"><font point-size="8">{e(line)}</font></td></tr>')
    return '<<table border="0" cellborder="0" cellspacing="0" cellpadding="1">' + "".join(rows) + "</table>>"


def dot_graph(root: py_trees.behaviour.Behaviour, params: InsertionParams | None = None) -> Any:
    """``py_trees.display.dot_tree`` (decorators not collapsed), relabelled with kinds and parameters."""
    graph = py_trees.display.dot_tree(root, collapse_decorators=False)
    graph.set_name("autoinsert_tree")
    defaults = {"graph": {"fontname": "Helvetica", "nodesep": "0.25", "ranksep": "0.35"},
                "node": {"fontname": "Helvetica"}, "edge": {"fontname": "Helvetica"}}
    for kind, attrs in defaults.items():
        for d in graph.get_node(kind):  # the defaults py_trees set: change them in place
            d.get_attributes().update(attrs)
    infos = describe_tree(root, params)
    names = _dot_names(root)
    by_name = {names[n.id]: info for n, info in zip(preorder(root), infos)}
    for node in graph.get_nodes():
        info = by_name.get(node.get_name().strip('"'))
        if info is None:
            continue
        shape, fill = _STYLE.get(info.kind, ("ellipse", "#d0d0d0"))
        node.set("label", _html_label(info))
        node.set("shape", shape)
        node.set("fillcolor", fill)
        node.set("fontcolor", "black")
        node.set("fontsize", 10)
        node.set("tooltip", f"{info.cls} (node {info.id})")
        if info.kind == "skill":
            node.set("style", "filled,rounded")
        if info.kind == "guard":
            node.set("penwidth", 1.6)
            node.set("color", "#b03030")
    return graph


def dot_source(root: py_trees.behaviour.Behaviour, params: InsertionParams | None = None) -> str:
    return str(dot_graph(root, params).to_string())


def run_dot(source: str, fmt: str, timeout_s: float = 60.0) -> bytes:
    """Render dot ``source`` to ``fmt`` (svg, png) with Graphviz's ``dot`` program."""
    exe = shutil.which("dot")
    if exe is None:
        raise MissingTool(f"--format {fmt} needs Graphviz's `dot` program, which is not on PATH; {GRAPHVIZ_HINT}")
    try:
        proc = subprocess.run([exe, f"-T{fmt}"], input=source.encode("utf-8"), capture_output=True,
                              timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        raise OSError(f"Graphviz `dot -T{fmt}` did not finish within {timeout_s:g} s") from None
    if proc.returncode != 0 or not proc.stdout:
        err = proc.stderr.decode("utf-8", "replace").strip().splitlines()
        raise OSError(f"Graphviz `dot -T{fmt}` failed (exit {proc.returncode}): {err[-1] if err else 'no output'}")
    return proc.stdout


def render(root: py_trees.behaviour.Behaviour, fmt: str, params: InsertionParams | None = None, *,
           tree_id: str | None = None) -> str | bytes:
    """The picture of ``root`` in ``fmt`` (one of :data:`FORMATS`): text, or bytes for png."""
    if fmt == "unicode":
        return text_tree(root, params)
    if fmt == "ascii":
        return text_tree(root, params, ascii_only=True)
    if fmt == "dot":
        return dot_source(root, params)
    if fmt in ("svg", "png"):
        data = run_dot(dot_source(root, params), fmt)
        return data.decode("utf-8") if fmt == "svg" else data
    if fmt == "btcpp-xml":
        from .btcpp import to_btcpp_xml

        return to_btcpp_xml(root, params, tree_id=tree_id or root.name)
    raise ValueError(f"unknown tree picture format {fmt!r}; known: {', '.join(FORMATS)}")
