"""The ``compliant`` tree (experimental, issue 13): find the floor by touches, then let contact seat the plate.

:class:`~autoinsert.skills.compliant_seat.SeatCompliant` replaces the
exploratory tree's rail-locating phases (slide, square, slide, rotate,
verify): with the position layer's admittance the arm yields to the rails, so
their pushes align the plate instead of a believed receptacle frame. It runs
under the same guards as the exploratory tree. Its measured success on the
pybullet testbed is in docs/benchmarks.md ("Compliant seating").
"""

from __future__ import annotations

import py_trees

from ..skills import InsertionParams, PitchCornerContact, SeatCompliant, for_sensing
from .exploratory import guarded, phase
from .ticking import Sequence

__all__ = ["compliant_tree"]


def compliant_tree(params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """Pitch a corner onto the floor (its height and tilt), then seat the plate compliantly: with the behaviours
    for ``params.contact_sensing``."""
    mode = params.contact_sensing
    placement = Sequence(
        "Compliant placement", memory=True,
        children=[phase(for_sensing(PitchCornerContact, mode)(), params),
                  phase(for_sensing(SeatCompliant, mode)(), params)],
    )
    return guarded("Insert (compliant)", placement, params)
