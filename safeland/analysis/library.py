"""The flight library: every flight under a folder, summarised once, in a SQLite index.

```python
index = FlightIndex("flights/")           # flights/.safeland-library.sqlite (WAL)
changes = index.update()                  # new / changed files read, deleted ones dropped
for s in index.summaries(): print(s.name, s.format, s.outcome, s.latency_p95_s)
```

A flight is a recording (`.mcap`, rosbag2 folder, ROS 1 `.bag`), an autopilot log (PX4 ULog,
ArduPilot DataFlash, MAVLink tlog) or a campaign `RESULTS.json`, recognised by content
(`safeland.recording.sniff`). Each is keyed by its path, size, mtime and a hash of its first and
last MiB: an unchanged file is never read twice, a changed one is read again, a deleted one drops
out, and the index survives a restart. A file no reader takes is indexed as refused with its
one-line message. Two processes may update the same index at once (WAL, busy timeout, one short
transaction per flight).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sqlite3
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from safeland.analysis.ray_jobs import run_on_ray
from safeland.core.errors import InvalidInputError, SafelandError

__all__ = [
    "INDEX_NAME",
    "FlightIndex",
    "FlightSummary",
    "FlightTrack",
    "IndexChanges",
    "flight_key",
    "flight_track",
    "is_rosbag2_dir",
    "list_flights",
    "summarise",
    "summarise_paths",
]

#: the index file, directly under the library folder (its -wal / -shm files beside it)
INDEX_NAME = ".safeland-library.sqlite"
_SCHEMA_VERSION = 1  # bump when a summary changes: the index is rebuilt
_MIB = 1 << 20
#: stamps after 2001-09-09 are UNIX time (a simulator's clock starts near 0)
_UNIX_NS_MIN = 1_000_000_000_000_000_000
#: how much each finding adds to the "needs a look" score
_LOOK_WEIGHTS = {
    "false negative": 5.0,
    "unsafe landing": 5.0,
    "late intrusion": 3.0,
    "abort": 2.0,
    "failsafe": 2.0,
    "refused": 1.5,
    "false positive": 1.0,
    "link gap": 0.5,
    "latency over 1 s": 1.0,
}


@dataclass(frozen=True, slots=True)
class FlightSummary:
    """One flight as the library lists it (None: the figure does not apply to this format).

    Attributes:
        path: relative to the library folder (POSIX separators); `name` is the same.
        format: the sniffed kind (mcap, rosbag2, ros1, ulog, dataflash, tlog, results, ...).
        status: "ok" or "refused" (`message` then says why, one line).
        date: ISO 8601 UTC of the flight's start (the file's mtime when the data has no clock).
        outcome: landed / aborted / ... for recordings, "flight" / "no flight" for logs,
            "N/M landed" for a campaign.
        interventions: counted pause / abort interventions (a campaign: over all trials).
        latency_p95_s: p95 of the response latencies; `latencies_s` lists them.
        late_intrusions, false_negatives, link_gaps, aborts, failsafes: what makes a flight
            worth a look; `needs_look` scores them, `look_reasons` says why.
    """

    path: str
    name: str
    format: str
    status: str = "ok"
    message: str = ""
    date: str = ""
    vehicle: str = ""
    duration_s: float | None = None
    outcome: str = ""
    interventions: int | None = None
    latency_p95_s: float | None = None
    latencies_s: tuple[float, ...] = ()
    false_positives: int | None = None
    false_negatives: int | None = None
    late_intrusions: int | None = None
    link_gaps: int | None = None
    aborts: int | None = None
    failsafes: int | None = None
    unsafe_landings: int | None = None
    has_camera: bool = False
    size_bytes: int = 0
    needs_look: float = 0.0
    look_reasons: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        """Plain dict (stored in the index)."""
        d = asdict(self)
        d["latencies_s"] = list(self.latencies_s)
        d["look_reasons"] = list(self.look_reasons)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FlightSummary:
        """Back from `to_json` (unknown keys ignored)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["latencies_s"] = tuple(float(x) for x in kw.get("latencies_s", ()))
        kw["look_reasons"] = tuple(str(x) for x in kw.get("look_reasons", ()))
        return cls(**kw)

    def fleet_row(self) -> dict[str, Any]:
        """The fleet report's per-flight JSON record."""
        return {
            "name": self.name,
            "format": self.format,
            "status": self.status,
            "outcome": self.outcome,
            "interventions": self.interventions,
            "latency_p95_s": self.latency_p95_s,
            "false_positives": self.false_positives,
            "false_negatives": self.false_negatives,
            "late_intrusions": self.late_intrusions,
            "link_gaps": self.link_gaps,
            "aborts": self.aborts,
            "needs_look": self.needs_look,
            "look_reasons": list(self.look_reasons),
            "message": self.message,
        }


def _p95(values: Sequence[float]) -> float | None:
    if not values:
        return None
    return round(float(np.quantile(np.asarray(values, dtype=np.float64), 0.95)), 4)


def _iso(unix_s: float | None) -> str:
    if unix_s is None or not math.isfinite(unix_s):
        return ""
    return datetime.fromtimestamp(unix_s, tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _score(s: FlightSummary) -> tuple[float, tuple[str, ...]]:
    """How much a flight needs a look, and why (heaviest first)."""
    found: list[tuple[str, int]] = []
    if s.status != "ok":
        found.append(("refused", 1))
    for key, n in (
        ("false negative", s.false_negatives),
        ("unsafe landing", s.unsafe_landings),
        ("late intrusion", s.late_intrusions),
        ("abort", s.aborts),
        ("failsafe", s.failsafes),
        ("false positive", s.false_positives),
        ("link gap", s.link_gaps),
    ):
        if n:
            found.append((key, int(n)))
    slow = sum(1 for x in s.latencies_s if x > 1.0)
    if slow:
        found.append(("latency over 1 s", slow))

    def weight(kn: tuple[str, int]) -> float:  # a chatty link counts up to 10 gaps
        return _LOOK_WEIGHTS[kn[0]] * (min(kn[1], 10) if kn[0] == "link gap" else kn[1])

    score = sum(weight(kn) for kn in found)
    found.sort(key=lambda kn: -weight(kn))
    reasons = tuple(
        "refused"
        if k == "refused"
        else f"{n} {k}{'s' if n > 1 and not k.startswith('latency') else ''}"
        for k, n in found
    )
    return round(score, 2), reasons


def _scored(s: FlightSummary) -> FlightSummary:
    score, reasons = _score(s)
    d = s.to_json()
    d.update(needs_look=score, look_reasons=reasons)
    return FlightSummary.from_json(d)


# -- one flight ---------------------------------------------------------------------------------


def _summarise_recording(p: Path, base: dict[str, Any], mtime_s: float) -> dict[str, Any]:
    from safeland.analysis.load import load_flight_streams
    from safeland.analysis.metrics import flight_metrics
    from safeland.core.errors import RecordingError

    try:
        s = load_flight_streams(p, progress=False)
    except RecordingError as err:
        if "not a SafeLand flight recording" not in str(err):
            raise
        return _summarise_raw_recording(p, base, mtime_s, str(err))
    m = flight_metrics(s)
    lat = [float(i.latency_s) for i in m.intrusions if i.latency_s is not None]
    start = s.start_ns / 1e9 if s.start_ns >= _UNIX_NS_MIN else mtime_s
    base.update(
        date=_iso(start),
        vehicle="simulator" if s.has_truth else "",
        duration_s=round(m.duration_s, 3),
        outcome=m.outcome,
        interventions=len(m.interventions),
        latencies_s=tuple(round(x, 4) for x in lat),
        latency_p95_s=_p95(lat),
        false_positives=len(m.false_positives),
        false_negatives=len(m.false_negatives),
        late_intrusions=len(m.late_intrusions),
        aborts=sum(1 for e in m.interventions if e.kind == "abort"),
        unsafe_landings=1 if m.unsafe_people else 0,
        has_camera=s.topic_counts.get("camera", 0) > 0,
        message="; ".join(s.problems)[:300],
    )
    return base


def _summarise_raw_recording(
    p: Path, base: dict[str, Any], mtime_s: float, why: str
) -> dict[str, Any]:
    """A camera / pose recording without the pipeline's outputs: what it holds, no figures."""
    from safeland.recording.reader import open_flight

    with open_flight(p, require=()) as flight:
        start_ns, end_ns = flight.start_ns, flight.end_ns
        cameras = flight.camera_count if "camera" in flight.roles else 0
    start = start_ns / 1e9 if start_ns >= _UNIX_NS_MIN else mtime_s
    base.update(
        date=_iso(start),
        duration_s=round(max(0, end_ns - start_ns) / 1e9, 3),
        outcome="not processed",
        has_camera=cameras > 0,
        message="no pipeline outputs: `safeland process FLIGHT --out OUT.mcap` scores it",
    )
    del why
    return base


def _summarise_log(p: Path, base: dict[str, Any], mtime_s: float) -> dict[str, Any]:
    from safeland.analysis.telemetry_review import review_log
    from safeland.recording.autopilot_log import read_autopilot_log

    log = read_autopilot_log(p)
    r = review_log(log)
    outcome = "no flight"
    if r.flight:
        outcome = "landed" if r.touchdowns else "flight, no touchdown"
    base.update(
        date=_iso(log.start_unix_s if log.start_unix_s is not None else mtime_s),
        vehicle=log.vehicle,
        duration_s=round(r.duration_s, 3),
        outcome=outcome,
        link_gaps=len(r.link_gaps),
        failsafes=len(r.failsafes),
        has_camera=False,
        message="; ".join(log.problems)[:300],
    )
    return base


def _summarise_results(p: Path, base: dict[str, Any], mtime_s: float) -> dict[str, Any]:
    from safeland.analysis.results import all_latencies_s, load_results

    res = load_results(p)
    a = res.aggregate
    lat = [float(x) for x in all_latencies_s(res.trials)]
    base.update(
        date=_iso(mtime_s),
        vehicle="simulator campaign",
        duration_s=round(a.sim_time_s, 3),
        outcome=f"{a.successes}/{a.trials} landed",
        interventions=a.interventions,
        latencies_s=tuple(round(x, 4) for x in lat),
        latency_p95_s=a.response_latency_s.p95,
        false_positives=a.false_positive_interventions,
        false_negatives=a.false_negatives,
        late_intrusions=a.late_intrusions,
        aborts=int(a.interventions_by_cause.get("abort", 0)) if a.interventions_by_cause else 0,
        unsafe_landings=a.unsafe_landings,
    )
    return base


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    if isinstance(err, SafelandError):
        return text or type(err).__name__
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def summarise(path: str | Path, *, name: str | None = None) -> FlightSummary:
    """Read one flight and summarise it; never raises for a bad file (it comes back refused).

    Args:
        path: the file or rosbag2 folder.
        name: the name to list it under (default: the file name).
    """
    from safeland.recording.sniff import FLIGHT_KINDS, LOG_KINDS, not_a_recording_message, sniff

    p = Path(path)
    label = name or p.name
    seen = sniff(p)
    size, mtime_ns = _size_mtime(p) if p.exists() else (0, 0)
    base: dict[str, Any] = {"path": label, "name": label, "format": seen.kind, "size_bytes": size}
    mtime_s = mtime_ns / 1e9
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if seen.kind in FLIGHT_KINDS - {"sqlite3"}:
                d = _summarise_recording(p, base, mtime_s)
            elif seen.kind in LOG_KINDS:
                d = _summarise_log(p, base, mtime_s)
            elif seen.kind == "results":
                d = _summarise_results(p, base, mtime_s)
            else:
                msg = not_a_recording_message(label, seen)
                if seen.kind == "sqlite3":
                    msg = (
                        f"{label}: a rosbag2 sqlite3 database outside its folder (index the folder)"
                    )
                d = {**base, "status": "refused", "message": msg, "date": _iso(mtime_s)}
    except Exception as err:  # a bad file is listed as refused, never a crash
        d = {**base, "status": "refused", "message": f"{label}: {_one_line(err)}"}
        d["date"] = _iso(mtime_s)
    return _scored(FlightSummary.from_json(d))


# -- keys, candidates ---------------------------------------------------------------------------


def _files_of(p: Path) -> list[Path]:
    if p.is_dir():
        return sorted(f for f in p.rglob("*") if f.is_file())
    return [p]


def _size_mtime(p: Path) -> tuple[int, int]:
    size, mtime = 0, 0
    for f in _files_of(p):
        st = f.stat()
        size += st.st_size
        mtime = max(mtime, st.st_mtime_ns)
    if p.is_dir():
        mtime = max(mtime, p.stat().st_mtime_ns)
    return size, mtime


def flight_key(path: str | Path) -> tuple[int, int, str]:
    """(size, mtime_ns, hash of the first and last MiB) of a file or a folder's files."""
    p = Path(path)
    h = hashlib.blake2b(digest_size=16)
    size, mtime = 0, 0
    for f in _files_of(p):
        st = f.stat()
        size += st.st_size
        mtime = max(mtime, st.st_mtime_ns)
        h.update(f.relative_to(p).as_posix().encode() if p.is_dir() else b"")
        h.update(st.st_size.to_bytes(8, "little"))
        with open(f, "rb") as fh:
            h.update(fh.read(_MIB))
            if st.st_size > _MIB:
                fh.seek(max(_MIB, st.st_size - _MIB))
                h.update(fh.read(_MIB))
    if p.is_dir():
        mtime = max(mtime, p.stat().st_mtime_ns)
    return size, mtime, h.hexdigest()


def is_rosbag2_dir(p: Path) -> bool:
    """A rosbag2 folder (its metadata.yaml or sqlite3 files), one flight in the library."""
    return (p / "metadata.yaml").is_file() or any(p.glob("*.db3"))


def list_flights(root: str | Path) -> list[str]:
    """Every candidate flight under `root`, relative POSIX paths, sorted.

    Hidden files and folders (the index, upload temp files) are skipped; a rosbag2 folder is one
    flight and is not descended into.
    """
    base = Path(root)
    out: list[str] = []
    for dirpath, dirnames, filenames in os.walk(base, followlinks=False):
        d = Path(dirpath)
        keep = []
        for n in sorted(dirnames):
            if n.startswith(".") or (d / n).is_symlink():
                continue
            if is_rosbag2_dir(d / n):
                out.append((d / n).relative_to(base).as_posix())
            else:
                keep.append(n)
        dirnames[:] = keep
        for n in filenames:
            f = d / n
            if n.startswith(".") or f.is_symlink() or not f.is_file():
                continue
            out.append(f.relative_to(base).as_posix())
    return sorted(out)


# -- many flights -------------------------------------------------------------------------------


def _summarise_job(root: str, rel: str) -> dict[str, Any]:
    """A worker's job (local process or Ray task): one summary as a plain dict."""
    return summarise(Path(root) / rel, name=rel).to_json()


def _ray_job(root: str, rel: str) -> dict[str, Any]:
    return _summarise_job(root, rel)


def summarise_paths(
    root: str | Path,
    rels: Sequence[str],
    *,
    executor: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    on_done: Callable[[FlightSummary], None] | None = None,
) -> list[FlightSummary]:
    """Summarise flights on local processes (default) or Ray, in the order given.

    Args:
        root: the library folder; `rels` are relative to it.
        executor: "local" (a process pool of `workers`, one by default on one flight) or "ray"
            (starts a local Ray, or joins `ray_address` / RAY_ADDRESS; a running Ray is used as is).
        on_done: called with each summary as it arrives (e.g. to store it at once).

    Raises:
        InvalidInputError: an unknown executor or a bad worker count.
        SafelandError: `ray` asked for and not installed.
    """
    if executor not in ("local", "ray"):
        raise InvalidInputError(f"--executor: expected local or ray, got {executor!r}")
    if workers is not None and workers < 1:
        raise InvalidInputError(f"--workers: must be at least 1, got {workers}")
    root_s = str(Path(root))
    results: list[FlightSummary | None] = [None] * len(rels)

    def done(i: int, d: dict[str, Any]) -> None:
        s = FlightSummary.from_json(d)
        results[i] = s
        if on_done is not None:
            on_done(s)

    if executor == "ray":
        run_on_ray(
            _ray_job,
            [(root_s, rel) for rel in rels],
            done,
            command="report",
            address=ray_address or os.environ.get("RAY_ADDRESS"),
        )
    else:
        n = workers or min(len(rels), os.cpu_count() or 1, 4)
        if n <= 1 or len(rels) <= 1:
            for i, rel in enumerate(rels):
                done(i, _summarise_job(root_s, rel))
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as ex:
                futs = {ex.submit(_summarise_job, root_s, rel): i for i, rel in enumerate(rels)}
                for fut in as_completed(futs):
                    done(futs[fut], fut.result())
    return [s for s in results if s is not None]


# -- the index ----------------------------------------------------------------------------------


@dataclass
class IndexChanges:
    """What one `update()` did (relative paths)."""

    added: list[str] = field(default_factory=list)
    changed: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    unchanged: int = 0

    @property
    def read(self) -> list[str]:
        """The flights read this time."""
        return self.added + self.changed


class FlightIndex:
    """The SQLite index of a library folder (`DIR/.safeland-library.sqlite`, WAL mode).

    Every method opens its own connection, so one index object may be used from several threads
    and several processes may share the file.
    """

    def __init__(self, root: str | Path, *, db_path: str | Path | None = None) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise InvalidInputError(f"{self.root}: not a folder")
        self.db_path = Path(db_path) if db_path else self.root / INDEX_NAME
        with self._connect() as db:
            version = db.execute("PRAGMA user_version").fetchone()[0]
            if version not in (0, _SCHEMA_VERSION):  # an older layout: summaries are rebuilt
                db.execute("DROP TABLE IF EXISTS flights")
            db.execute(
                "CREATE TABLE IF NOT EXISTS flights (path TEXT PRIMARY KEY, size INTEGER, "
                "mtime_ns INTEGER, head_hash TEXT, status TEXT, summary TEXT, indexed_at REAL)"
            )
            db.execute(f"PRAGMA user_version = {_SCHEMA_VERSION}")

    def _connect(self) -> sqlite3.Connection:
        try:
            db = sqlite3.connect(self.db_path, timeout=30.0, isolation_level=None)
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA busy_timeout=30000")
            db.execute("PRAGMA synchronous=NORMAL")
        except sqlite3.Error as err:
            raise SafelandError(f"{self.db_path}: cannot open the library index ({err})") from err
        return _Closing(db)  # type: ignore[return-value]

    def _keys(self) -> dict[str, tuple[int, int, str]]:
        with self._connect() as db:
            rows = db.execute("SELECT path, size, mtime_ns, head_hash FROM flights").fetchall()
        return {r[0]: (int(r[1]), int(r[2]), str(r[3])) for r in rows}

    def store(self, s: FlightSummary, key: tuple[int, int, str]) -> None:
        """Insert or replace one flight's summary (one short transaction)."""
        with self._connect() as db:
            db.execute(
                "INSERT OR REPLACE INTO flights VALUES (?, ?, ?, ?, ?, ?, ?)",
                (s.path, key[0], key[1], key[2], s.status, json.dumps(s.to_json()), time.time()),
            )

    def remove(self, rels: Iterable[str]) -> None:
        """Drop these flights from the index."""
        with self._connect() as db:
            db.executemany("DELETE FROM flights WHERE path = ?", [(r,) for r in rels])

    def stale(self) -> tuple[list[str], list[str], list[str], dict[str, tuple[int, int, str]]]:
        """(added, changed, removed, current keys): what `update()` would do, nothing read."""
        stored = self._keys()
        rels = list_flights(self.root)
        keys: dict[str, tuple[int, int, str]] = {}
        added, changed = [], []
        for rel in rels:
            try:
                keys[rel] = flight_key(self.root / rel)
            except OSError:  # vanished or unreadable between the walk and now
                continue
            if rel not in stored:
                added.append(rel)
            elif stored[rel] != keys[rel]:
                changed.append(rel)
        removed = sorted(set(stored) - set(keys))
        return added, changed, removed, keys

    def update(
        self,
        *,
        executor: str = "local",
        workers: int | None = None,
        ray_address: str | None = None,
        only: Sequence[str] | None = None,
    ) -> IndexChanges:
        """Read new and changed flights, drop deleted ones.

        Args:
            only: restrict to these relative paths (e.g. one just uploaded); nothing is removed.
        """
        added, changed, removed, keys = self.stale()
        if only is not None:
            want = set(only)
            added = [r for r in added if r in want]
            changed = [r for r in changed if r in want]
            removed = []
        self.remove(removed)
        todo = added + changed

        def keep(s: FlightSummary) -> None:
            self.store(s, keys[s.path])

        summarise_paths(
            self.root, todo, executor=executor, workers=workers, ray_address=ray_address,
            on_done=keep,
        )  # fmt: skip
        return IndexChanges(added, changed, removed, len(keys) - len(todo))

    def summaries(self) -> list[FlightSummary]:
        """Every indexed flight, by path."""
        with self._connect() as db:
            rows = db.execute("SELECT summary FROM flights ORDER BY path").fetchall()
        out = []
        for (text,) in rows:
            try:
                out.append(FlightSummary.from_json(json.loads(text)))
            except (ValueError, TypeError):  # a row from a damaged index: read again next time
                continue
        return out

    def get(self, rel: str) -> FlightSummary | None:
        """One flight's summary, or None."""
        with self._connect() as db:
            row = db.execute("SELECT summary FROM flights WHERE path = ?", (rel,)).fetchone()
        return FlightSummary.from_json(json.loads(row[0])) if row else None


class _Closing:
    """A connection used as `with`: commits (autocommit here) and always closes."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self.db = db

    def __enter__(self) -> sqlite3.Connection:
        return self.db

    def __exit__(self, *exc: object) -> None:
        self.db.close()


# -- what the compare view needs ----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FlightTrack:
    """A flight's track for comparison: times in seconds from its start.

    Attributes:
        xyz_m: (N, 3) ENU positions; height_m: (N,) height above ground (or above home for a
            log without terrain: `height_source` says which).
        touchdown_t_s, first_intervention_t_s: the alignment points (None when absent).
        latencies: (t_s, latency_s, response) per intrusion.
    """

    name: str
    t_s: np.ndarray
    xyz_m: np.ndarray
    height_m: np.ndarray
    height_source: str = "AGL"
    touchdown_t_s: float | None = None
    first_intervention_t_s: float | None = None
    latencies: tuple[tuple[float, float | None, str], ...] = ()


def flight_track(path: str | Path, *, name: str | None = None) -> FlightTrack:
    """The track of a recording or an autopilot log.

    Raises:
        RecordingError: a campaign's RESULTS.json or a file with no track.
    """
    from safeland.core.errors import RecordingError
    from safeland.recording.sniff import FLIGHT_KINDS, LOG_KINDS, sniff

    p = Path(path)
    label = name or p.name
    kind = sniff(p).kind
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if kind in LOG_KINDS:
            from safeland.recording.autopilot_log import read_autopilot_log

            log = read_autopilot_log(p)
            if not log.has_position:
                raise RecordingError(f"{label}: no position in this log")
            h = (
                np.interp(log.pose_t_s, log.height_t_s, log.height_m)
                if log.height_t_s.size
                else (log.xyz_m[:, 2])
            )
            tds = log.touchdowns
            return FlightTrack(
                label, log.pose_t_s, log.xyz_m, np.asarray(h, dtype=np.float64),
                height_source=log.height_source or "",
                touchdown_t_s=tds[-1].t_s if tds else None,
            )  # fmt: skip
        if kind in FLIGHT_KINDS - {"sqlite3"}:
            from safeland.analysis.load import load_flight_streams
            from safeland.analysis.metrics import flight_metrics

            s = load_flight_streams(p, progress=False)
            m = flight_metrics(s)
            t = (s.track_ns - s.start_ns) / 1e9
            td = None if m.touchdown_ns is None else (m.touchdown_ns - s.start_ns) / 1e9
            iv = (m.interventions[0].stamp_ns - s.start_ns) / 1e9 if m.interventions else None
            lat = tuple((round(i.t_s, 3), i.latency_s, i.response) for i in m.intrusions)
            return FlightTrack(label, t, s.track_xyz_m, s.track_agl_m, "AGL", td, iv, lat)
    raise RecordingError(f"{label}: {sniff(p).name} has no track to compare")
