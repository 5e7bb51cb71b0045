"""What a file is, from its first bytes (never from its extension alone).

`sniff(path)` names one of: MCAP, rosbag2 folder (or its sqlite3 database), ROS 1 bag, PX4 ULog,
ArduPilot DataFlash (binary or text), MAVLink telemetry log (tlog), campaign RESULTS.json, or
unknown. The readers and every "not a recording" message are chosen from it.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "FLIGHT_KINDS",
    "LOG_KINDS",
    "READABLE_FORMATS",
    "Sniffed",
    "not_a_recording_message",
    "sniff",
]

#: kinds that `open_flight` reads (camera + pose recordings)
FLIGHT_KINDS = frozenset({"mcap", "rosbag2", "sqlite3", "ros1"})
#: autopilot / ground-station telemetry logs (no camera)
LOG_KINDS = frozenset({"ulog", "dataflash", "dataflash_text", "tlog"})

#: every format the tool reads, for messages
READABLE_FORMATS = (
    "MCAP (.mcap)",
    "rosbag2 folders (MCAP or sqlite3 storage)",
    "ROS 1 bags (.bag)",
    "PX4 ULog (.ulg)",
    "ArduPilot DataFlash (.bin, .log)",
    "MAVLink telemetry logs (.tlog)",
    "campaign RESULTS.json",
)

_NAMES = {
    "mcap": "an MCAP recording",
    "rosbag2": "a rosbag2 folder",
    "sqlite3": "a rosbag2 sqlite3 database",
    "ros1": "a ROS 1 bag",
    "ulog": "a PX4 ULog",
    "dataflash": "an ArduPilot DataFlash log",
    "dataflash_text": "an ArduPilot DataFlash text log",
    "tlog": "a MAVLink tlog",
    "results": "a campaign RESULTS.json",
    "empty": "an empty file",
    "missing": "missing",
    "unknown": "of no format this tool reads",
}

_ULOG_MAGIC = b"ULog\x01\x12\x35"
#: plausible UNIX times for a tlog record, microseconds (2000-01-01 .. 2100-01-01)
_TLOG_US = (946_684_800_000_000, 4_102_444_800_000_000)
_HEAD_BYTES = 4096


@dataclass(frozen=True, slots=True)
class Sniffed:
    """What a path holds.

    Attributes:
        kind: mcap | rosbag2 | sqlite3 | ros1 | ulog | dataflash | dataflash_text | tlog |
            results | empty | missing | unknown.
        detail: a few words on what was seen (the first bytes of an unknown file).
    """

    kind: str
    detail: str = ""

    @property
    def name(self) -> str:
        """The kind in words ("a PX4 ULog")."""
        return _NAMES.get(self.kind, self.kind)

    @property
    def is_log(self) -> bool:
        """An autopilot or ground-station telemetry log."""
        return self.kind in LOG_KINDS


def _mavlink_frame_len(buf: bytes, i: int) -> int | None:
    """Length of the MAVLink frame starting at `buf[i]`, or None when it is not one."""
    if i >= len(buf):
        return None
    if buf[i] == 0xFE and i + 1 < len(buf):
        return 6 + buf[i + 1] + 2
    if buf[i] == 0xFD and i + 2 < len(buf):
        signed = 13 if buf[i + 2] & 0x01 else 0
        return 10 + buf[i + 1] + 2 + signed
    return None


def _looks_like_tlog(buf: bytes) -> bool:
    """8-byte big-endian UNIX microseconds before each MAVLink frame, two records in a row."""
    i, records, last_us = 0, 0, None
    while i + 9 <= len(buf) and records < 3:
        (us,) = struct.unpack_from(">Q", buf, i)
        if not (_TLOG_US[0] <= us <= _TLOG_US[1]):
            return False
        if last_us is not None and abs(us - last_us) > 3_600_000_000:
            return False
        n = _mavlink_frame_len(buf, i + 8)
        if n is None:
            return False
        records += 1
        last_us = us
        i += 8 + n
    # a single-record file is a tlog too when that record fills it exactly
    return records >= 2 or (records == 1 and i == len(buf))


def _looks_like_results(head: bytes) -> bool:
    text = head.lstrip()
    if not text.startswith(b"{"):
        return False
    s = text[:_HEAD_BYTES].decode("utf-8", "replace")
    if '"trials"' in s or '"aggregate"' in s:
        return True
    try:
        data = json.loads(s)
    except ValueError:
        return False
    return isinstance(data, dict) and ("trials" in data or "aggregate" in data)


def sniff(path: str | Path) -> Sniffed:
    """Name what `path` is from its content (a folder: rosbag2 when it holds bag files)."""
    p = Path(path)
    if not p.exists():
        return Sniffed("missing")
    if p.is_dir():
        if (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3")):
            return Sniffed("rosbag2")
        return Sniffed("unknown", "a folder without metadata.yaml, .mcap or .db3 files")
    try:
        with open(p, "rb") as f:
            head = f.read(_HEAD_BYTES)
    except OSError as err:
        return Sniffed("unknown", f"unreadable ({err.strerror or err})")
    if not head:
        return Sniffed("empty")
    if head.startswith(b"\x89MCAP"):
        return Sniffed("mcap")
    if head.startswith(b"#ROSBAG V2.0"):
        return Sniffed("ros1")
    if head.startswith(b"SQLite format 3"):
        return Sniffed("sqlite3")
    if head.startswith(_ULOG_MAGIC):
        return Sniffed("ulog")
    if head.startswith(b"\xa3\x95\x80"):  # a FMT record first
        return Sniffed("dataflash")
    if head.startswith(b"FMT,") or head.startswith(b"FMT, "):
        return Sniffed("dataflash_text")
    if _looks_like_tlog(head):
        return Sniffed("tlog")
    if _looks_like_results(head):
        return Sniffed("results")
    return Sniffed("unknown", "first bytes " + head[:8].hex(" "))


def not_a_recording_message(path: str | Path, seen: Sniffed | None = None) -> str:
    """One line for a file `open_flight` refuses: what it is and what to do with it."""
    p = Path(path)
    s = seen or sniff(p)
    formats = "reads " + ", ".join(READABLE_FORMATS)
    if s.is_log:
        return (
            f"{p} is {s.name} (telemetry only, no camera): review it with "
            f"`safeland report {p}` / `safeland replay {p}`; this command needs a camera "
            f"recording (the tool {formats})"
        )
    if s.kind == "results":
        return f"{p} is {s.name}: review it with `safeland report {p}`"
    if s.kind == "empty":
        return f"{p}: empty file, not a recording (the tool {formats})"
    detail = f" ({s.detail})" if s.detail else ""
    return f"{p}: not a recording{detail}; the tool {formats}"
