"""Trees by name; the error for an unknown name lists the known ones."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import py_trees

from ..robot.model import ModelError, parse_yaml, read_text_file
from ..skills import InsertionParams
from ..skills.context import backend_params
from .compliant import compliant_tree
from .direct import direct_tree
from .exploratory import exploratory_tree

__all__ = ["TREES", "build_tree", "tree_names", "load_params"]

TREES: dict[str, Callable[[InsertionParams], py_trees.behaviour.Behaviour]] = {
    "exploratory": exploratory_tree,
    "direct": direct_tree,
    "compliant": compliant_tree,
}


def tree_names() -> tuple[str, ...]:
    return tuple(sorted(TREES))


def build_tree(name: str, params: InsertionParams | None = None) -> py_trees.behaviour.Behaviour:
    """A fresh tree called ``name`` with ``params`` (defaults that work when None); a name ending in ``.xml`` is
    a BehaviorTree.CPP v4 file (Groot2's), built by :func:`autoinsert.trees.btcpp_import.load_btcpp_tree`."""
    if name.endswith(".xml"):
        from .btcpp_import import load_btcpp_tree

        return load_btcpp_tree(name, params or InsertionParams())
    try:
        factory = TREES[name]
    except KeyError:
        raise ModelError(f"unknown tree {name!r}; known trees: {', '.join(tree_names())}") from None
    return factory(params or InsertionParams())


def load_params(path: str | Path | None, backend: str | None = None) -> InsertionParams:
    """Tree parameters from a YAML (or JSON) file over the defaults of ``backend`` (None: the plain defaults,
    see :func:`autoinsert.skills.context.backend_params`); no file gives those defaults."""
    if path is None:
        return backend_params(backend)
    p = Path(path)
    raw = parse_yaml(read_text_file(p, "tree config"), str(p))
    if isinstance(raw, dict):
        odd = next((k for k in raw if not isinstance(k, str)), None)
        if odd is not None or None in raw:  # YAML keys may be numbers or null; parameter names are text
            raise ModelError(f"{p}: tree parameter names are text, got {odd!r}")
    return backend_params(backend, raw)
