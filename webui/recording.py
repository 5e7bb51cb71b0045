"""The recorder the demo writes to (`safeland.recording.recorder.Recorder`), one file a landing."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["recorder_factory"]


def recorder_factory(path: str | Path) -> Callable[[int], Any]:
    """Landing 0 records to `path`, landing n to `<stem>-<n>.mcap` beside it.

    Raises:
        RecordingError: the recordings module is not installed (when a landing starts).
    """
    base = Path(path)

    def make(landing: int) -> Any:
        from safeland.recording.recorder import Recorder

        out = base if landing == 0 else base.with_name(f"{base.stem}-{landing}{base.suffix}")
        return Recorder(out)

    return make
