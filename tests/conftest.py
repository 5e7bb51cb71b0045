"""Shared fixtures: where the project's shared data lives, CI strictness."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: CI and every checkout have the shared folder beside the repository
SHARED = Path(os.environ.get("SAFELAND_SHARED", REPO.parent / "shared"))
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def need(condition: bool, reason: str) -> None:
    """Skip locally when a prerequisite is missing; fail under CI, where it must be there."""
    if condition:
        return
    if IN_CI:
        pytest.fail(f"required in CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """`../shared` beside the repository (data, message definitions)."""
    need(SHARED.is_dir(), f"shared folder not found at {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def aerial_dir(shared_dir: Path) -> Path:
    """Real labelled aerial images."""
    d = shared_dir / "data" / "aerial"
    need(d.is_dir(), f"aerial data not found at {d}")
    return d


@pytest.fixture(scope="session")
def recordings_dir(shared_dir: Path) -> Path:
    """Third-party recordings for robustness tests."""
    d = shared_dir / "data" / "recordings"
    need(d.is_dir(), f"recordings not found at {d}")
    return d
