"""Fixtures of the MAVLink tests (loopback only; every process and thread stopped)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from .support import Procs


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Procs]:
    """Start subprocesses with `procs.start(args, name)`; all stopped after the test."""
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.stop_all()
