"""The emulator's observer role, from the client side: judge a run by its truth, stage the rig.

Only ``tcp://`` links (the register-level emulator) have an observer role; it
is a second connection beside the controller's and never feeds the controller.
The real rack has none: there a person judges, stages and sights.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from ...fixture import SeatCheck
from .tcp import ROLE_OBSERVER, TcpLink, parse_tcp_url

__all__ = ["observer_judge", "stage"]


def _link(url: str) -> TcpLink:
    host, port = parse_tcp_url(url.split("?")[0])
    return TcpLink(host, port, role=ROLE_OBSERVER)


def stage(url: str, command: dict[str, Any]) -> dict[str, Any]:
    """Send one staging command (``place``, ``hang``, ``grip``, ``sight``: :mod:`.tcp`) to the emulator at ``url``."""
    with _link(url) as link:
        return link.stage(command)


def observer_judge(url: str) -> Callable[[], SeatCheck]:
    """A runner ``judge`` that asks the emulator at ``url`` whether the plate is truly seated."""

    def judge() -> SeatCheck:
        with _link(url) as link:
            sc = link.truth()["seat_check"]
        if sc is None:
            return SeatCheck(False, math.inf, math.inf, 0.0, "the emulator has no receptacle or no plate")
        return SeatCheck(**sc)

    return judge
