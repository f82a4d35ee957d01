"""Tree pictures: text with guards and parameters, dot with decorators and skill parameters, svg/png via Graphviz."""

from __future__ import annotations

import re
import shutil

import py_trees
import pytest

from autoinsert.review import display
from autoinsert.review.describe import describe_tree, skill_parameters
from autoinsert.skills import InsertionParams
from autoinsert.skills.base import ArmSkill
from autoinsert.trees.registry import build_tree, tree_names

GUARDS = ("Force < 400 N", "Sensors sane", "Within workspace and joint limits")


class _ProbeSkill(ArmSkill):
    def update(self):  # reads two parameters, one through a local alias
        p = self.params
        if self.params.touch_force_n > 0 and p.max_attempts:
            return py_trees.common.Status.RUNNING
        return py_trees.common.Status.FAILURE


def test_skill_parameters_are_read_from_the_source() -> None:
    from dataclasses import fields

    base = set(skill_parameters(ArmSkill))  # what the shared base class itself reads (if anything)
    order = [f.name for f in fields(InsertionParams)]
    expected = tuple(f for f in order if f in base | {"touch_force_n", "max_attempts"})
    assert skill_parameters(_ProbeSkill) == expected


@pytest.mark.parametrize("name", tree_names())
def test_unicode_shows_guards_and_skill_parameters(name: str) -> None:
    text = display.render(build_tree(name), "unicode")
    for guard in GUARDS:
        assert guard in text
    assert "simulated clock" in text  # the timeouts, with their clock
    infos = describe_tree(build_tree(name))
    for info in infos:
        assert info.name in text
        if info.kind == "skill":
            for k in info.params:
                assert f"{k}=" in text, f"{info.name}: parameter {k} not shown"


def test_ascii_is_ascii() -> None:
    text = display.render(build_tree("exploratory"), "ascii")
    text.encode("ascii")
    assert "Force < 400 N" in text


def test_dot_has_decorators_as_nodes_and_skill_parameters() -> None:
    root = build_tree("exploratory")
    dot = display.render(root, "dot")
    assert dot.startswith("digraph")
    infos = describe_tree(root)
    decorators = [i for i in infos if i.kind in ("guard", "timeout", "retry")]
    assert len(decorators) >= 5
    for info in decorators:
        assert f'"{info.name}" [' in dot or f"{info.name} [" in dot, f"decorator {info.name} is not a node"
    for info in infos:
        if info.kind == "skill":
            for k in info.params:
                assert re.search(rf"{k} = ", dot), f"{info.name}: {k} missing from the dot labels"
    assert "guard: force_below(limit_n=400 N)" in dot
    assert "retry: up to 2 attempts" in dot
    assert "sequence, with memory" in dot


def test_pictures_show_the_configured_parameters() -> None:
    params = InsertionParams(force_limit_n=500.0, touch_force_n=12.0)
    root = build_tree("exploratory", params)
    dot = display.render(root, "dot", params)
    assert "limit_n=500 N" in dot
    assert "touch_force_n = 12 N" in dot
    assert "touch_force_n=12 N" in display.render(root, "unicode", params)


@pytest.mark.skipif(shutil.which("dot") is None,
                    reason="Graphviz's dot is not installed (`make test` installs it via `make system-tools`)")
@pytest.mark.parametrize("fmt", ["svg", "png"])
def test_svg_and_png_with_graphviz(fmt: str) -> None:
    out = display.render(build_tree("direct"), fmt)
    if fmt == "svg":
        assert "<svg" in out and "DirectInsert" in out and "Sensors sane" in out
    else:
        assert isinstance(out, bytes) and out.startswith(b"\x89PNG") and len(out) > 5000


@pytest.mark.parametrize("fmt", ["svg", "png"])
def test_clear_error_without_graphviz(monkeypatch: pytest.MonkeyPatch, fmt: str) -> None:
    monkeypatch.setattr(display.shutil, "which", lambda name: None)
    with pytest.raises(display.MissingTool) as err:
        display.render(build_tree("direct"), fmt)
    msg = str(err.value)
    assert f"--format {fmt} needs Graphviz's `dot` program" in msg
    assert "apt-get install graphviz" in msg and "--format dot" in msg
    assert isinstance(err.value, OSError)  # the CLI prints it as one sentence, exit code 2


def test_unknown_format() -> None:
    with pytest.raises(ValueError, match="unknown tree picture format 'jpeg'"):
        display.render(build_tree("direct"), "jpeg")
