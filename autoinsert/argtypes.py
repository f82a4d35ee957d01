"""argparse value types shared by the command-line modules."""

from __future__ import annotations

import argparse
import math

__all__ = ["finite_float", "positive_float", "count", "positive_int"]


def finite_float(text: str) -> float:
    """A finite number, or an argparse error that quotes what was typed."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


def positive_float(text: str) -> float:
    """A finite number above zero."""
    v = finite_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return v


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def count(text: str) -> int:
    """A whole number >= 0 (a count, a seed, an index)."""
    v = _whole(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative")
    return v


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    v = _whole(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return v
