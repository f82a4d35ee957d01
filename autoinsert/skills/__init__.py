"""Insertion skills: py_trees behaviours that move the plate by contact (thesis section 5.4).

Every behaviour whose decisions depend on how contact is sensed comes in two
classes, one per ``contact_sensing`` mode; :data:`SENSING_VARIANTS` pairs
them and :func:`for_sensing` gives the class for a mode. The tree builders
(:mod:`autoinsert.trees`) choose with it when they build a tree, from the
backend's declared ``params.contact_sensing``; no behaviour reads that flag.
"""

from __future__ import annotations

from typing import TypeVar, cast

from .align_rotate import FitRailLine, SquareToRail, TouchRail
from .base import ArmSkill, ForceOnly, MotionAndForce, PhaseStep, StepContext, link_steps
from .compliant_seat import SeatCompliant, SeatCompliantByForce
from .direct import DirectInsert, DirectInsertByForce
from .keys import KEYS, NAMESPACE
from .params import CONTACT_SENSING, FORCE_ONLY, KINEMATIC_DEFAULTS, MOTION_AND_FORCE, InsertionParams, backend_params
from .pitch_corner import PitchCornerContact, PitchCornerContactByForce
from .rotate_into_place import (LevelOverSeat, LiftOffRails, LiftOffRailsByForce, LowerIntoOpening,
                                LowerIntoOpeningByForce, SettleAgainstRail, SettleAgainstRailByForce)
from .slide_to_rail import SlideToRail, SlideToRailByForce
from .verify import CheckHeight, ProbeRail, ProbeRailByForce

#: each sensing-dependent behaviour (the "motion+force" class, as the kinematic backend runs it) with its
#: "force" counterpart (the hydraulic arm's); behaviours that need neither serve both and are not listed, and a
#: procedure of one mode only (SquareToRail's turn; the rail touches of SquareToRailByTouches) is chosen by the
#: tree builder as a whole (:func:`autoinsert.trees.phases.square_to_rail`)
SENSING_VARIANTS: dict[type[ArmSkill], type[ArmSkill]] = {
    PitchCornerContact: PitchCornerContactByForce,
    SlideToRail: SlideToRailByForce,
    LiftOffRails: LiftOffRailsByForce,
    LowerIntoOpening: LowerIntoOpeningByForce,
    SettleAgainstRail: SettleAgainstRailByForce,
    ProbeRail: ProbeRailByForce,
    DirectInsert: DirectInsertByForce,
    SeatCompliant: SeatCompliantByForce,
}


_Skill = TypeVar("_Skill", bound=ArmSkill)


def for_sensing(cls: type[_Skill], contact_sensing: str) -> type[_Skill]:
    """The class of the behaviour ``cls`` (either of a :data:`SENSING_VARIANTS` pair, or one that needs no
    sensing mode) for the ``contact_sensing`` mode ("motion+force" or "force"). The two classes of a pair take
    the same constructor arguments."""
    if contact_sensing not in CONTACT_SENSING:
        raise ValueError(f"contact_sensing: expected one of {', '.join(CONTACT_SENSING)}, got {contact_sensing!r}")
    if cls.SENSING is None:
        return cls
    motion = next((m for m, f in SENSING_VARIANTS.items() if cls in (m, f)), None)
    if motion is not None:
        return cast("type[_Skill]", motion if contact_sensing == MOTION_AND_FORCE else SENSING_VARIANTS[motion])
    if cls.SENSING != contact_sensing:
        raise ValueError(f"{cls.__name__} is written for {cls.SENSING!r} contact sensing and has no "
                         f"{contact_sensing!r} counterpart")
    return cls


__all__ = [
    "ArmSkill",
    "MotionAndForce",
    "ForceOnly",
    "PhaseStep",
    "StepContext",
    "link_steps",
    "SENSING_VARIANTS",
    "for_sensing",
    "InsertionParams",
    "KEYS",
    "NAMESPACE",
    "KINEMATIC_DEFAULTS",
    "backend_params",
    "CONTACT_SENSING",
    "MOTION_AND_FORCE",
    "FORCE_ONLY",
    "PitchCornerContact",
    "PitchCornerContactByForce",
    "SlideToRail",
    "SlideToRailByForce",
    "SquareToRail",
    "TouchRail",
    "FitRailLine",
    "LiftOffRails",
    "LiftOffRailsByForce",
    "LevelOverSeat",
    "LowerIntoOpening",
    "LowerIntoOpeningByForce",
    "SettleAgainstRail",
    "SettleAgainstRailByForce",
    "CheckHeight",
    "ProbeRail",
    "ProbeRailByForce",
    "DirectInsert",
    "DirectInsertByForce",
    "SeatCompliant",
    "SeatCompliantByForce",
]
