"""Post-flight analysis: response latency, false positives / negatives, reports, Rerun export.

Core modules take decoded streams and return figures (`metrics`, `campaign`); `load` reads a
recording through `safeland.recording`;
`flight_report` / `campaign` render self-contained HTML (inline
SVG plots, PNG map snapshots as data URIs); `rerun_export` imports rerun on use only.
"""

from __future__ import annotations

from safeland.analysis.metrics import (
    FalseNegative,
    FalsePositive,
    FlightMetrics,
    Intrusion,
    flight_metrics,
)
from safeland.analysis.streams import (
    EventSample,
    FlightStreams,
    FrameSample,
    GridSample,
    StateSample,
)

__all__ = [
    "EventSample",
    "FalseNegative",
    "FalsePositive",
    "FlightMetrics",
    "FlightStreams",
    "FrameSample",
    "GridSample",
    "Intrusion",
    "StateSample",
    "flight_metrics",
]
