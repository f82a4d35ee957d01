"""The ``exploratory`` tree: the thesis' second, more successful algorithm (section 5.4), built from its skills.

Pitch a corner by a known amount and lower it onto the floor (touching the
floor three times: its height and tilt), slide it to the x rail, square the
long edge against that rail (the receptacle's heading), slide along it to the
y rail, rotate the plate level into place (lift, level over the seat, lower,
settle into the rails' corner: a sub-tree), verify by probing (check the height,
probe towards +x and +y: a sub-tree). Each phase has
its own memory and recovery (back off and retry when the expected contact is
not found within its maximum displacement) and its own timeout; all of it runs
under the force, sensor, workspace and total-time guards, and any failure
backs off before the tree reports it.

The behaviours are chosen for the backend's ``contact_sensing`` when the tree
is built (:func:`autoinsert.skills.for_sensing`): with motion and force
sensing (the kinematic backend) ``PitchCornerContact``, ``SlideToRail``,
``SquareToRail``, ...; with force only (the hydraulic arm) the corner touches
are made with three corners (``PitchCornerContactByForce``), the slides
hover (``SlideToRailByForce``), the rail's heading comes from two touches
(the ``SquareToRailByTouches`` sub-tree: ``TouchRail`` 1, 2, ``FitRailLine``)
and every contact is told by the wrist's push (the ``...ByForce`` steps).
"""

from __future__ import annotations

import py_trees

from ..skills import InsertionParams, PitchCornerContact, for_sensing
from .guards import BackOff, Retry, SimTimeout, force_guard, sensor_guard, workspace_guard
from .phases import rotate_into_place, slide_to_rail, square_to_rail, verify_seated
from .ticking import Selector, Sequence

__all__ = ["exploratory_tree", "guarded", "phase"]


def guarded(name: str, placement: py_trees.behaviour.Behaviour, params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """``placement`` under the force, sensor and workspace guards and the total timeout; back off on failure."""
    body = force_guard(sensor_guard(workspace_guard(SimTimeout("Total time", placement, params.total_timeout_s))),
                       params.force_limit_n)
    abort = Sequence(
        "Back off and abort", memory=True,
        children=[BackOff(), py_trees.behaviours.Failure("Abort")],
    )
    return Selector(name, memory=True, children=[body, abort])


def phase(skill: py_trees.behaviour.Behaviour, params: InsertionParams, retries: int = 0) -> py_trees.behaviour.Behaviour:
    """``skill`` (a behaviour or a phase's sub-tree) under its own timeout, retried ``retries`` times."""
    timed = SimTimeout(f"{skill.name} timeout", skill, params.phase_timeout_s)
    if retries:
        return Retry(f"Retry {skill.name}", timed, num_failures=retries + 1)
    return timed


def exploratory_tree(params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """Pitch a corner onto the floor, slide it to the x rail, square to it, slide to the y rail, rotate into place,
    verify: with the behaviours for ``params.contact_sensing``."""
    mode = params.contact_sensing
    placement = Sequence(
        "Exploratory placement",
        memory=True,
        children=[
            phase(for_sensing(PitchCornerContact, mode)(), params),
            phase(slide_to_rail(params, 0), params, retries=1),
            phase(square_to_rail(params), params),
            phase(slide_to_rail(params, 1, keep_axes=(0,)), params, retries=1),
            phase(rotate_into_place(params), params),
            phase(verify_seated(params), params),
        ],
    )
    return guarded("Insert (exploratory)", placement, params)
