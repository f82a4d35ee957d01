"""The ``direct`` tree: the thesis' first, rule-based algorithm, as the baseline."""

from __future__ import annotations

import py_trees

from ..skills import InsertionParams, VerifySeated
from ..skills.direct import DirectInsert
from .exploratory import guarded
from .guards import SimTimeout

__all__ = ["direct_tree"]


def direct_tree(params: InsertionParams) -> py_trees.behaviour.Behaviour:
    placement = py_trees.composites.Sequence(
        "Direct placement",
        memory=True,
        children=[
            SimTimeout("DirectInsert timeout", DirectInsert(), params.phase_timeout_s),
            SimTimeout("VerifySeated timeout", VerifySeated(), params.phase_timeout_s),
        ],
    )
    return guarded("Insert (direct)", placement, params)
