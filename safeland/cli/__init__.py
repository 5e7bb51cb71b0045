"""The `safeland` command line (the composition root)."""

from __future__ import annotations

from safeland.cli.main import main as main

__all__ = ["main"]
