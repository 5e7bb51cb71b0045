"""Recorded flights: the MCAP recorder and the .mcap / rosbag2 / ROS 1 readers.

Submodules are imported on use (`from safeland.recording.reader import open_flight`);
the names below are re-exported lazily so importing one edge never loads the others.
"""

from __future__ import annotations

from typing import Any

__all__ = ["Flight", "Recorder", "open_flight"]

_LAZY = {
    "Flight": "safeland.recording.reader",
    "open_flight": "safeland.recording.reader",
    "Recorder": "safeland.recording.recorder",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'safeland.recording' has no attribute {name!r}")
