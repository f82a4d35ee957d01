"""The ``vme`` backend: the Titan II over its VME link (or the link's emulator) under the Cartesian seam.

:func:`open_world` (the backend's ``world`` entry point, :mod:`autoinsert.backends`)
connects a :class:`~autoinsert.robot.vme.backend.VmeRobot` and puts a
:class:`~autoinsert.robot.sensed_arm.SensedArm` with the calibrations it is
given over it. It does not choose calibrations: ``run --robot vme`` checks
where each came from first (:func:`autoinsert.provenance.check_calibration`).

The judge differs by link:

- emulator (``tcp://``): the receptacle is placed first through the
  observer role, with the run's clearance, misalignment and seed, and the
  emulator's truth judges the result (as the testbed's does);
- hardware (``vme://``): there is no truth. The tree's own verification
  (VerifySeated) is what the program knows; unless ``confirm`` is None an
  operator is asked to confirm the seat, and the outcome says who verified it.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from typing import Callable, Iterator

from ...backends import World
from ...faults import FaultSpec
from ...fixture import ReceptacleGeometry, SeatCheck
from ...perception.wrist import WristCalibration
from ..gec import GECModel
from ..sensed_arm import SensedArm
from .connect import link_kind, open_robot
from .observer import observer_judge, stage

__all__ = ["open_world", "operator_judge", "Confirm"]

#: asks the operator a yes/no question; True for yes
Confirm = Callable[[str], bool]


def operator_judge(confirm: Confirm | None) -> Callable[[], SeatCheck]:
    """The hardware judge: the operator's answer, or (``confirm`` None) the tree's verification alone."""

    def judge() -> SeatCheck:
        if confirm is None:
            return SeatCheck(True, 0.0, 0.0, 0.0, "verified by the tree's VerifySeated only (--no-confirm)")
        if confirm("Is the plate seated: on the floor over its whole face, inside all four rails?"):
            return SeatCheck(True, 0.0, 0.0, 0.0, "verified by the tree's VerifySeated and confirmed by the operator")
        return SeatCheck(False, float("nan"), float("nan"), 0.0, "the operator did not confirm the seat")

    return judge


@contextmanager
def open_world(receptacle: ReceptacleGeometry, *, seed: int = 0, link: str, wrist: WristCalibration,
               gec: GECModel | None, controller: str = "bsc+gec", confirm: Confirm | None = None,
               fault: FaultSpec | None = None) -> Iterator[World]:
    """The arm on ``link`` with the given calibrations, and its judge; the robot is shut down on exit.

    ``fault`` (the emulator only): the emulator injects it (:mod:`autoinsert.faults`); its truth stays there.
    """
    kind = link_kind(link)
    if fault is not None and kind != "emulator":
        raise ValueError("a fault can be injected through the emulator only, not on the real arm")
    if kind == "emulator":
        place = {"op": "place", "clearance_m": receptacle.clearance_m, "misalign": list(receptacle.misalign),
                 "seed": seed}
        if fault is not None:
            place["fault"] = json.loads(fault.to_json())
        stage(link, place)
        judge = observer_judge(link)
    else:
        judge = operator_judge(confirm)
    robot = open_robot(link)
    try:
        robot.configure()
        robot.activate()
        yield World(SensedArm(robot, wrist, gec, controller), judge)
    finally:
        robot.shutdown()
