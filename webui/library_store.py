"""Uploads to the flight library: checked with the library's readers, stored whole or not at all.

A good file is written to a hidden temp folder under DIR (`.upload-tmp`, skipped by the index),
summarised there by the same readers as `safeland report`, then renamed atomically to
`DIR/uploads/<UTC stamp>-<random>.<ext>` (the extension from the sniffed content, never a name or
path from the client) and entered in the index. A bad one is refused with the reader's one-line
message and removed; nothing half-written is ever listed. No UI imports: unit-testable.
"""

from __future__ import annotations

import contextlib
import os
import re
import time
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime

from safeland.analysis.library import FlightIndex, FlightSummary, flight_key, summarise
from safeland.core.errors import ConfigError

__all__ = [
    "TMP_DIR",
    "UPLOAD_DIR",
    "UploadResult",
    "UploadStore",
    "check_upload_host",
    "safe_display_name",
]

#: where accepted uploads go, under DIR; temp files live in a hidden folder beside
UPLOAD_DIR = "uploads"
TMP_DIR = ".upload-tmp"
#: the stored file's extension by sniffed kind (the client's name is never used)
_EXT = {
    "ulog": ".ulg",
    "dataflash": ".bin",
    "dataflash_text": ".log",
    "tlog": ".tlog",
    "mcap": ".mcap",
    "ros1": ".bag",
    "results": ".json",
}


def check_upload_host(host: str, token: str, *, behind_proxy: bool = False) -> None:
    """Refuse to accept uploads from beyond this machine without a token: a non-loopback host,
    or any host behind a reverse proxy (which brings the network to a loopback bind).

    Raises:
        ConfigError: such a host and no upload token.
    """
    from webui.app import is_loopback

    if not token and (behind_proxy or not is_loopback(host)):
        why = (
            "--behind-proxy: the page serves beyond this machine"
            if behind_proxy
            else f"--host {host}: not a loopback address"
        )
        raise ConfigError(
            f"{why}: set --upload-token TOKEN (or "
            "SAFELAND_UPLOAD_TOKEN) before accepting uploads from beyond this machine"
        )
    if token and len(token) < 12:
        raise ConfigError("--upload-token: use at least 12 characters")


_SAFE = re.compile(r"[^A-Za-z0-9._ -]+")


def safe_display_name(name: str) -> str:
    """The client's file name for messages only: its last component, odd characters replaced,
    at most 80 characters (never used as a path)."""
    base = re.split(r"[\\/]", name or "")[-1]
    base = _SAFE.sub("_", base).strip(" .") or "upload"
    return base[:80]


def _no_data(s: FlightSummary, display: str) -> str:
    """The refusal for a file its reader takes but that holds no timed record ("" otherwise):
    a header-only log is nothing to review. A log cut later keeps what came before the cut."""
    if s.format == "results" or (s.duration_s or 0.0) > 0.0:
        return ""
    why = s.message.removeprefix(f"{display}: ").split("; ")[0] or "no timed records"
    return f"{display}: no flight data to review ({why}); nothing was stored"


# -- the store ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class UploadResult:
    """What became of one upload: stored (`rel` under DIR) or refused (`message` says why)."""

    ok: bool
    message: str
    rel: str = ""
    summary: FlightSummary | None = None


class UploadStore:
    """Checks uploads with the library's readers and stores the good ones whole.

    Args:
        index: the library index (its folder is DIR).
        max_bytes: the upload size limit.
    """

    def __init__(self, index: FlightIndex, *, max_bytes: int) -> None:
        self.index = index
        self.max_bytes = max_bytes
        self.root = index.root
        self.tmp = self.root / TMP_DIR
        self.dest = self.root / UPLOAD_DIR

    def too_big(self, size: int, display: str) -> str:
        """The refusal for a file over the limit ("" when it fits)."""
        if size <= self.max_bytes:
            return ""
        return (
            f"{display}: {size / 1e6:.1f} MB is over this server's upload limit of "
            f"{self.max_bytes / 1e6:g} MB (--max-upload-mb); nothing was stored"
        )

    def clean_tmp(self, older_than_s: float = 0.0) -> int:
        """Remove temp files left by a crash (all of them at start). Returns how many."""
        n = 0
        if not self.tmp.is_dir():
            return 0
        now = time.time()
        for f in self.tmp.iterdir():
            with contextlib.suppress(OSError):
                if now - f.stat().st_mtime >= older_than_s:
                    f.unlink()
                    n += 1
        return n

    def accept(self, name: str, content: bytes) -> UploadResult:
        """Check one uploaded file and store it under a generated name, or refuse it."""
        display = safe_display_name(name)
        big = self.too_big(len(content), display)
        if big:
            return UploadResult(False, big)
        if not content:
            return UploadResult(False, f"{display}: empty file, nothing was stored")
        self.tmp.mkdir(parents=True, exist_ok=True)
        stamp = datetime.now(tz=UTC).strftime("%Y%m%dT%H%M%SZ")
        token = uuid.uuid4().hex[:10]
        tmp = self.tmp / f"{stamp}-{token}.part"
        try:
            with open(tmp, "xb") as f:
                f.write(content)
                f.flush()
                os.fsync(f.fileno())
            checked = summarise(tmp, name=display)
            if checked.status != "ok":
                return UploadResult(False, checked.message or f"{display}: refused")
            if checked.format not in _EXT:
                return UploadResult(False, f"{display}: {checked.format} cannot be uploaded")
            empty = _no_data(checked, display)
            if empty:
                return UploadResult(False, empty)
            self.dest.mkdir(parents=True, exist_ok=True)
            rel = f"{UPLOAD_DIR}/{stamp}-{token}{_EXT[checked.format]}"
            os.replace(tmp, self.root / rel)  # atomic: the listed file is always whole
        except OSError as err:
            return UploadResult(False, f"{display}: cannot store ({err.strerror or err})")
        finally:
            with contextlib.suppress(OSError):
                tmp.unlink()
        d = checked.to_json()
        note = f"uploaded as {display}"
        d.update(path=rel, name=rel, message=f"{note}; {d['message']}" if d["message"] else note)
        stored = FlightSummary.from_json(d)
        self.index.store(stored, flight_key(self.root / rel))
        return UploadResult(True, f"{display}: stored as {rel} ({stored.format})", rel, stored)
