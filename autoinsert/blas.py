"""Run small dense linear algebra on one BLAS thread.

The discrepancy workflow's and a trial's matrices are small (hundreds of
columns at most); multi-threaded OpenBLAS spends more time spinning its
threads than computing, badly so on a loaded machine (measured 10-25x slower
on the 2-core test machine). One thread also makes a trial's floating point
the same wherever it runs: a Dask worker starts with one BLAS thread, a local
process with one per core, and a split sum rounds differently (a pybullet
trial's peak force then differs in its eighth digit, and the chaotic contact
can take another course). This is a
minimal, fail-safe version of what ``threadpoolctl`` does for OpenBLAS: find
the loaded OpenBLAS libraries, set one thread, restore the previous count.
Anything unexpected makes it a no-op.
"""

from __future__ import annotations

import contextlib
import ctypes
from typing import Iterator

_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads64_",
            "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads", "openblas_get_num_threads64_",
            "openblas_get_num_threads")
_by_path: dict[str, tuple[object, object] | None] = {}  # each OpenBLAS seen: its (setter, getter), or None


def _find() -> list[tuple[object, object]]:
    """The thread setters and getters of every OpenBLAS loaded now: numpy's and scipy's (imported here, so that a
    scipy imported later inside the block is not left on its threads), looked for again on each call."""
    try:
        import numpy  # noqa: F401  (make sure numpy's BLAS is loaded)
        import scipy.linalg  # noqa: F401  (and scipy's, which has its own)

        with open("/proc/self/maps") as fh:
            paths = {part for part in (line.split()[-1] for line in fh)
                     if "openblas" in part.lower() and ".so" in part}
        for p in sorted(paths - set(_by_path)):
            lib = ctypes.CDLL(p)
            setter = next((getattr(lib, n) for n in _SETTERS if hasattr(lib, n)), None)
            getter = next((getattr(lib, n) for n in _GETTERS if hasattr(lib, n)), None)
            if getter is not None:
                getter.restype = ctypes.c_int
            _by_path[p] = (setter, getter) if setter is not None and getter is not None else None
        return [sg for p in sorted(paths) if (sg := _by_path.get(p)) is not None]
    except Exception:  # not Linux, no OpenBLAS, unexpected symbols: leave BLAS alone
        return []


__all__ = ["one_blas_thread"]


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Inside: every loaded OpenBLAS on one thread; after: as before (a no-op where there is none)."""
    libs = _find()
    old = []
    try:
        for setter, getter in libs:
            old.append(int(getter()))  # type: ignore[operator]
            setter(ctypes.c_int(1))  # type: ignore[operator]
    except Exception:
        old = []
    try:
        yield
    finally:
        for (setter, _), n in zip(libs, old):
            try:
                setter(ctypes.c_int(n))  # type: ignore[operator]
            except Exception:
                pass
