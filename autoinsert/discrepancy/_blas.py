"""Run small dense linear algebra on one BLAS thread.

The workflow's matrices are small (hundreds of columns); multi-threaded
OpenBLAS spends more time spinning its threads than computing, badly so on a
loaded machine (measured 10-25x slower on the 2-core test machine). This is a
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
_libs: list[tuple[object, object]] | None = None


def _find() -> list[tuple[object, object]]:
    global _libs
    if _libs is not None:
        return _libs
    found = []
    try:
        import numpy  # noqa: F401  (make sure numpy's BLAS is loaded)

        paths = set()
        with open("/proc/self/maps") as fh:
            for line in fh:
                part = line.split()[-1]
                if "openblas" in part.lower() and ".so" in part:
                    paths.add(part)
        for p in sorted(paths):
            lib = ctypes.CDLL(p)
            setter = next((getattr(lib, n) for n in _SETTERS if hasattr(lib, n)), None)
            getter = next((getattr(lib, n) for n in _GETTERS if hasattr(lib, n)), None)
            if setter is not None and getter is not None:
                getter.restype = ctypes.c_int
                found.append((setter, getter))
    except Exception:  # not Linux, no OpenBLAS, unexpected symbols: leave BLAS alone
        found = []
    _libs = found
    return found


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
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
