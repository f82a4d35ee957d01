"""Hypothesis profiles of the fuzz tests.

- ``ci`` (the default, what ``make test`` runs): few examples per test, seeded (``derandomize``), no example
  database, no per-example deadline (each case has its own time bound, :func:`fuzzlib.bounded`);
- ``long``: 10,000 examples per test, still seeded; ``benchmarks/fuzz.py`` runs the same properties and counts
  failures per input kind.

Choose with ``AUTOINSERT_FUZZ_PROFILE=long``.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_COMMON = dict(deadline=None, derandomize=True, database=None, print_blob=False,
               suppress_health_check=(HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much,
                                      HealthCheck.large_base_example))

settings.register_profile("ci", max_examples=30, **_COMMON)
settings.register_profile("long", max_examples=10_000, **_COMMON)
settings.load_profile(os.environ.get("AUTOINSERT_FUZZ_PROFILE", "ci"))
