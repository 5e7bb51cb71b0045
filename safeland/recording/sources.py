"""Message sources behind one interface: MCAP files (plain or a rosbag2 folder, split too), rosbag2
sqlite3 folders and ROS 1 bags. Each yields raw messages and decodes them with the schema embedded
in the file (a rosbags typestore per file), skipping unknown or unparsable schemas per channel.
"""

from __future__ import annotations

import sqlite3
import struct
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safeland.core.errors import RecordingError, one_line
from safeland.recording.mcap_scan import McapScanner
from safeland.recording.types import normalize_msgtype, writer_typestore

__all__ = ["RawMessage", "Source", "open_source"]

#: want(topic, msgtype) -> yield this message?
Want = Callable[[str, str], bool]


@dataclass(slots=True)
class RawMessage:
    """One message as stored: `data` is CDR (ROS 2) or ROS 1 serialization, per its source."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes | memoryview
    conn: Any


class DecodeError(Exception):
    """A message (or its whole channel) cannot be decoded."""


class Source:
    """Base of the backends: counts, problems, scan, decode, CDR for copying."""

    name: str = ""

    def __init__(self) -> None:
        #: topic -> msgtype of every channel met
        self.types: dict[str, str] = {}
        #: topic -> messages seen in the last full scan
        self.counts: Counter[str] = Counter()
        #: one line per problem (truncation, skipped chunk, skipped channel)
        self.problems: list[str] = []
        self.bytes_total = 0
        self.truncated = False
        self.bad_chunks = 0

    def scan(self, want: Want) -> Iterator[RawMessage]:  # pragma: no cover - interface
        """Yield the wanted messages in storage order; counts every message per topic."""
        raise NotImplementedError

    def decode(self, msg: RawMessage) -> Any:  # pragma: no cover - interface
        """Deserialize one message; raises `DecodeError`."""
        raise NotImplementedError

    #: messages are CDR (ROS 2); False for ROS 1 serialization
    cdr = True

    def header_stamp_ns(self, msg: RawMessage) -> int | None:
        """`header.stamp` of a message whose first field is a std_msgs Header, read without
        decoding the rest: CDR puts it after the 4-byte encapsulation header (byte 1 = 0: big
        endian), ROS 1 after the uint32 `seq`; both at byte 4."""
        data = msg.data
        if len(data) < 12:
            return None
        big = self.cdr and data[1] == 0
        sec, nsec = struct.unpack_from(">iI" if big else "<iI", data, 4)
        return int(sec) * 1_000_000_000 + int(nsec)

    def as_cdr(self, msg: RawMessage) -> tuple[str, bytes] | None:  # pragma: no cover
        """(ros2msg schema text, CDR bytes) for copying into a recording, or None if impossible."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the open files (a backend with none open has nothing to do)."""

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _register_schema(ts: Any, name: str, encoding: str, text: str) -> None:
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if encoding == "ros2msg":
        if "\n---" in f"\n{text}":
            raise DecodeError("a service or action definition ('---'), not a message")
        ts.register(get_types_from_msg(text, name))
    elif encoding == "ros2idl":
        ts.register(get_types_from_idl(text))
    else:
        raise DecodeError(f"schema encoding {encoding!r} is not supported")


class McapSource(Source):
    """One or more MCAP files read in order (a split rosbag2 bag is several)."""

    def __init__(self, files: list[Path], name: str) -> None:
        super().__init__()
        self.name = name
        self.scanners = [McapScanner(f) for f in files]
        self.bytes_total = sum(s.size for s in self.scanners)
        self._typestores: dict[int, Any] = {}
        #: (file index, channel id) -> (topic, msgtype) or None when skipped
        self._chan: dict[tuple[int, int], tuple[str, str] | None] = {}
        self._bad: dict[tuple[int, int], str] = {}
        self._schema_text: dict[tuple[int, int], tuple[str, str]] = {}
        self._reported: set[tuple[int, int]] = set()

    def _channel(self, i: int, cid: int) -> tuple[str, str] | None:
        key = (i, cid)
        if key in self._chan:
            return self._chan[key]
        sc = self.scanners[i]
        ch = sc.channels.get(cid)
        if ch is None:
            self._chan[key] = None
            return None
        schema = sc.schemas.get(ch.schema_id)
        msgtype = normalize_msgtype(schema.name) if schema else ""
        info: tuple[str, str] | None = (ch.topic, msgtype)
        if ch.message_encoding not in ("cdr", "ros1"):
            self._skip(key, ch.topic, msgtype, f"message encoding {ch.message_encoding!r}")
            info = None
        elif schema is None or not msgtype:
            self._skip(key, ch.topic, "?", "no schema")
            info = None
        else:
            self._schema_text[key] = (schema.encoding, schema.data.decode("utf-8", "replace"))
        self._chan[key] = info
        if info is not None:
            self.types.setdefault(info[0], info[1])
        return info

    def _skip(self, key: tuple[int, int], topic: str, msgtype: str, why: str) -> None:
        self._bad[key] = why
        if key not in self._reported:
            self._reported.add(key)
            self.problems.append(f"channel {topic} ({msgtype}) skipped: {why}")

    def scan(self, want: Want) -> Iterator[RawMessage]:
        self.counts = Counter()
        self.problems = [p for p in self.problems if p.startswith("channel ")]
        self.truncated = False
        self.bad_chunks = 0
        for i, sc in enumerate(self.scanners):
            wanted: dict[int, bool] = {}

            def _want(cid: int, i: int = i, wanted: dict[int, bool] = wanted) -> bool:
                w = wanted.get(cid)
                info = self._channel(i, cid)
                if info is not None:
                    self.counts[info[0]] += 1
                if w is None:
                    w = info is not None and want(info[0], info[1])
                    wanted[cid] = w
                return w

            gen = sc.scan(_want)
            for cid, log_t, _pub, data in gen:
                topic, msgtype = self._chan[(i, cid)]  # type: ignore[misc]
                yield RawMessage(topic, msgtype, log_t, data, (i, cid))
            rep = sc.report
            self.problems.extend(rep.problems)
            self.truncated |= rep.truncated
            self.bad_chunks += rep.bad_chunks
        # channels whose records were lost still count as topics
        for i, sc in enumerate(self.scanners):
            for cid in sc.channels:
                self._channel(i, cid)

    def _typestore(self, i: int) -> Any:
        ts = self._typestores.get(i)
        if ts is None:
            from rosbags.typesys import Stores, get_typestore

            ts = get_typestore(Stores.EMPTY)
            self._typestores[i] = ts
        return ts

    def _prepare(self, key: tuple[int, int], msgtype: str) -> Any:
        i, _ = key
        ts = self._typestore(i)
        if msgtype in ts.fielddefs:
            return ts
        enc, text = self._schema_text[key]
        try:
            _register_schema(ts, msgtype, enc, text)
            ts.get_msgdef(msgtype)
        except DecodeError:
            raise
        except Exception as err:  # rosbags raises several types for bad definitions
            raise DecodeError(f"schema unparsable ({type(err).__name__}: {err})") from err
        return ts

    def decode(self, msg: RawMessage) -> Any:
        key = msg.conn
        if key in self._bad:
            raise DecodeError(self._bad[key])
        try:
            ts = self._prepare(key, msg.msgtype)
        except DecodeError as err:
            self._skip(key, msg.topic, msg.msgtype, str(err))
            raise
        try:
            return ts.deserialize_cdr(msg.data, msg.msgtype)
        except Exception as err:
            raise DecodeError(f"{msg.topic}: undecodable message ({err})") from err

    def is_bad(self, msg: RawMessage) -> bool:
        """True when the channel was skipped."""
        return msg.conn in self._bad

    def as_cdr(self, msg: RawMessage) -> tuple[str, bytes] | None:
        enc, text = self._schema_text.get(msg.conn, ("", ""))
        if enc != "ros2msg" or msg.conn in self._bad:
            return None
        return text, bytes(msg.data)


class Sqlite3Source(Source):
    """A rosbag2 sqlite3 bag (`.db3`), read with sqlite3 directly (ignoring the metadata's QoS)."""

    def __init__(self, files: list[Path], name: str) -> None:
        super().__init__()
        self.name = name
        self.files = files
        self.bytes_total = sum(f.stat().st_size for f in files)
        self._dbs: list[sqlite3.Connection] = []
        self._topics: list[dict[int, tuple[str, str]]] = []
        self._ts = writer_typestore()
        self._file_ts: Any = None
        self._bad: dict[str, str] = {}
        for f in files:
            try:
                db = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
                rows = db.execute("SELECT id, name, type FROM topics").fetchall()
                defs = self._definitions(db)
                topics = {int(i): (str(n), normalize_msgtype(str(t))) for i, n, t in rows}
            except sqlite3.DatabaseError as err:
                raise RecordingError(
                    f"{f}: not a rosbag2 sqlite3 database ({one_line(err)})"
                ) from err
            except (TypeError, ValueError) as err:  # a damaged row: NULL id, bytes not UTF-8
                db.close()
                raise RecordingError(
                    f"{f}: rosbag2 sqlite3 database with a damaged topics row ({one_line(err)})"
                ) from err
            self._dbs.append(db)
            self._topics.append(topics)
            for _, (n, t) in self._topics[-1].items():
                self.types.setdefault(n, t)
            if defs:
                self._register_defs(defs)

    @staticmethod
    def _definitions(db: sqlite3.Connection) -> list[tuple[str, str, str]]:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "message_definitions" not in tables:
            return []
        return [
            (str(a), str(b), str(c))
            for a, b, c in db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            )
        ]

    def _register_defs(self, defs: list[tuple[str, str, str]]) -> None:
        from rosbags.typesys import Stores, get_typestore

        if self._file_ts is None:
            self._file_ts = get_typestore(Stores.EMPTY)
        for name, enc, text in defs:
            try:
                _register_schema(self._file_ts, normalize_msgtype(name), enc, text)
            except Exception as err:
                self._bad[normalize_msgtype(name)] = f"schema unparsable ({err})"

    def scan(self, want: Want) -> Iterator[RawMessage]:
        self.counts = Counter()
        for db, topics in zip(self._dbs, self._topics):
            try:
                per_topic = db.execute(
                    "SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id"
                ).fetchall()
            except sqlite3.DatabaseError as err:  # a damaged page: read what the query reaches
                self.truncated = True
                self.problems.append(f"{self.name}: message count failed ({err})")
                per_topic = []
            for tid, n in per_topic:
                if tid in topics:
                    self.counts[topics[tid][0]] += int(n)
            ids = [tid for tid, (n, t) in topics.items() if want(n, t)]
            if not ids:
                continue
            q = (
                "SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN "
                f"({','.join('?' * len(ids))}) ORDER BY timestamp, id"
            )
            try:
                for tid, stamp, data in db.execute(q, ids):
                    n, t = topics[tid]
                    yield RawMessage(n, t, int(stamp), data, None)
            except sqlite3.DatabaseError as err:
                self.truncated = True
                self.problems.append(f"{self.name}: database read stopped ({err})")

    def _store_for(self, msgtype: str) -> Any:
        if self._file_ts is not None and msgtype in self._file_ts.fielddefs:
            return self._file_ts
        if msgtype in self._ts.fielddefs:
            return self._ts
        return None

    def decode(self, msg: RawMessage) -> Any:
        if msg.msgtype in self._bad:
            raise DecodeError(self._bad[msg.msgtype])
        ts = self._store_for(msg.msgtype)
        if ts is None:
            why = "type unknown (the bag embeds no definition and it is not a ROS 2 Humble type)"
            self._bad[msg.msgtype] = why
            self.problems.append(f"channel {msg.topic} ({msg.msgtype}) skipped: {why}")
            raise DecodeError(why)
        try:
            return ts.deserialize_cdr(msg.data, msg.msgtype)
        except Exception as err:
            raise DecodeError(f"{msg.topic}: undecodable message ({err})") from err

    def as_cdr(self, msg: RawMessage) -> tuple[str, bytes] | None:
        ts = self._store_for(msg.msgtype)
        if ts is None:
            return None
        return str(ts.generate_msgdef(msg.msgtype, ros_version=2)[0]), bytes(msg.data)

    def close(self) -> None:
        for db in self._dbs:
            db.close()


class Ros1ScanSource(Source):
    """A ROS 1 bag without a usable index (cut, crashed), read record by record."""

    cdr = False

    def __init__(self, path: Path, why: str) -> None:
        super().__init__()
        from safeland.recording.ros1_scan import Ros1Scanner

        self.name = path.name
        self.bytes_total = path.stat().st_size
        self._scanner = Ros1Scanner(path)
        self._typestores: dict[int, Any] = {}
        self._bad: dict[int, str] = {}
        self.problems.append(f"{path.name}: index unusable ({why}); reading record by record")

    def scan(self, want: Want) -> Iterator[RawMessage]:
        self.counts = Counter()
        sc = self._scanner
        for cid, stamp, data in sc.scan():
            conn = sc.connections.get(cid)
            if conn is None:
                continue
            msgtype = normalize_msgtype(conn.msgtype)
            self.types.setdefault(conn.topic, msgtype)
            self.counts[conn.topic] += 1
            if want(conn.topic, msgtype):
                yield RawMessage(conn.topic, msgtype, stamp, data, cid)
        self.truncated = sc.truncated
        self.problems = self.problems[:1] + sc.problems
        for conn in sc.connections.values():
            self.types.setdefault(conn.topic, normalize_msgtype(conn.msgtype))

    def _store(self, cid: int, msgtype: str) -> Any:
        ts = self._typestores.get(cid)
        if ts is None:
            from rosbags.typesys import Stores, get_typestore

            ts = get_typestore(Stores.EMPTY)
            try:
                _register_schema(ts, msgtype, "ros2msg", self._scanner.connections[cid].msgdef)
            except Exception as err:
                self._bad[cid] = f"definition unparsable ({err})"
                self.problems.append(f"channel cid {cid} ({msgtype}) skipped: {self._bad[cid]}")
            self._typestores[cid] = ts
        return ts

    def decode(self, msg: RawMessage) -> Any:
        ts = self._store(msg.conn, msg.msgtype)
        if msg.conn in self._bad:
            raise DecodeError(self._bad[msg.conn])
        try:
            return ts.deserialize_ros1(bytes(msg.data), msg.msgtype)
        except Exception as err:
            raise DecodeError(f"{msg.topic}: undecodable message ({err})") from err

    def as_cdr(self, msg: RawMessage) -> tuple[str, bytes] | None:
        ts = self._store(msg.conn, msg.msgtype)
        try:
            cdr = ts.ros1_to_cdr(bytes(msg.data), msg.msgtype)
            text = ts.generate_msgdef(msg.msgtype, ros_version=2)[0]
        except Exception:
            return None
        return str(text), bytes(cdr)


class Ros1Source(Source):
    """A ROS 1 bag through rosbags' AnyReader (types from the bag's embedded definitions)."""

    cdr = False

    def __init__(self, path: Path) -> None:
        super().__init__()
        from rosbags.highlevel import AnyReader

        self.name = path.name
        self.bytes_total = path.stat().st_size
        try:
            self._reader = AnyReader([path])
            self._reader.open()
        except Exception as err:  # AnyReaderError and friends: one line
            raise RecordingError(f"{path}: cannot read ROS 1 bag ({one_line(err)})") from err
        from safeland.recording.mcap_scan import max_chunk_bytes
        from safeland.recording.ros1_scan import cap_rosbags_chunks

        try:  # rosbags decompresses chunks without a limit: bound them by their stated size
            cap_rosbags_chunks(path, self._reader.readers, max_chunk_bytes=max_chunk_bytes())
        except RecordingError:
            self._reader.close()
            raise
        for c in self._reader.connections:
            self.types.setdefault(c.topic, normalize_msgtype(c.msgtype))

    def scan(self, want: Want) -> Iterator[RawMessage]:
        self.counts = Counter()
        conns = []
        for c in self._reader.connections:
            self.counts[c.topic] += int(c.msgcount)
            if want(c.topic, normalize_msgtype(c.msgtype)):
                conns.append(c)
        if not conns:
            return
        try:
            for c, stamp, raw in self._reader.messages(connections=conns):
                yield RawMessage(c.topic, normalize_msgtype(c.msgtype), int(stamp), raw, c)
        except Exception as err:
            self.truncated = True
            self.problems.append(f"{self.name}: bag read stopped ({err})")

    def decode(self, msg: RawMessage) -> Any:
        try:
            return self._reader.deserialize(bytes(msg.data), msg.conn.msgtype)
        except Exception as err:
            raise DecodeError(f"{msg.topic}: undecodable message ({err})") from err

    def as_cdr(self, msg: RawMessage) -> tuple[str, bytes] | None:
        ts = self._reader.typestore
        try:
            cdr = ts.ros1_to_cdr(bytes(msg.data), msg.conn.msgtype)
            text = ts.generate_msgdef(msg.conn.msgtype, ros_version=2)[0]
        except Exception:
            return None
        return str(text), bytes(cdr)

    def close(self) -> None:
        self._reader.close()


def _rosbag2_files(folder: Path) -> tuple[list[Path], str]:
    """Storage files of a rosbag2 folder (from metadata.yaml, else by extension) and the storage."""
    meta = folder / "metadata.yaml"
    files: list[Path] = []
    storage = ""
    if meta.is_file():
        from ruamel.yaml import YAML

        try:
            data = YAML(typ="safe").load(meta.read_text(encoding="utf-8"))
            info = data["rosbag2_bagfile_information"]
            storage = str(info.get("storage_identifier", ""))
            files = [folder / str(p) for p in info.get("relative_file_paths", [])]
            if info.get("compression_mode"):
                raise RecordingError(
                    f"{folder}: compressed rosbag2 bags ({info.get('compression_format')}) "
                    "are not supported; decompress with `ros2 bag convert`"
                )
        except RecordingError:
            raise
        except Exception:
            files, storage = [], ""
        files = [f for f in files if f.is_file()]
    if not files:
        files = sorted(folder.glob("*.mcap")) or sorted(folder.glob("*.db3"))
    if not files:
        raise RecordingError(f"{folder}: a folder without .mcap or .db3 files, not a rosbag2 bag")
    if not storage:
        storage = "mcap" if files[0].suffix == ".mcap" else "sqlite3"
    return files, storage


def open_source(path: str | Path) -> Source:
    """The source for an `.mcap` file, a rosbag2 folder, a `.db3` file or a ROS 1 `.bag`.

    Raises:
        RecordingError: missing, empty, or not a recording (one line naming the problem).
    """
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file or folder")
    if p.is_dir():
        files, storage = _rosbag2_files(p)
        if storage == "sqlite3":
            return Sqlite3Source(files, p.name)
        if storage == "mcap":
            return McapSource(files, p.name)
        raise RecordingError(f"{p}: rosbag2 storage {storage!r} is not supported (mcap, sqlite3)")
    if p.stat().st_size == 0:
        raise RecordingError(f"{p}: empty file, not a recording")
    with open(p, "rb") as f:
        head = f.read(16)
    if head.startswith(b"\x89MCAP"):
        return McapSource([p], p.name)
    if head.startswith(b"#ROSBAG V2.0"):
        try:
            return Ros1Source(p)
        except RecordingError as err:
            if "index" not in str(err).lower() and "header" not in str(err).lower():
                raise
            return Ros1ScanSource(p, str(err.__cause__ or err))
    if head.startswith(b"SQLite format 3"):
        return Sqlite3Source([p], p.name)
    from safeland.recording.sniff import not_a_recording_message

    raise RecordingError(not_a_recording_message(p))
