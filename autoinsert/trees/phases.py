"""Phases that are tree structure, and the choice of behaviours by the backend's sensing mode.

A phase a reviewer should see stage by stage is a memory ``Sequence`` of
:class:`~autoinsert.skills.PhaseStep` behaviours sharing one
:class:`~autoinsert.skills.StepContext` (:func:`steps`); the trees build
them here, and :mod:`.btcpp_import` links the steps of an imported sequence
the same way. Which class each behaviour is comes from the parameters'
``contact_sensing`` (the backend's declared capability), through
:func:`autoinsert.skills.for_sensing`, when the tree is built.
"""

from __future__ import annotations

import py_trees

from ..skills import (FORCE_ONLY, CheckHeight, FitRailLine, InsertionParams, LevelOverSeat, LiftOffRails,
                      LowerIntoOpening, ProbeRail, SettleAgainstRail, SlideToRail, SquareToRail, TouchRail, for_sensing,
                      link_steps)
from .ticking import Sequence

__all__ = ["steps", "square_to_rail", "rotate_into_place", "verify_seated", "slide_to_rail", "SQUARE_BY_TOUCHES",
           "ROTATE_INTO_PLACE", "VERIFY_SEATED"]

SQUARE_BY_TOUCHES = "SquareToRailByTouches"
ROTATE_INTO_PLACE = "RotateIntoPlace"
VERIFY_SEATED = "VerifySeated"


def steps(name: str, children: list[py_trees.behaviour.Behaviour]) -> py_trees.composites.Sequence:
    """A phase as tree structure: a memory sequence of ``children`` whose steps share one context."""
    link_steps(children)
    return Sequence(name, memory=True, children=children)


def square_to_rail(params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """Find the x rail's heading: with motion and force sensing :class:`~autoinsert.skills.SquareToRail` (turn
    until the rail stops the far part of the edge); with force only the ``SquareToRailByTouches`` sequence (touch
    the rail with two parts of the face, fit the line through the touches)."""
    if params.contact_sensing == FORCE_ONLY:
        return steps(SQUARE_BY_TOUCHES, [TouchRail(0), TouchRail(1), FitRailLine()])
    return SquareToRail()


def rotate_into_place(params: InsertionParams) -> py_trees.composites.Sequence:
    """Lift off the rails, level over the seat, lower into the opening, settle against the -x then the -y rail
    (:mod:`autoinsert.skills.rotate_into_place`), with the behaviours for ``params.contact_sensing``."""
    mode = params.contact_sensing
    return steps(ROTATE_INTO_PLACE, [
        for_sensing(LiftOffRails, mode)(),
        LevelOverSeat(),
        for_sensing(LowerIntoOpening, mode)(),
        for_sensing(SettleAgainstRail, mode)(0),
        for_sensing(SettleAgainstRail, mode)(1),
    ])


def verify_seated(params: InsertionParams) -> py_trees.composites.Sequence:
    """Check the height, probe towards the +x rail and back, then the +y rail and back
    (:mod:`autoinsert.skills.verify`), with the behaviours for ``params.contact_sensing``."""
    probe = for_sensing(ProbeRail, params.contact_sensing)
    return steps(VERIFY_SEATED, [CheckHeight(), probe(0), probe(1)])


def slide_to_rail(params: InsertionParams, axis: int, keep_axes: tuple[int, ...] = ()) -> py_trees.behaviour.Behaviour:
    """The slide to the ``-axis`` rail for ``params.contact_sensing``, named ``<class> -x`` or ``-y``."""
    cls = for_sensing(SlideToRail, params.contact_sensing)
    return cls(axis, keep_axes=keep_axes, name=f"{cls.__name__} -{'xy'[axis]}")
