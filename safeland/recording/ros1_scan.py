"""A forgiving ROS 1 bag (v2.0) record scanner, for bags whose index is gone (cut, crashed).

rosbags reads a bag through its index at the end of the file, so a bag cut anywhere is refused.
This scanner walks the records from the start instead (format: `#ROSBAG V2.0\\n`, then records of
`header_len u32 | header (len u32 + "name=value" fields) | data_len u32 | data`; op 0x05 chunks
hold connection (0x07) and message (0x02) records, uncompressed, bz2 or lz4) and yields every
message before the damage. Connections carry their message definitions, so messages decode with
the bag's own types. A chunk is decompressed only up to the size its header states, and a bag
with a chunk stating more than the limit (256 MiB, `SAFELAND_MAX_CHUNK_MIB`) is refused.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safeland.core.errors import RecordingError
from safeland.recording.mcap_scan import MAX_CHUNK_ENV, _mib
from safeland.recording.mcap_scan import max_chunk_bytes as _max_chunk

__all__ = ["MAGIC", "Ros1Connection", "Ros1Scanner", "cap_rosbags_chunks"]

MAGIC = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_BAG, _OP_CHUNK, _OP_CONN = 0x02, 0x03, 0x05, 0x07
_U32 = struct.Struct("<I")


@dataclass(frozen=True, slots=True)
class Ros1Connection:
    """A connection record: topic, type and its full message definition."""

    id: int
    topic: str
    msgtype: str
    msgdef: str


class _DamagedError(Exception):
    """A record runs past the end of its buffer or is malformed."""


def _fields(buf: bytes | memoryview) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos, n = 0, len(buf)
    while pos + 4 <= n:
        (flen,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + flen > n:
            raise _DamagedError
        field = bytes(buf[pos : pos + flen])
        pos += flen
        name, sep, value = field.partition(b"=")
        if not sep:
            raise _DamagedError
        out[name.decode("ascii", "replace")] = value
    return out


def _records(
    buf: bytes | memoryview, pos: int, *, partial: bool = False
) -> Iterator[tuple[dict[str, bytes], memoryview, int]]:
    """(header fields, data, record start) until the buffer ends or a record is damaged.

    With `partial`, a last record whose data is cut is yielded with the data it has, then
    `_DamagedError` is raised (so an uncompressed chunk cut in half still gives its messages).
    """
    view = memoryview(buf)
    n = len(view)
    while pos + 4 <= n:
        start = pos
        (hlen,) = _U32.unpack_from(view, pos)
        pos += 4
        if pos + hlen + 4 > n:
            raise _DamagedError
        header = _fields(view[pos : pos + hlen])
        pos += hlen
        (dlen,) = _U32.unpack_from(view, pos)
        pos += 4
        if pos + dlen > n:
            if partial:
                yield header, view[pos:n], start
            raise _DamagedError
        yield header, view[pos : pos + dlen], start
        pos += dlen
    if pos != n:
        raise _DamagedError


class Ros1Scanner:
    """Sequential scan of a ROS 1 bag; `scan()` yields `(conn id, stamp_ns, raw data)`.

    `connections` fills in as met; `truncated` / `problems` say where the scan stopped.
    """

    def __init__(self, path: Path, *, max_chunk_bytes: int | None = None) -> None:
        self.path = path
        #: a chunk stating more than this uncompressed refuses the bag (see mcap_scan)
        self.max_chunk_bytes = _max_chunk() if max_chunk_bytes is None else int(max_chunk_bytes)
        self.connections: dict[int, Ros1Connection] = {}
        self.truncated = False
        self.problems: list[str] = []
        self.messages = 0

    def scan(self) -> Iterator[tuple[int, int, memoryview]]:
        data = self.path.read_bytes()
        if not data.startswith(MAGIC):
            raise ValueError("not a ROS 1 bag v2.0")
        self.truncated = False
        self.problems = []
        self.messages = 0
        at = len(MAGIC)
        try:
            for header, body, at in _records(data, len(MAGIC), partial=True):
                op = header.get("op", b"\x00")[:1]
                if op == bytes([_OP_CHUNK]):
                    yield from self._chunk(header, body, at)
                else:
                    yield from self._record(op, header, body)
        except _DamagedError:
            self.truncated = True
            self.problems.append(
                f"{self.path.name}: bag damaged or cut after byte {at}; "
                f"{self.messages} messages read before it"
            )

    def _record(
        self, op: bytes, header: dict[str, bytes], body: memoryview
    ) -> Iterator[tuple[int, int, memoryview]]:
        try:
            if op == bytes([_OP_CONN]):
                cid = _U32.unpack(header["conn"])[0]
                topic = header.get("topic", b"").decode("utf-8", "replace")
                conn = _fields(body)
                self.connections.setdefault(
                    cid,
                    Ros1Connection(
                        cid,
                        topic or conn.get("topic", b"").decode("utf-8", "replace"),
                        conn.get("type", b"").decode("utf-8", "replace"),
                        conn.get("message_definition", b"").decode("utf-8", "replace"),
                    ),
                )
            elif op == bytes([_OP_MSG]):
                cid = _U32.unpack(header["conn"])[0]
                sec, nsec = struct.unpack("<II", header["time"])
                self.messages += 1
                yield cid, sec * 1_000_000_000 + nsec, body
        except (KeyError, struct.error) as err:  # a record without its conn / time fields
            raise _DamagedError from err

    def _chunk(
        self, header: dict[str, bytes], body: memoryview, at: int
    ) -> Iterator[tuple[int, int, memoryview]]:
        comp = header.get("compression", b"none").decode("ascii", "replace")
        stated = header.get("size", b"")
        size = _U32.unpack(stated)[0] if len(stated) == 4 else None
        if size is not None and size > self.max_chunk_bytes:
            raise RecordingError(
                f"{self.path}: chunk at byte {at} states {_mib(size)} uncompressed, over the "
                f"{_mib(self.max_chunk_bytes)} limit (raise it with {MAX_CHUNK_ENV})"
            )
        limit = self.max_chunk_bytes if size is None else size
        try:
            if comp == "none":
                raw: bytes | memoryview = body
            elif comp == "bz2":
                raw = bz2.BZ2Decompressor().decompress(bytes(body), max_length=limit + 1)
            elif comp == "lz4":
                import lz4.frame

                raw = lz4.frame.LZ4FrameDecompressor().decompress(bytes(body), max_length=limit + 1)
            else:
                self.problems.append(f"{self.path.name}: chunk at byte {at}: compression {comp!r}")
                return
        except (OSError, ValueError, RuntimeError, EOFError) as err:
            self.problems.append(f"{self.path.name}: chunk at byte {at} skipped ({err})")
            return
        if len(raw) > limit:
            self.problems.append(
                f"{self.path.name}: chunk at byte {at} skipped (decompresses past its stated size)"
            )
            return
        try:
            for h, b, _ in _records(raw, 0):
                yield from self._record(h.get("op", b"\x00")[:1], h, b)
        except _DamagedError:
            self.problems.append(f"{self.path.name}: chunk at byte {at} ends inside a record")


def _bounded(compression: str, size: int) -> Callable[[bytes], bytes]:
    """A chunk decompressor that never produces more than `size + 1` bytes."""

    def run(data: bytes) -> bytes:
        if compression == "bz2":
            out = bz2.BZ2Decompressor().decompress(data, max_length=size + 1)
        elif compression == "lz4":
            import lz4.frame

            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
        else:
            out = data
        if len(out) > size:
            raise ValueError(f"{compression} chunk decompresses past its stated {size} bytes")
        return out

    return run


def cap_rosbags_chunks(path: Path, readers: Iterable[Any], *, max_chunk_bytes: int) -> None:
    """Bound the chunk decompression of opened rosbags ROS 1 readers (which has no limit).

    Each chunk's header states its uncompressed size: a bag with a chunk over `max_chunk_bytes`
    is refused, and every chunk's decompressor is replaced by one that stops at its stated size.

    Raises:
        RecordingError: a chunk states more than the limit, or its header is unreadable.
    """
    with open(path, "rb") as f:
        for reader in readers:
            chunks = getattr(reader, "chunks", None)
            if not isinstance(chunks, dict):
                continue
            for pos, chunk in list(chunks.items()):
                f.seek(pos)
                head = f.read(4)
                hlen = _U32.unpack(head)[0] if len(head) == 4 else 0
                try:
                    fields = _fields(f.read(min(hlen, 1 << 16)))
                except _DamagedError:
                    fields = {}
                stated = fields.get("size", b"")
                comp = fields.get("compression", b"none").decode("ascii", "replace")
                if len(stated) != 4:
                    raise RecordingError(f"{path}: chunk at byte {pos}: header without a size")
                size = _U32.unpack(stated)[0]
                if size > max_chunk_bytes:
                    raise RecordingError(
                        f"{path}: chunk at byte {pos} states {_mib(size)} uncompressed, over "
                        f"the {_mib(max_chunk_bytes)} limit (raise it with {MAX_CHUNK_ENV})"
                    )
                chunks[pos] = chunk._replace(decompressor=_bounded(comp, size))
