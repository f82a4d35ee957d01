"""The ``exploratory`` tree: the thesis' second, more successful algorithm, built from the four skills."""

from __future__ import annotations

import py_trees

from ..skills import AlignAndRotate, InsertionParams, PitchCornerContact, SlideToRail, VerifySeated
from .guards import BackOff, SimTimeout, force_guard, sensor_guard, workspace_guard

__all__ = ["exploratory_tree", "guarded"]


def guarded(name: str, placement: py_trees.behaviour.Behaviour, params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """``placement`` under the force, sensor and workspace guards and the total timeout; back off on failure."""
    body = force_guard(sensor_guard(workspace_guard(SimTimeout("Total time", placement, params.total_timeout_s))),
                       params.force_limit_n)
    abort = py_trees.composites.Sequence(
        "Back off and abort", memory=True,
        children=[BackOff(), py_trees.behaviours.Failure("Abort")],
    )
    return py_trees.composites.Selector(name, memory=True, children=[body, abort])


def _phase(skill: py_trees.behaviour.Behaviour, params: InsertionParams, retries: int = 0) -> py_trees.behaviour.Behaviour:
    timed = SimTimeout(f"{skill.name} timeout", skill, params.phase_timeout_s)
    if retries:
        return py_trees.decorators.Retry(f"Retry {skill.name}", timed, num_failures=retries + 1)
    return timed


def exploratory_tree(params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """Pitch a corner onto the floor, slide it into the rails' corner, square and rotate down, verify."""
    placement = py_trees.composites.Sequence(
        "Exploratory placement",
        memory=True,
        children=[
            _phase(PitchCornerContact(), params),
            _phase(SlideToRail(0, name="SlideToRail -x"), params, retries=1),
            _phase(SlideToRail(1, keep_axes=(0,), name="SlideToRail -y"), params, retries=1),
            _phase(AlignAndRotate(), params),
            _phase(VerifySeated(), params),
        ],
    )
    return guarded("Insert (exploratory)", placement, params)
