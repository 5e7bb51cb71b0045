"""Operator commands: what a ground-station operator asks of the landing tree.

They enter through one queue (`LandingTree.submit`); the tree answers each with an `Event` of kind
"operator" in the next Decision, accepted or refused with a reason. The UI only enqueues.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

__all__ = ["Abort", "ClearOverride", "OperatorCommand", "Pause", "Resume", "SelectSpot"]


@dataclass(frozen=True, slots=True)
class Abort:
    """Abandon the current spot: climb to the search altitude and hold (OPERATOR_HOLD)."""

    client_id: str | int = ""
    stamp_ns: int = 0


@dataclass(frozen=True, slots=True)
class Pause:
    """Hold position where the vehicle is until Resume (OPERATOR_HOLD)."""

    client_id: str | int = ""
    stamp_ns: int = 0


@dataclass(frozen=True, slots=True)
class Resume:
    """Continue after a Pause; after an Abort, search for a new spot."""

    client_id: str | int = ""
    stamp_ns: int = 0


@dataclass(frozen=True, slots=True)
class SelectSpot:
    """Land at this world point (ENU metres); validated like any spot, refused with a reason."""

    x_m: float
    y_m: float
    client_id: str | int = ""
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x_m) and math.isfinite(self.y_m)):
            raise ValueError("SelectSpot: position must be finite")


@dataclass(frozen=True, slots=True)
class ClearOverride:
    """Drop an operator-selected spot; the tree chooses again."""

    client_id: str | int = ""
    stamp_ns: int = 0


OperatorCommand = Union[Abort, Pause, Resume, SelectSpot, ClearOverride]
