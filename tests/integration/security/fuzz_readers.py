"""Seeded, bounded fuzzing of every recording reader on mutations of real files.

Run as a worker (the test starts it in a subprocess so its peak memory is its own):

    python -m tests.integration.security.fuzz_readers --cases 300 --seed 0 --out result.json

Each case copies one real seed file (or folder), applies 1-3 mutations (bit flips, random bytes,
a cut, a repeated or swapped slice, zeroed bytes, a huge u32 / u64 where a size may sit, an
insertion), then reads it with the reader for its format. A case passes when it is read
(problems reported as warnings are fine) or refused with one `SafelandError` line; anything else
(another exception, a multi-line message, more than the per-case time limit) is a failure.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import resource
import shutil
import signal
import sqlite3
import struct
import sys
import tempfile
import threading
import time
import traceback
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[3]
SHARED = REPO.parent / "shared" / "data"
RECORDINGS = SHARED / "recordings"
LOGS = SHARED / "logs"


class CaseTimeoutError(Exception):
    """A case ran past its time limit."""


# -- seeds -----------------------------------------------------------------------------------


def _prefix(src: Path, dst: Path, n: int) -> Path:
    dst.write_bytes(src.read_bytes()[:n])
    return dst


def _small_ros1_bags(work: Path) -> list[Path]:
    """Indexed ROS 1 bags (uncompressed, bz2, lz4) from the first messages of example.bag."""
    from rosbags.rosbag1 import Writer
    from rosbags.rosbag1.reader import Reader

    out: list[Path] = []
    src = RECORDINGS / "ros1" / "example.bag"
    if not src.exists():
        return out
    with Reader(src) as reader:
        msgs = []
        for conn, stamp, raw in reader.messages():
            msgs.append((conn, stamp, raw))
            if len(msgs) >= 300:
                break
        for comp in ("none", "bz2", "lz4"):
            path = work / f"seed_{comp}.bag"
            w = Writer(path)
            if comp != "none":
                w.set_compression(Writer.CompressionFormat[comp.upper()])
            w.chunk_threshold = 4096
            with w:
                conns: dict[tuple[str, str], Any] = {}
                for conn, stamp, raw in msgs:
                    key = (conn.topic, conn.msgtype)
                    if key not in conns:
                        conns[key] = w.add_connection(
                            conn.topic, conn.msgtype, msgdef=conn.msgdef.data, md5sum=conn.digest
                        )
                    w.write(conns[key], stamp, raw)
            out.append(path)
    return out


def build_seeds(work: Path) -> list[tuple[str, Path]]:
    """(format, path) seeds: real files, small enough that a case reads in well under a second."""
    seeds: list[tuple[str, Path]] = []
    r2 = RECORDINGS / "rosbag2"
    for f in (
        r2 / "rosbag2_py_mcap_talker" / "talker.mcap",
        r2 / "rosbag2_tests_mcap_cdr_test" / "cdr_test_0.mcap",
        r2 / "rosbag2_py_mcap_wbag" / "wbag_0.mcap",
    ):
        if f.exists():
            seeds.append(("mcap", f))
    replay = REPO / "replays" / "clean_landing.mcap"
    if replay.exists():  # our own recording: a cut prefix (the scanner's recovery) and whole
        seeds.append(("flight", _prefix(replay, work / "replay_head.mcap", 250_000)))
    folder = r2 / "rosbag2_py_mcap_talker"
    if folder.exists():
        dst = work / "rosbag2_mcap"
        shutil.copytree(folder, dst)
        seeds.append(("rosbag2", dst))
    db = r2 / "rosbag2_py_sqlite3_talker" / "talker.db3"
    if db.exists():
        dst = work / "rosbag2_sqlite3"
        dst.mkdir()
        shutil.copy(db, dst / "talker.db3")
        shutil.copy(db.parent / "metadata.yaml", dst / "metadata.yaml")
        seeds.append(("rosbag2", dst))
        seeds.append(("sqlite3", _prefix(db, work / "talker.db3", db.stat().st_size)))
    for bag in _small_ros1_bags(work):
        seeds.append(("ros1", bag))
    if (RECORDINGS / "ros1" / "example.bag").exists():
        seeds.append(
            ("ros1", _prefix(RECORDINGS / "ros1" / "example.bag", work / "cut.bag", 60_000))
        )
    for name, n, fmt in (
        ("ardupilot_pymavlink_test.bin", 65_536, "dataflash"),
        ("arducopter_log171.bin", 60_000, "dataflash"),
        ("ardupilot_vtol.tlog", 60_000, "tlog"),
        ("px4_sample_log_small.ulg", 120_000, "ulog"),
        ("px4_tagged_default_params.ulg", 60_000, "ulog"),
    ):
        if (LOGS / name).exists():
            seeds.append((fmt, _prefix(LOGS / name, work / f"head_{name}", n)))
    return seeds


# -- mutations -------------------------------------------------------------------------------


def _mutate(data: bytearray, rng: random.Random) -> str:
    n = len(data)
    if n < 16:
        data.extend(rng.randbytes(16))
        return "grow"
    kind = rng.choice(
        ("flip", "flip", "bytes", "cut", "repeat", "swap", "zero", "huge32", "huge64", "insert")
    )
    i = rng.randrange(n)
    if kind == "flip":
        for _ in range(rng.randint(1, 8)):
            j = rng.randrange(n)
            data[j] ^= 1 << rng.randrange(8)
    elif kind == "bytes":
        k = min(rng.randint(1, 64), n - i)
        data[i : i + k] = rng.randbytes(k)
    elif kind == "cut":
        del data[rng.randrange(8, n) :]
    elif kind == "repeat":
        k = min(rng.randint(8, 4096), n - i)
        data[i:i] = data[i : i + k]
    elif kind == "swap":
        k = rng.randint(8, max(8, n // 8))
        a, b = sorted((rng.randrange(max(1, n - k)), rng.randrange(max(1, n - k))))
        if b - a >= k:
            data[a : a + k], data[b : b + k] = data[b : b + k], data[a : a + k]
    elif kind == "zero":
        k = min(rng.randint(1, 512), n - i)
        data[i : i + k] = bytes(k)
    elif kind == "huge32":
        j = min(i, n - 4)
        data[j : j + 4] = struct.pack("<I", rng.choice((0xFFFFFFFF, 0x7FFFFFFF, 0x40000000)))
    elif kind == "huge64":
        j = min(i, n - 8)
        v = rng.choice((0xFFFFFFFFFFFFFFFF, 1 << 40, 1 << 30, 1 << 62))
        data[j : j + 8] = struct.pack("<Q", v)
    else:
        data[i:i] = rng.randbytes(rng.randint(1, 256))
    return kind


def mutate_case(fmt: str, seed_path: Path, case_dir: Path, rng: random.Random) -> tuple[Path, str]:
    """A mutated copy of `seed_path` in `case_dir`; returns (path, what was done)."""
    if seed_path.is_dir():
        dst = case_dir / seed_path.name
        shutil.copytree(seed_path, dst)
        files = sorted(p for p in dst.iterdir() if p.is_file())
        target = rng.choice(files)
    else:
        dst = case_dir / seed_path.name
        shutil.copy(seed_path, dst)
        target = dst
    data = bytearray(target.read_bytes())
    kinds = [_mutate(data, rng) for _ in range(rng.randint(1, 3))]
    target.write_bytes(bytes(data))
    return dst, f"{target.name}:{'+'.join(kinds)}"


# -- readers ---------------------------------------------------------------------------------


def _read_source(path: Path) -> int:
    from safeland.recording.sources import DecodeError, open_source

    n = 0
    with open_source(path) as src:
        for msg in src.scan(lambda topic, msgtype: True):
            n += 1
            with contextlib.suppress(DecodeError):
                src.decode(msg)
    return n


def _read_flight(path: Path) -> int:
    from safeland.recording.reader import open_flight

    n = _read_source(path)
    with open_flight(path) as flight:
        n += sum(1 for _ in flight.frames())
    return n


def _read_autopilot(path: Path) -> int:
    from safeland.recording.autopilot_log import read_autopilot_log

    log = read_autopilot_log(path)
    return len(getattr(log, "messages", ()) or ())


READERS: dict[str, Callable[[Path], int]] = {
    "mcap": _read_source,
    "flight": _read_flight,
    "rosbag2": _read_source,
    "sqlite3": _read_source,
    "ros1": _read_source,
    "ulog": _read_autopilot,  # read_autopilot_log sniffs the format: each reader in turn
    "dataflash": _read_autopilot,
    "tlog": _read_autopilot,
}


def run_case(fmt: str, path: Path, limit_s: float) -> tuple[str, str, float]:
    """(outcome, detail, CPU seconds): outcome is read | refused | failure.

    The limit is on the case's CPU time (ITIMER_PROF), so a machine shared with other work does
    not turn a slow-but-finite case into a failure; a timeout a reader swallowed (a broad
    `except` turning it into a one-line refusal) still counts as one.
    """
    from safeland.core.errors import SafelandError

    fired: list[bool] = []

    def on_alarm(signum: int, frame: Any) -> None:
        fired.append(True)
        raise CaseTimeoutError(f"over {limit_s} s of CPU")

    old = signal.signal(signal.SIGPROF, on_alarm)
    signal.setitimer(signal.ITIMER_PROF, limit_s)
    t0 = time.process_time()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            READERS[fmt](path)
        outcome, detail = "read", ""
    except SafelandError as err:
        text = str(err)
        if "\n" in text or not text:
            outcome, detail = "failure", f"multi-line or empty error: {text!r}"
        else:
            outcome, detail = "refused", text[:200]
    except CaseTimeoutError as err:
        outcome, detail = "failure", f"timeout {err}"
    except (MemoryError, RecursionError) as err:
        outcome, detail = "failure", f"{type(err).__name__}"
    except Exception as err:
        tb = traceback.extract_tb(err.__traceback__)[-1]
        where = f"{Path(tb.filename).name}:{tb.lineno}"
        outcome, detail = "failure", f"{type(err).__name__} at {where}: {str(err)[:160]}"
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)
    if fired and outcome != "failure":
        outcome, detail = "failure", f"timeout (over {limit_s} s of CPU, swallowed by the reader)"
    return outcome, detail, time.process_time() - t0


def _rss_mib() -> float:
    """Peak RSS of this worker since exec (VmHWM; ru_maxrss would also keep the RSS of the
    test process it was forked from)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class _Watchdog:
    """Ends the worker (exit 3, one line naming the case) when a case runs past `wall_s` of
    wall time: a hang in C code that the CPU timer's signal cannot interrupt."""

    def __init__(self, wall_s: float) -> None:
        self.wall_s = wall_s
        self.case: tuple[int, str, str] | None = None
        self.since = 0.0
        self._lock = threading.Lock()
        threading.Thread(target=self._run, name="fuzz-watchdog", daemon=True).start()

    def arm(self, case: int, fmt: str, what: str) -> None:
        with self._lock:
            self.case, self.since = (case, fmt, what), time.monotonic()

    def disarm(self) -> None:
        with self._lock:
            self.case = None

    def _run(self) -> None:
        while True:
            time.sleep(1.0)
            with self._lock:
                if self.case is not None and time.monotonic() - self.since > self.wall_s:
                    case, fmt, what = self.case
                    print(
                        f"fuzz: case {case} ({fmt}, {what}) hung: over {self.wall_s:.0f} s wall",
                        file=sys.stderr,
                        flush=True,
                    )
                    os._exit(3)


def fuzz(
    cases: int,
    seed: int,
    limit_s: float,
    formats: set[str] | None = None,
    only: int | None = None,
    keep: Path | None = None,
    wall_limit_s: float = 300.0,
    parts: tuple[int, int] = (0, 1),
) -> dict[str, Any]:
    """Run `cases` cases; returns counts, failures (with the case number to replay), timings.

    `only`: run that one case of the sequence (to replay a failure); `keep`: copy its mutated
    file there. Cases cycle through the formats (a round: one case of each), then through each
    format's seeds, so each reader gets an equal share. `parts=(j, n)`: run only the rounds
    `round % n == j` (one of `n` workers side by side, each with every format in turn; a case's
    mutations do not depend on which worker runs it)."""
    rng_master = random.Random(seed)
    sqlite3.enable_callback_tracebacks(False)
    watchdog = _Watchdog(wall_limit_s)
    with tempfile.TemporaryDirectory(prefix="safeland-fuzz-") as tmp:
        work = Path(tmp)
        (work / "seeds").mkdir()
        seeds = [s for s in build_seeds(work / "seeds") if not formats or s[0] in formats]
        by_format: dict[str, list[tuple[str, Path]]] = {}
        for s in seeds:
            by_format.setdefault(s[0], []).append(s)
        formats_run = sorted(by_format)
        rss_start = _rss_mib()
        counts: dict[str, dict[str, int]] = {}
        cpu_s: dict[str, float] = {}
        failures: list[dict[str, Any]] = []
        slowest = slowest_wall = 0.0
        rss_rise = (0.0, -1)
        t_start = time.monotonic()
        for case in range(cases):
            rng = random.Random(rng_master.getrandbits(64))
            if only is not None and case != only:
                continue
            if (case // len(formats_run)) % parts[1] != parts[0]:  # every format in every part
                continue
            fmt = formats_run[case % len(formats_run)]
            of_fmt = by_format[fmt]
            fmt, seed_path = of_fmt[(case // len(formats_run)) % len(of_fmt)]
            case_dir = work / f"case{case}"
            case_dir.mkdir()
            path, what = mutate_case(fmt, seed_path, case_dir, rng)
            if keep is not None:
                (shutil.copytree if path.is_dir() else shutil.copy)(path, keep / path.name)
            rss0, t0 = _rss_mib(), time.monotonic()
            watchdog.arm(case, fmt, what)
            outcome, detail, secs = run_case(fmt, path, limit_s)
            watchdog.disarm()
            slowest_wall = max(slowest_wall, time.monotonic() - t0)
            if _rss_mib() - rss0 > rss_rise[0]:
                rss_rise = (_rss_mib() - rss0, case)
            slowest = max(slowest, secs)
            cpu_s[fmt] = cpu_s.get(fmt, 0.0) + secs
            c = counts.setdefault(fmt, {"read": 0, "refused": 0, "failure": 0})
            c[outcome] += 1
            if outcome == "failure":
                failures.append(
                    {
                        "case": case,
                        "format": fmt,
                        "seed": seed_path.name,
                        "mutation": what,
                        "detail": detail,
                    }
                )
            shutil.rmtree(case_dir, ignore_errors=True)
    return {
        "cases": sum(sum(c.values()) for c in counts.values()),
        "seed": seed,
        "seeds": len(seeds),
        "counts": counts,
        "cpu_s_per_format": {k: round(v, 2) for k, v in cpu_s.items()},
        "failures": failures,
        "slowest_case_cpu_s": round(slowest, 3),
        "slowest_case_wall_s": round(slowest_wall, 3),
        "wall_s": round(time.monotonic() - t_start, 1),
        "rss_after_seeds_mib": round(rss_start, 1),
        "peak_rss_mib": round(_rss_mib(), 1),
        "largest_rss_rise_mib": round(rss_rise[0], 1),
        "largest_rss_rise_case": rss_rise[1],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit-s", type=float, default=5.0, help="CPU time limit per case")
    ap.add_argument("--format", action="append", help="only these formats")
    ap.add_argument("--out", help="write the result as JSON")
    ap.add_argument("--only", type=int, help="run only this case number (replay a failure)")
    ap.add_argument("--keep", help="with --only: copy the mutated file into this folder")
    ap.add_argument("--part", default="0/1", help="J/N: one of N workers")
    args = ap.parse_args(argv)
    j, n = (int(x) for x in args.part.split("/"))
    result = fuzz(
        args.cases,
        args.seed,
        args.limit_s,
        set(args.format or ()),
        only=args.only,
        keep=Path(args.keep) if args.keep else None,
        parts=(j, n),
    )
    text = json.dumps(result, indent=1)
    if args.out:
        Path(args.out).write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
