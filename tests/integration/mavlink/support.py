"""Helpers for the MAVLink tests: free ports, processes that always stop, recorded events."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

SAFELAND = [sys.executable, "-m", "safeland"]


def free_udp_port() -> int:
    """A UDP port free on 127.0.0.1 right now (chosen by the kernel)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Proc:
    """A subprocess in its own session whose output goes to a file; `stop()` always ends it."""

    def __init__(self, args: list[str], log: Path, *, cwd: Path | None = None) -> None:
        self.args = args
        self.log = log
        self._fh = open(log, "wb")  # noqa: SIM115 - closed in stop()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen(
            args,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=cwd,
            env=env,
        )

    def wait(self, timeout: float) -> int | None:
        """Exit code, or None if still running after `timeout`."""
        try:
            return self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self) -> None:
        """SIGTERM the process group, then SIGKILL after 5 s."""
        if self.popen.poll() is None:
            with suppress(ProcessLookupError):
                os.killpg(self.popen.pid, signal.SIGTERM)
            try:
                self.popen.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=5)
        self._fh.close()

    def output(self) -> str:
        """Everything it printed so far."""
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text(errors="replace")


class Procs:
    """Starts processes for one test and stops every one of them at teardown."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[Proc] = []

    def start(self, args: list[str], name: str, *, cwd: Path | None = None) -> Proc:
        p = Proc(args, self.tmp / f"{name}.log", cwd=cwd)
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop()


@contextmanager
def background(target: Callable[[threading.Event], Any]) -> Iterator[threading.Event]:
    """Run `target(stop)` in a thread; always stop and join it."""
    stop = threading.Event()
    t = threading.Thread(target=target, args=(stop,), daemon=True)
    t.start()
    try:
        yield stop
    finally:
        stop.set()
        t.join(timeout=5)


def wait_for(cond: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    """Poll `cond` until true or timeout."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(period_s)
    return bool(cond())


def read_events(path: Path) -> list[dict[str, Any]]:
    """The JSON payloads of `/safeland/events` in an MCAP recording, in log-time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: list[dict[str, Any]] = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, _channel, message, ros in reader.iter_decoded_messages(
            topics=["/safeland/events"]
        ):
            ev = json.loads(ros.data)
            ev["_log_time_ns"] = message.log_time
            out.append(ev)
    return out
