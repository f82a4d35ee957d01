"""py_trees' tick, without its per-tick overheads: for the decorators and composites the trees are built of.

Every tick of a kinematic trial passes through a dozen of these nodes (the
root selector, three guards, two timeouts, the placement sequence, a retry, a
phase's sequence), and py_trees' own ``tick()`` of each formats a debug
message, lists the ``Status`` enum, and (composites) hands every node its
children yield up through a Python loop. These do the same steps in the same
order: the debug message only when py_trees logs them, the status checked
against a tuple, and ``yield from`` the child's tick, acting on the child once
it has yielded itself (which every py_trees node does last). The nodes are
py_trees' classes under the same names (:class:`Sequence`, :class:`Selector`
here; the guards, timeouts and retries in :mod:`.guards`), so the pictures,
descriptions and BT.CPP exports show the same tree.
"""

from __future__ import annotations

import itertools
from typing import Iterator

import py_trees
from py_trees.common import Status

__all__ = ["decorator_tick", "Sequence", "Selector"]

_STATUSES = tuple(Status)  # membership by identity first: no enum hashing
_RUNNING, _SUCCESS, _FAILURE, _INVALID = Status.RUNNING, Status.SUCCESS, Status.FAILURE, Status.INVALID
_LOGGING = py_trees.logging  # its ``level`` (read on every tick: it may change) below INFO: py_trees' debug messages
_INFO = py_trees.logging.Level.INFO

Node = py_trees.behaviour.Behaviour


def decorator_tick(node: py_trees.decorators.Decorator) -> Iterator[Node]:
    """py_trees' ``Decorator.tick()`` for ``node``, step for step: initialise when not running, tick the child,
    ``update()``, stop on a terminal status, yield the node."""
    if _LOGGING.level < _INFO:
        node.logger.debug(f"{node.__class__.__name__}.tick()")
    if node.status != _RUNNING:
        node.initialise()
    yield from node.decorated.tick()
    new_status = node.update()
    if new_status not in _STATUSES:
        node.logger.error(f"A behaviour returned an invalid status, setting to INVALID [{new_status}][{node.name}]")
        new_status = _INVALID
    if new_status != _RUNNING:
        node.stop(new_status)
    node.status = new_status
    yield node


class Sequence(py_trees.composites.Sequence):
    """Tick the children in turn while they succeed (py_trees' Sequence, its tick without the overheads)."""

    def tick(self) -> Iterator[Node]:
        """py_trees' ``Sequence.tick()``: (re)start or resume at the remembered child, tick the children in order,
        stop at the first that does not succeed (a running one leaves the sequence running)."""
        if _LOGGING.level < _INFO:
            self.logger.debug(f"{self.__class__.__name__}.tick()")
        index = 0
        if self.status != _RUNNING:
            self.current_child = self.children[0] if self.children else None
            for child in self.children:
                if child.status != _INVALID:
                    child.stop(_INVALID)
            self.initialise()
        elif self.memory and self.current_child is not None:
            index = self.children.index(self.current_child)
        else:
            self.current_child = self.children[0] if self.children else None
        if not self.children:
            self.current_child = None
            self.stop(_SUCCESS)
            yield self
            return
        for child in itertools.islice(self.children, index, None):
            yield from child.tick()
            if child.status != _SUCCESS:
                yield from self._ended_at(child, index)
                return
            if index + 1 < len(self.children):
                self.current_child = self.children[index + 1]
                index += 1
        self.stop(_SUCCESS)
        yield self

    def _ended_at(self, child: Node, index: int) -> Iterator[Node]:
        """The child at ``index`` did not succeed: without memory the rest is reset; its failure ends the sequence,
        its running keeps it running."""
        if not self.memory:
            for later in itertools.islice(self.children, index + 1, None):
                if later.status != _INVALID:
                    later.stop(_INVALID)
        if child.status != _RUNNING:
            self.stop(child.status)
        else:
            self.status = child.status
        yield self


class Selector(py_trees.composites.Selector):
    """Tick the children in priority order until one runs or succeeds (py_trees' Selector, its tick without the
    overheads)."""

    def tick(self) -> Iterator[Node]:
        """py_trees' ``Selector.tick()``: from the remembered child (with memory) or the first, the first child that
        runs or succeeds decides; a change of child stops the ones after it; all failing, the selector fails."""
        if _LOGGING.level < _INFO:
            self.logger.debug(f"{self.__class__.__name__}.tick()")
        if self.status != _RUNNING:
            if _LOGGING.level < _INFO:
                self.logger.debug(f"{self.__class__.__name__}.tick() [!RUNNING->reset current_child]")
            self.current_child = self.children[0] if self.children else None
            self.initialise()
        if not self.children:
            self.current_child = None
            self.stop(_FAILURE)
            yield self
            return
        index = 0
        if self.memory:
            assert self.current_child is not None
            index = self.children.index(self.current_child)
            for child in itertools.islice(self.children, None, index):
                if child.status != _INVALID:
                    child.stop(_INVALID)
        previous = self.current_child
        for child in itertools.islice(self.children, index, None):
            yield from child.tick()
            if child.status == _RUNNING or child.status == _SUCCESS:
                self._chose(child, previous)
                yield self
                return
        self.stop(_FAILURE)
        self.current_child = self.children[-1]
        yield self

    def _chose(self, child: Node, previous: Node | None) -> None:
        """``child`` runs or succeeded: it becomes the current child (a new one stops every child after it), and
        its status the selector's (success stops the selector)."""
        self.current_child = child
        if previous is None or previous != child:
            passed = False
            for other in self.children:
                if passed and other.status != _INVALID:
                    other.stop(_INVALID)
                passed = True if other == child else passed
        if child.status == _SUCCESS:
            self.stop(child.status)
        else:
            self.status = child.status
