"""Insertion trees: the exploratory and direct algorithms under their guards, by name."""

from .registry import TREES, build_tree, load_params, tree_names
from .sensing import Sensing

__all__ = ["TREES", "Sensing", "build_tree", "load_params", "tree_names"]
