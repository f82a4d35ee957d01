"""Insertion skills: py_trees behaviours that move the plate by contact (thesis section 5.4)."""

from .align_rotate import RotateIntoPlace, SquareToRail
from .base import ArmSkill
from .context import KEYS, NAMESPACE, InsertionParams
from .pitch_corner import PitchCornerContact
from .slide_to_rail import SlideToRail
from .verify import VerifySeated

__all__ = [
    "ArmSkill",
    "InsertionParams",
    "KEYS",
    "NAMESPACE",
    "PitchCornerContact",
    "RotateIntoPlace",
    "SlideToRail",
    "SquareToRail",
    "VerifySeated",
]
