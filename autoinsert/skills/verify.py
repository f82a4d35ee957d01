"""VerifySeated, as tree structure: confirm the plate is in with controlled probing motions, not one force reading.

A force from the plate's centre, normal to the floor, also appears when the
plate sits flat on top of the rails. Seated means the plate is down at the
floor the corner touches found, and it can move by about the clearance, no
more, towards the +x and +y rails before they stop it. The phase is a
``Sequence`` (``VerifySeated``, built by
:func:`autoinsert.trees.phases.verify_seated`) of

1. :class:`CheckHeight`: every lower corner within ``floor_tol_m`` (and a
   margin) of the found floor, else ``hung``; where the plate is becomes home;
2. :class:`ProbeRail` +x, then +y: move towards the rail until it stops the
   plate (or pushes back), no further than the clearance and ``probe_m``
   (else ``hung``), and back home.

The steps hand over as :class:`~.base.PhaseStep` says: the probe started in
the tick the height check (or the probe before) ended starts moving with the
next sample, as the stage machine it replaces did.
"""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from .base import ForceOnly, MotionAndForce, PhaseStep
from .slide_to_rail import BLOCKED_TICKS

__all__ = ["CheckHeight", "ProbeRail", "ProbeRailByForce", "HEIGHT_MARGIN_M"]

HEIGHT_MARGIN_M = 0.0005  # beyond the tolerance the landing used (params.floor_tol_m)
_HOME = "home"  # the context's value: the plate pose (believed frame) the probes start from and return to


class CheckHeight(PhaseStep):
    """Is every lower corner of the plate down at the floor the corner touches found? Where it is becomes home."""

    def __init__(self, name: str = "CheckHeight") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: where the plate is now is home for the probes."""
        super().initialise()
        self.context.values[_HOME] = self.plate_pose()
        self._last_step = None
        self.phase("checking the height")

    def update(self) -> Status:
        """Called by py_trees on the step's ticks: the verdict on this tick's pose (it never waits)."""
        if self.taking_over():
            return Status.RUNNING
        assert self.receptacle is not None
        P = self.plate_pose()
        corners = self.receptacle.plate.lower_face_corners() @ P[:3, :3].T + P[:3, 3]
        z = float(np.max(np.abs(corners[:, 2])))
        if z > self.params.floor_tol_m + HEIGHT_MARGIN_M:
            return self.fail("hung", f"a corner rests {z * 1e3:.1f} mm from the floor the plate found")
        return Status.SUCCESS


class _Probe(PhaseStep):
    """Probe towards ``+axis`` (0: x, 1: y, believed) from home until the rail stops the plate, then go home."""

    def __init__(self, axis: int, name: str | None = None) -> None:
        super().__init__(name or f"{type(self).__name__} +{'xy'[axis]}")
        self.axis = axis

    def initialise(self) -> None:
        """Called by py_trees on the step's first tick: the probe starts from home (the height check's pose)."""
        super().initialise()
        home = self.context.values.get(_HOME)
        if home is None:  # not after a height check: from here
            home = self.context.values[_HOME] = self.plate_pose()
        self.home: np.ndarray = home
        self.stage = "probe"
        self.blocked = 0
        self.pushed = 0
        self._last_step = None
        self.phase(f"probing towards +{'xy'[self.axis]}")

    def _stopped(self, P: np.ndarray) -> bool:
        """Has the rail stopped the probe (the plate now at ``P``)?"""
        raise NotImplementedError

    def update(self) -> Status:
        """Called by py_trees on every tick the step runs: one probe step, the rail met, or the way home."""
        if self.taking_over():
            return Status.RUNNING
        assert self.receptacle is not None
        p = self.params
        P = self.plate_pose()
        axis = self.axis
        if self.stage == "probe":
            moved = P[axis, 3] - self.home[axis, 3]
            limit = self.receptacle.clearance_m + p.probe_m
            if self._stopped(P):
                if moved > limit:
                    return self.fail("hung", "the rail is further than the clearance: the plate is not inside")
                self.hold()
                self.command_plate(self.home)
                self.stage = "return"
                return Status.RUNNING
            if moved > limit:
                return self.fail("hung", f"no rail within {limit * 1e3:.1f} mm towards +{'xy'[axis]}")
            d = self.press((2,))
            d[axis] = p.probe_speed_m_s * self.dt
            self.step(P, d)
            return Status.RUNNING
        # return to where the probe began
        if self.arm is not None and self.arm.at_goal():
            if axis == 1:
                self.phase("verified: down on the floor, inside both rails")
            return Status.SUCCESS
        return Status.RUNNING


class ProbeRail(MotionAndForce, _Probe):
    """Probe towards ``+axis`` until the rail stops the plate following, or pushes back; then back home."""

    def _stopped(self, P: np.ndarray) -> bool:
        f = self.followed(P, axis=self.axis)
        self.blocked = self.blocked + 1 if f is False else 0
        self.pushed = self.pushed + 1 if self.pushback_n(self.axis, -1.0) > self.params.rail_force_n else 0
        return self.blocked >= BLOCKED_TICKS or self.pushed >= self.params.pushed_ticks


class ProbeRailByForce(ForceOnly, _Probe):
    """Probe towards ``+axis`` until the rail pushes back harder than ``rail_force_n`` for ``pushed_ticks``; then
    back home."""

    def _stopped(self, P: np.ndarray) -> bool:
        self.pushed = self.pushed + 1 if self.pushback_n(self.axis, -1.0) > self.params.rail_force_n else 0
        return self.pushed >= self.params.pushed_ticks
