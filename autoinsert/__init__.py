"""autoinsert: a behaviour-tree planner that inserts a heavy plate with a Schilling Titan II."""

__version__ = "0.1.0"
__all__ = ["__version__"]
