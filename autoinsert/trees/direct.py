"""The ``direct`` tree: the thesis' first, rule-based algorithm, as the baseline."""

from __future__ import annotations

import py_trees

from ..skills import DirectInsert, InsertionParams, for_sensing
from .exploratory import guarded
from .phases import verify_seated
from .guards import SimTimeout
from .ticking import Sequence

__all__ = ["direct_tree"]


def direct_tree(params: InsertionParams) -> py_trees.behaviour.Behaviour:
    """Lower, correct by the rule, verify: with the behaviours for ``params.contact_sensing``."""
    insert, verify = for_sensing(DirectInsert, params.contact_sensing)(), verify_seated(params)
    placement = Sequence(
        "Direct placement",
        memory=True,
        children=[
            SimTimeout(f"{insert.name} timeout", insert, params.phase_timeout_s),
            SimTimeout(f"{verify.name} timeout", verify, params.phase_timeout_s),
        ],
    )
    return guarded("Insert (direct)", placement, params)
