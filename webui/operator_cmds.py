"""Operator commands the page sends: `safeland.operator`'s when present, else local stand-ins."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

try:  # the simulator issue ships these; until then, records of the same shape
    from safeland.operator import Abort, ClearOverride, Pause, Resume, SelectSpot
except ImportError:  # pragma: no cover - removed once safeland.operator exists

    @dataclass(frozen=True, slots=True)
    class Abort:  # type: ignore[no-redef]
        """Climb away from the current spot."""

        client_id: int
        stamp_ns: int

    @dataclass(frozen=True, slots=True)
    class Pause:  # type: ignore[no-redef]
        """Hold position."""

        client_id: int
        stamp_ns: int

    @dataclass(frozen=True, slots=True)
    class Resume:  # type: ignore[no-redef]
        """Continue after a pause."""

        client_id: int
        stamp_ns: int

    @dataclass(frozen=True, slots=True)
    class SelectSpot:  # type: ignore[no-redef]
        """Land at this world point (validated like any spot)."""

        x_m: float
        y_m: float
        client_id: int
        stamp_ns: int

    @dataclass(frozen=True, slots=True)
    class ClearOverride:  # type: ignore[no-redef]
        """Drop an operator-selected spot."""

        client_id: int
        stamp_ns: int


OperatorCommand = Union[Abort, Pause, Resume, SelectSpot, ClearOverride]

__all__ = ["Abort", "ClearOverride", "OperatorCommand", "Pause", "Resume", "SelectSpot"]
