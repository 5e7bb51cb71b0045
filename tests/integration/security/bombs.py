"""Hostile recordings built byte by byte: MCAP and ROS 1 files whose chunks lie about their size."""

from __future__ import annotations

import struct
from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"
GIB = 1 << 30


def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def zstd_zeros(n: int) -> bytes:
    """A zstd stream of `n` zero bytes (1 GiB gives about 32 KB)."""
    import zstandard

    obj = zstandard.ZstdCompressor(level=1).compressobj(size=n)
    block = bytes(min(n, 64 << 20))
    parts, left = [], n
    while left:
        k = min(left, len(block))
        parts.append(obj.compress(block[:k]))
        left -= k
    parts.append(obj.flush())
    return b"".join(parts)


def lz4_zeros(n: int) -> bytes:
    import lz4.frame

    return lz4.frame.compress(bytes(n))


def mcap_with_chunk(path: Path, *, compression: str, data: bytes, stated_size: int) -> Path:
    """An MCAP file (header, one chunk, data end, footer) whose chunk states `stated_size`."""
    header = _rec(0x01, _s("ros2") + _s("bomb"))
    chunk_body = (
        struct.pack("<QQQI", 0, 1, stated_size, 0)
        + _s(compression)
        + struct.pack("<Q", len(data))
        + data
    )
    body = MCAP_MAGIC + header + _rec(0x06, chunk_body) + _rec(0x0F, struct.pack("<I", 0))
    footer = _rec(0x02, struct.pack("<QQI", 0, 0, 0))
    path.write_bytes(body + footer + MCAP_MAGIC)
    return path


def _ros1_header(fields: dict[str, bytes]) -> bytes:
    out = b""
    for k, v in fields.items():
        f = k.encode() + b"=" + v
        out += struct.pack("<I", len(f)) + f
    return out


def ros1_with_chunk(path: Path, *, compression: str, data: bytes, stated_size: int) -> Path:
    """A ROS 1 bag (v2.0, no index) with one chunk whose header states `stated_size`."""
    zero = struct.pack("<I", 0)
    bag_h = _ros1_header(
        {"op": b"\x03", "index_pos": struct.pack("<Q", 0), "conn_count": zero, "chunk_count": zero}
    )
    bag = struct.pack("<I", len(bag_h)) + bag_h + struct.pack("<I", 0)
    ch = _ros1_header(
        {"op": b"\x05", "compression": compression.encode(), "size": struct.pack("<I", stated_size)}
    )
    chunk = struct.pack("<I", len(ch)) + ch + struct.pack("<I", len(data)) + data
    path.write_bytes(b"#ROSBAG V2.0\n" + bag + chunk)
    return path


def bz2_zeros(n: int) -> bytes:
    import bz2

    return bz2.compress(bytes(n), 1)


__all__ = ["GIB", "bz2_zeros", "lz4_zeros", "mcap_with_chunk", "ros1_with_chunk", "zstd_zeros"]
