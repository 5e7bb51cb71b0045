"""The recorder the demo writes to (`safeland.io.recorder`), adapted to what the session calls."""

from __future__ import annotations

from typing import Any

from safeland.config import SafelandConfig
from safeland.errors import RecordingError

__all__ = ["open_recorder"]


def open_recorder(path: str, config: SafelandConfig) -> Any:
    """Open an MCAP recorder at `path`.

    Raises:
        RecordingError: the recordings module is not installed or the file cannot be written.
    """
    try:
        from safeland.io.recorder import Recorder
    except ImportError as err:
        raise RecordingError(
            "--record: the recorder (safeland.io.recorder) is not available"
        ) from err
    return Recorder(path, config=config)
