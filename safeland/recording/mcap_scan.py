"""A forgiving MCAP record scanner: reads what a crash, a cut or a bad chunk left readable.

The `mcap` library's readers stop at the first problem. This scanner walks the records itself
(MCAP spec: magic, then `opcode u8 | length u64 | content`), so:

- a file cut anywhere (no summary, a record cut in half) yields every message before the cut; a
  zstd or uncompressed chunk cut in half still yields the messages it holds before the cut;
- a chunk whose CRC does not match is skipped, the rest is read;
- damaged record framing (a bad length or opcode) in a file whose summary survived is skipped by
  resuming at the next chunk the summary's chunk index lists;
- schemas and channels are taken from wherever they appear (chunks, data section, summary);
- a chunk is decompressed only up to its stated size (one producing more is skipped), and a
  file with a chunk stating more than the limit (256 MiB, `SAFELAND_MAX_CHUNK_MIB`) is refused
  before anything is decompressed, so a small file claiming a huge chunk costs neither time
  nor memory.

Problems are collected in `ScanReport.problems` (one line each); the caller decides to warn.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from safeland.core.errors import RecordingError

__all__ = [
    "DEFAULT_MAX_CHUNK_BYTES",
    "MAGIC",
    "McapChannel",
    "McapSchema",
    "McapScanner",
    "ScanReport",
    "max_chunk_bytes",
]

MAGIC = b"\x89MCAP0\r\n"

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_CHUNK_INDEX = 0x08
_OP_DATA_END = 0x0F
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK_HDR = struct.Struct("<QQQI")


@dataclass(frozen=True, slots=True)
class McapSchema:
    """A schema record: `name` is the message type, `encoding` e.g. "ros2msg"."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True, slots=True)
class McapChannel:
    """A channel record."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass
class ScanReport:
    """What one scan met.

    Attributes:
        messages: messages yielded (after the filter) plus those filtered out.
        chunks: chunks read; bad_chunks: chunks skipped (CRC, decompression).
        truncated: the file ends inside a record or without a footer.
        summary: the file has a complete summary section and footer.
        problems: one line per problem.
        bytes_read: file size scanned.
    """

    messages: int = 0
    chunks: int = 0
    bad_chunks: int = 0
    truncated: bool = False
    summary: bool = False
    problems: list[str] = field(default_factory=list)
    bytes_read: int = 0


class _CutError(Exception):
    """A record runs past the end of its buffer."""


def _str(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise _CutError
    return bytes(buf[pos : pos + n]).decode("utf-8", "replace"), pos + n


#: the largest chunk (uncompressed) a scan decompresses unless told otherwise
DEFAULT_MAX_CHUNK_BYTES = 256 << 20
#: environment variable overriding it, in MiB (e.g. SAFELAND_MAX_CHUNK_MIB=1024)
MAX_CHUNK_ENV = "SAFELAND_MAX_CHUNK_MIB"
#: input fed per step when recovering a cut zstd stream: a zstd block of 4 bytes can stand for
#: 128 KiB, so 256 bytes of input never give more than 8 MiB past the limit
_ZSTD_STEP = 256


def max_chunk_bytes() -> int:
    """The decompression limit per chunk: `SAFELAND_MAX_CHUNK_MIB` or 256 MiB.

    Raises:
        RecordingError: the environment variable is not a positive number.
    """
    text = os.environ.get(MAX_CHUNK_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_CHUNK_BYTES
    try:
        mib = float(text)
    except ValueError:
        mib = -1.0
    if not (0 < mib < 1 << 20):
        raise RecordingError(f"{MAX_CHUNK_ENV}: must be a positive number of MiB, got {text!r}")
    return int(mib * (1 << 20))


def _mib(n: int) -> str:
    return f"{n / (1 << 20):.0f} MiB" if n >= 1 << 20 else f"{n} bytes"


def _decompress(
    compression: str, data: memoryview, size: int, *, limit: int, cut: bool = False
) -> tuple[bytes, bool]:
    """Decompress a chunk's records; returns (bytes, complete). A cut stream gives its prefix.

    Never produces more than `size` (the chunk's stated uncompressed size) plus one step, and
    refuses a chunk whose stated size is over `limit`, before decompressing anything.

    Raises:
        ValueError: one line (bad stream, over the limit, past its stated size).
    """
    if size > limit:
        raise ValueError(
            f"states {_mib(size)} uncompressed, over the {_mib(limit)} limit ({MAX_CHUNK_ENV})"
        )
    if compression == "":
        return bytes(data[:size]), len(data) >= size
    if compression == "zstd":
        out = _zstd(data, size, cut=cut)
    elif compression == "lz4":
        import lz4.frame

        dec = lz4.frame.LZ4FrameDecompressor()
        try:
            out = dec.decompress(bytes(data), max_length=size + 1)
        except RuntimeError as err:
            raise ValueError(f"lz4: {err}") from err
    else:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    if len(out) > size:
        raise ValueError(f"{compression}: decompresses past its stated {_mib(size)}")
    return out, len(out) >= size


def _zstd(data: memoryview, size: int, *, cut: bool) -> bytes:
    """At most `size + 1` bytes of a zstd stream (a cut one: the prefix it holds)."""
    import io

    import zstandard

    want = size + 1
    parts: list[bytes] = []
    got = 0
    try:
        if not cut:
            reader = zstandard.ZstdDecompressor().stream_reader(
                io.BytesIO(data), read_across_frames=True
            )
            while got < want:
                piece = reader.read(want - got)
                if not piece:
                    break
                parts.append(piece)
                got += len(piece)
        else:
            obj = zstandard.ZstdDecompressor().decompressobj()
            for i in range(0, len(data), _ZSTD_STEP):
                piece = obj.decompress(bytes(data[i : i + _ZSTD_STEP]))
                parts.append(piece)
                got += len(piece)
                if got >= want or obj.eof:
                    break
    except zstandard.ZstdError as err:
        if not cut:
            raise ValueError(f"zstd: {err}") from err
    return b"".join(parts)


_max_chunk = max_chunk_bytes


class McapScanner:
    """Scans one MCAP file; `scan()` yields messages, schemas and channels fill in as met.

    Raises (from the constructor):
        RecordingError: missing or empty file, or not an MCAP file (bad magic).
    """

    def __init__(self, path: str | Path, *, max_chunk_bytes: int | None = None) -> None:
        self.path = Path(path)
        #: a chunk stating more than this uncompressed is skipped without decompressing it
        self.max_chunk_bytes = _max_chunk() if max_chunk_bytes is None else int(max_chunk_bytes)
        try:
            size = self.path.stat().st_size
        except OSError as err:
            raise RecordingError(f"{self.path}: cannot read ({err.strerror or err})") from err
        if size == 0:
            raise RecordingError(f"{self.path}: empty file, not a recording")
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
        if head != MAGIC:
            raise RecordingError(f"{self.path}: not an MCAP file (bad magic bytes)")
        self.size = size
        self.schemas: dict[int, McapSchema] = {}
        self.channels: dict[int, McapChannel] = {}
        self.profile = ""
        self._resync: list[int] = []
        #: chunk start -> record length (opcode + length + body), from the summary
        self._chunk_len: dict[int, int] = {}

    def scan(
        self, want: Callable[[int], bool] | None = None
    ) -> Iterator[tuple[int, int, int, memoryview]]:
        """Yield `(channel_id, log_time_ns, publish_time_ns, data)` in file order.

        Args:
            want: channel filter; messages of other channels are counted but not yielded.
        After the scan, `self.report` holds its `ScanReport`.
        """
        self.report = rep = ScanReport(bytes_read=self.size)
        # the map is left to the garbage collector: consumers may still hold views into it
        with open(self.path, "rb") as f:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        buf = memoryview(mm)
        self._resync = self._chunk_starts(buf)
        yield from self._records(buf, len(MAGIC), len(buf), rep, want, top=True)
        if not rep.summary and not rep.truncated:
            rep.truncated = True
            rep.problems.append(f"{self.path.name}: no footer (the writer did not finish)")

    def _records(
        self,
        buf: memoryview,
        pos: int,
        end: int,
        rep: ScanReport,
        want: Callable[[int], bool] | None,
        *,
        top: bool,
    ) -> Iterator[tuple[int, int, int, memoryview]]:
        while pos < end:
            if pos + 9 > end:
                if top:
                    self._cut(rep, pos, "record header")
                else:
                    raise _CutError
                return
            op, length = _REC.unpack_from(buf, pos)
            body = pos + 9
            stop = body + length
            known = self._chunk_len.get(pos) if top else None
            if known is not None and (op != _OP_CHUNK or 9 + length != known):
                # the index knows this chunk's extent: skip exactly that chunk
                rep.bad_chunks += 1
                rep.problems.append(f"{self.path.name}: chunk at byte {pos} skipped (bad header)")
                pos += known
                continue
            if top and (stop > end or op == 0 or 0x0F < op < 0x80):
                nxt = self._next_chunk(pos)
                if nxt is not None:  # damaged framing in a file with an index: skip to a chunk
                    rep.bad_chunks += 1
                    rep.problems.append(
                        f"{self.path.name}: damaged record at byte {pos}; resumed at the next "
                        f"indexed chunk (byte {nxt})"
                    )
                    pos = nxt
                    continue
            if stop > end:
                if not top:
                    raise _CutError
                if op == _OP_CHUNK:
                    # a chunk cut in half: recover the messages before the cut
                    yield from self._chunk(buf[body:end], rep, want, pos, cut=True)
                self._cut(rep, pos, f"record opcode 0x{op:02x}")
                return
            rec = buf[body:stop]
            try:
                if op == _OP_MESSAGE:
                    cid, _seq, log_t, pub_t = _MSG.unpack_from(rec, 0)
                    rep.messages += 1
                    if want is None or want(cid):
                        yield cid, log_t, pub_t, rec[_MSG.size :]
                elif op == _OP_CHUNK:
                    yield from self._chunk(rec, rep, want, pos, cut=False)
                elif op == _OP_SCHEMA:
                    self._schema(rec)
                elif op == _OP_CHANNEL:
                    self._channel(rec)
                elif op == _OP_HEADER and top:
                    self.profile, _ = _str(rec, 0)
                elif op == _OP_FOOTER and top:
                    rep.summary = True
                    return
            except (_CutError, struct.error) as err:
                if not top:
                    raise _CutError from err
                rep.problems.append(f"{self.path.name}: malformed record 0x{op:02x} at byte {pos}")
            pos = stop
        if top and not rep.summary:
            rep.truncated = True

    def _next_chunk(self, pos: int) -> int | None:
        for start in self._resync:
            if start > pos:
                return start
        return None

    def _chunk_starts(self, buf: memoryview) -> list[int]:
        """Chunk offsets from the summary's chunk indexes (empty when there is no valid footer);
        schemas and channels of the summary are registered too."""
        n = len(buf)
        foot = n - len(MAGIC) - 29
        if foot < len(MAGIC) or bytes(buf[n - len(MAGIC) :]) != MAGIC:
            return []
        op, length = _REC.unpack_from(buf, foot)
        if op != _OP_FOOTER or length != 20:
            return []
        (summary_start,) = _U64.unpack_from(buf, foot + 9)
        if not (len(MAGIC) < summary_start < foot):
            return []
        starts: list[int] = []
        pos = summary_start
        try:
            while pos + 9 <= foot:
                op, length = _REC.unpack_from(buf, pos)
                rec = buf[pos + 9 : pos + 9 + length]
                if pos + 9 + length > foot:
                    break
                if op == _OP_SCHEMA:
                    self._schema(rec)
                elif op == _OP_CHANNEL:
                    self._channel(rec)
                elif op == _OP_CHUNK_INDEX:
                    start, clen = struct.unpack_from("<QQ", rec, 16)
                    if len(MAGIC) <= start < summary_start and start + clen <= summary_start:
                        starts.append(int(start))
                        self._chunk_len[int(start)] = int(clen)
                pos += 9 + length
        except (_CutError, struct.error):
            return sorted(starts)
        return sorted(starts)

    def _cut(self, rep: ScanReport, pos: int, what: str) -> None:
        rep.truncated = True
        rep.problems.append(
            f"{self.path.name}: truncated at byte {self.size} of a {what} starting at byte {pos}"
        )

    def _schema(self, rec: memoryview) -> None:
        (sid,) = _U16.unpack_from(rec, 0)
        name, p = _str(rec, 2)
        enc, p = _str(rec, p)
        (n,) = _U32.unpack_from(rec, p)
        p += 4
        if p + n > len(rec):
            raise _CutError
        self.schemas.setdefault(sid, McapSchema(sid, name, enc, bytes(rec[p : p + n])))

    def _channel(self, rec: memoryview) -> None:
        cid, sid = struct.unpack_from("<HH", rec, 0)
        topic, p = _str(rec, 4)
        enc, p = _str(rec, p)
        self.channels.setdefault(cid, McapChannel(cid, sid, topic, enc))

    def _chunk(
        self,
        rec: memoryview,
        rep: ScanReport,
        want: Callable[[int], bool] | None,
        at: int,
        *,
        cut: bool,
    ) -> Iterator[tuple[int, int, int, memoryview]]:
        try:
            _t0, _t1, size, crc = _CHUNK_HDR.unpack_from(rec, 0)
            comp, p = _str(rec, _CHUNK_HDR.size)
            (n,) = _U64.unpack_from(rec, p)
            p += 8
        except (_CutError, struct.error):
            return
        data = rec[p : p + n]
        if size > self.max_chunk_bytes:
            # a hostile or foreign file: refuse it in one line rather than skip and go on
            raise RecordingError(
                f"{self.path}: chunk at byte {at} states {_mib(size)} uncompressed, over the "
                f"{_mib(self.max_chunk_bytes)} limit (raise it with {MAX_CHUNK_ENV})"
            )
        try:
            raw, complete = _decompress(comp, data, size, limit=self.max_chunk_bytes, cut=cut)
        except ValueError as err:
            rep.bad_chunks += 1
            rep.problems.append(f"{self.path.name}: chunk at byte {at} skipped ({err})")
            return
        if complete and not cut and crc and zlib.crc32(raw) != crc:
            rep.bad_chunks += 1
            rep.problems.append(f"{self.path.name}: chunk at byte {at} skipped (CRC mismatch)")
            return
        rep.chunks += 1
        inner = memoryview(raw)
        try:
            yield from self._records(inner, 0, len(inner), rep, want, top=False)
        except _CutError:
            if not cut:
                rep.bad_chunks += 1
                rep.problems.append(f"{self.path.name}: chunk at byte {at} ends inside a record")
