"""Shared fixtures of the review tests: one short, seeded kinematic run recorded as a trace."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from review_helpers import record_run

from autoinsert.review.trace import TraceRecorder

@pytest.fixture(scope="session")
def short_trace(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, TraceRecorder]:
    path = tmp_path_factory.mktemp("trace") / "run.jsonl"
    recorder = record_run(path)
    return path, recorder


@pytest.fixture()
def trace_copy(short_trace: tuple[Path, TraceRecorder], tmp_path: Path) -> Path:
    """A copy of the short trace that a test may damage."""
    dst = tmp_path / "run.jsonl"
    shutil.copy(short_trace[0], dst)
    return dst
