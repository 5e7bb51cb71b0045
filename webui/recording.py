"""The recorder the demo writes to (`safeland.io.recorder.Recorder`), one file per landing."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from safeland.errors import RecordingError

__all__ = ["recorder_factory"]


def recorder_factory(path: str | Path) -> Callable[[int], Any]:
    """Landing 0 records to `path`, landing n to `<stem>-<n>.mcap` beside it.

    Raises:
        RecordingError: the recordings module is not installed (when a landing starts).
    """
    base = Path(path)

    def make(landing: int) -> Any:
        try:
            from safeland.io.recorder import Recorder
        except ImportError as err:
            raise RecordingError("--record: safeland.io.recorder is not available") from err
        out = base if landing == 0 else base.with_name(f"{base.stem}-{landing}{base.suffix}")
        return Recorder(out)

    return make
