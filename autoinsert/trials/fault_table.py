"""The fault table of a fault-injected campaign: per fault kind, how often it was detected, how fast, and whether
any run ended unsafely (the records are :func:`autoinsert.faults.judge_fault`'s, one per trial in the store)."""

from __future__ import annotations

import json
from collections import Counter
from typing import Any, Iterable

import numpy as np

__all__ = ["fault_table", "FAULT_COLUMNS"]

#: The table's figures per kind, in the order the report and the CLI show them.
FAULT_COLUMNS = ("trials", "injected", "detected", "detected_fraction", "latency_ticks_p50", "latency_ticks_p99",
                 "latency_ticks_max", "peak_force_after_n", "unsafe", "endings", "detected_by")


def _percentile(values: list[int], q: float) -> float | None:
    return None if not values else float(np.percentile(np.asarray(values, dtype=float), q))


def fault_table(records: Iterable[str | dict[str, Any] | None]) -> dict[str, dict[str, Any]]:
    """Per fault kind (sorted): the :data:`FAULT_COLUMNS` of the records (JSON text or dicts; None skipped).

    ``detected_fraction`` is of the trials the fault was injected in (a trial that ended before its fault's
    tick did not have it); ``peak_force_after_n`` the largest true force after an injection;
    ``unsafe`` the count of trials with any unsafe outcome; ``endings`` and ``detected_by`` count them.
    """
    by_kind: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        if r is None:
            continue
        d = json.loads(r) if isinstance(r, str) else r
        by_kind.setdefault(str(d["kind"]), []).append(d)
    out: dict[str, dict[str, Any]] = {}
    for kind in sorted(by_kind):
        rs = by_kind[kind]
        injected = [d for d in rs if d.get("injected_tick") is not None]
        detected = [d for d in injected if d.get("detected_tick") is not None]
        lat = [int(d["latency_ticks"]) for d in detected]
        out[kind] = {
            "trials": len(rs),
            "injected": len(injected),
            "detected": len(detected),
            "detected_fraction": len(detected) / len(injected) if injected else None,
            "latency_ticks_p50": _percentile(lat, 50),
            "latency_ticks_p99": _percentile(lat, 99),
            "latency_ticks_max": max(lat, default=None),
            "peak_force_after_n": max((float(d.get("peak_force_after_n", 0.0)) for d in injected), default=0.0),
            "unsafe": sum(1 for d in rs if d.get("unsafe")),
            "endings": dict(Counter(str(d.get("ending")) for d in rs)),
            "detected_by": dict(Counter(str(d.get("detected_by", "")).split(" ")[0] for d in detected)),
        }
    return out
