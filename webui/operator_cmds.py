"""Operator commands the page sends (re-exported from `safeland.core.operator`)."""

from __future__ import annotations

from safeland.core.operator import Abort, ClearOverride, OperatorCommand, Pause, Resume, SelectSpot

__all__ = ["Abort", "ClearOverride", "OperatorCommand", "Pause", "Resume", "SelectSpot"]
