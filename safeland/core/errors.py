"""One error tree for the whole package; the CLI turns any `SafelandError` into one line, exit 2."""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "InvalidInputError",
    "LinkError",
    "RecordingError",
    "SafelandError",
    "SafelandWarning",
    "SegmentationError",
    "one_line",
]


class SafelandError(Exception):
    """Base of every error the package raises on bad input or configuration."""


class ConfigError(SafelandError):
    """An unknown configuration key or a bad value; the message names the key."""


class InvalidInputError(SafelandError):
    """A frame, pose, AGL, camera or array that the pipeline cannot use."""


class RecordingError(SafelandError):
    """A recording that cannot be read or written."""


class LinkError(SafelandError):
    """A MAVLink link that cannot be opened or that the vehicle never answers on."""


class SegmentationError(SafelandError):
    """A segmentation model that cannot be loaded or run."""


class SafelandWarning(UserWarning):
    """Warnings of our own (recovered messages, skipped channels); errors in the test suite."""


def one_line(err: BaseException, limit: int = 300) -> str:
    """A third-party exception's text as one line (whitespace runs collapsed), at most `limit`
    characters: what a `SafelandError` built from it may quote."""
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= limit else text[: limit - 1] + "…"
