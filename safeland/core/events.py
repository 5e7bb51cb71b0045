"""Safety events defined once: the intervention kinds (DESIGN step 7).

The tree raises these kinds; the page, `safeland process`, `safeland report`, the campaign and the
Rerun export read them from here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "ABORT",
    "COUNTED_KINDS",
    "INTERVENTIONS",
    "INTERVENTION_KINDS",
    "PAUSE",
    "REROUTE",
    "InterventionKind",
    "is_intervention",
    "is_operator",
]

PAUSE = "pause"
ABORT = "abort"
REROUTE = "reroute"


@dataclass(frozen=True, slots=True)
class InterventionKind:
    """One kind of safety intervention the landing tree raises.

    Attributes:
        name: the event kind (`Event.kind`).
        meaning: what the tree does when it raises it.
        counted: counts as an intervention of its own (a response to an intrusion). False for a
            kind that only ever follows one that is counted (so one response is counted once).
    """

    name: str
    meaning: str
    counted: bool


#: the safety interventions, in the order DESIGN step 7 names them
INTERVENTIONS: tuple[InterventionKind, ...] = (
    InterventionKind(
        PAUSE,
        "below the minimum-radius altitude a dynamic obstacle is in the zone: hold the descent "
        "until it clears (then resume), for at most behavior.pause_s (then abort)",
        counted=True,
    ),
    InterventionKind(
        ABORT,
        "the spot is no longer valid (unsafe ground observed, or a dynamic obstacle in the zone "
        "above the minimum-radius altitude, or a pause that timed out): climb to the search "
        "altitude and give the spot up",
        counted=True,
    ),
    InterventionKind(
        REROUTE,
        "after an abort's climb: the new selection (view, else history; none found: a new search "
        "spiral). Part of the abort's response, never counted on its own",
        counted=False,
    ),
)

#: every event kind that is a safety intervention (the page's and `process`'s intervention lists)
INTERVENTION_KINDS: tuple[str, ...] = tuple(k.name for k in INTERVENTIONS)
#: the kinds that count as an intervention and answer an intrusion (latency is timed to the first)
COUNTED_KINDS: tuple[str, ...] = tuple(k.name for k in INTERVENTIONS if k.counted)


def is_operator(data: Mapping[str, Any]) -> bool:
    """True for an event an operator raised (its `source` is "operator")."""
    return data.get("source") == "operator"


def is_intervention(kind: str, data: Mapping[str, Any]) -> bool:
    """A counted safety intervention raised by the pipeline (an operator's pause or abort is an
    operator action, not a response of the pipeline)."""
    return kind in COUNTED_KINDS and not is_operator(data)
