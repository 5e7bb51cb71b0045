"""A minimal viser websocket client (no browser): what an attacker scripts.

viser 1.x frames: server -> client `[u64 raw size][u64 zstd size][zstd(msgpack {"messages":
[...]})]` then binary buffers; client -> server one msgpack dict with a "type" key per frame. viser
makes a client (and runs the page's per-client setup) on its first ViewerCameraMessage.
"""

from __future__ import annotations

import queue
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = f"viser-v{viser.__version__}"


def decode_frame(raw: bytes) -> list[dict[str, Any]]:
    """The messages of one server frame."""
    n_raw = int.from_bytes(raw[0:8], "little")
    n_z = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n_z], max_output_size=n_raw)
    return list(msgspec.msgpack.decode(inner).get("messages", ()))


class PageClient:
    """One websocket connection to a viser page, collecting the GUI elements it is sent."""

    def __init__(
        self,
        port: int,
        *,
        headers: dict[str, str] | None = None,
        url: str | None = None,
        ssl: Any = None,
    ) -> None:
        self.ws: ClientConnection = connect(
            url or f"ws://127.0.0.1:{port}",
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            additional_headers=headers or {},
            open_timeout=10,
            max_size=None,
            ssl=ssl,
        )
        self.elements: dict[str, dict[str, Any]] = {}  # uuid -> creation message
        self.updates: list[dict[str, Any]] = []
        #: every message received (type and fields; binary buffers as placeholders)
        self.messages: list[dict[str, Any]] = []
        self.bytes_received = 0
        self.ws.send(
            msgspec.msgpack.encode(
                {
                    "type": "ViewerCameraMessage",
                    "wxyz": [1.0, 0.0, 0.0, 0.0],
                    "position": [0.0, 0.0, 10.0],
                    "fov": 1.0,
                    "near": 0.01,
                    "far": 1000.0,
                    "image_height": 480,
                    "image_width": 640,
                    "look_at": [0.0, 0.0, 0.0],
                    "up_direction": [0.0, 0.0, 1.0],
                }
            )
        )

    def pump(self, seconds: float = 0.3) -> None:
        """Read what the server sends for a while."""
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return
            try:
                raw = self.ws.recv(timeout=left)
            except TimeoutError:
                return
            if not isinstance(raw, bytes):
                continue
            self.bytes_received += len(raw)
            for m in decode_frame(raw):
                self.messages.append(m)
                t = str(m.get("type", ""))
                if t.startswith("Gui") and t.endswith("Message") and "props" in m and "uuid" in m:
                    self.elements[str(m["uuid"])] = m
                elif t == "GuiUpdateMessage":
                    self.updates.append(m)

    def find(self, label: str) -> str:
        """The uuid of the element with this label (waits for it a little)."""
        for _ in range(20):
            for uuid, m in self.elements.items():
                if m.get("props", {}).get("label") == label:
                    return uuid
            self.pump(0.1)
        raise LookupError(f"no element labelled {label!r} (have {self.labels()})")

    def labels(self) -> list[str]:
        return [str(m.get("props", {}).get("label")) for m in self.elements.values()]

    def send_update(self, uuid: str, updates: dict[str, Any]) -> None:
        self.ws.send(
            msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})
        )

    def click(self, uuid: str) -> None:
        self.send_update(uuid, {"value": True})

    def close(self) -> None:
        self.ws.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FakeSource:
    """A demo-mode snapshot source with no flight: the page's controls and the command queue."""

    mode = "demo"

    def __init__(self) -> None:
        from webui.session import DemoSettings

        self.commands: queue.Queue[Any] = queue.Queue()
        self.settings = DemoSettings(scene="industrial")
        self._stop = threading.Event()

    def latest(self) -> Any:
        return None

    def wait_new(self, after_seq: int, timeout_s: float) -> Any:
        self._stop.wait(min(timeout_s, 0.05))
        return None

    def drain(self) -> list[Any]:
        out = []
        while True:
            try:
                out.append(self.commands.get_nowait())
            except queue.Empty:
                return out


@contextmanager
def station(gate: Any, **kw: Any) -> Iterator[tuple[Any, FakeSource]]:
    """A GroundStation on a free loopback port with a fake demo source; stopped afterwards."""
    from webui.app import GroundStation

    src = FakeSource()
    port = kw.pop("upstream_port", None) or free_port()
    st = GroundStation(
        src,
        gate,
        host="127.0.0.1",
        port=port,
        demo_choices={"segmenter": ("truth", "noisy"), "scene": ("industrial", "urban")},
        **kw,
    )
    try:
        yield st, src
    finally:
        st.stop()
