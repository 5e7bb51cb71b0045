"""The review server over its websocket, as a scripted client (no browser) sends it: a client
that disconnects mid-upload leaves nothing in DIR and the server keeps serving; a client that sends
more than it declared is cut off; with a token, uploads need it; a campaign's RESULTS.json opens its
report, a recording its replay page (with a link back to the library), and the fleet report."""

from __future__ import annotations

import html
import shutil
import time
import urllib.request
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import zstandard

from tests.conftest import REPO
from tests.integration.security.viser_client import PageClient
from webui.library import LibraryApp, build_library
from webui.library_store import TMP_DIR, UPLOAD_DIR

pytestmark = pytest.mark.timeout(300)
PART = 512 * 1024  # what the page's upload button sends per part
TOKEN = "a-long-enough-token"


def _wait(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _decode(raw: bytes) -> list[dict[str, Any]]:
    """One server frame's messages with their numpy buffers in place (`viser.infra._infra`'s
    layout: sizes, zstd msgpack, then the raw buffers, each 8-byte aligned)."""
    n_raw, n_z = int.from_bytes(raw[0:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n_z], max_output_size=n_raw)
    doc = msgspec.msgpack.decode(inner)
    bufs, off = [], 16 + n_z
    for n in doc.get("binaryBufferLengths", ()):
        off += (8 - off % 8) % 8
        bufs.append(raw[off : off + n])
        off += n

    def fill(v: Any) -> Any:
        if isinstance(v, dict) and "__binary_index" in v and "dtype" in v:
            return np.frombuffer(bufs[v["__binary_index"]], dtype=np.dtype(v["dtype"]))
        if isinstance(v, dict):
            return {k: fill(x) for k, x in v.items()}
        if isinstance(v, list):
            return [fill(x) for x in v]
        return v

    return [fill(m) for m in doc.get("messages", ())]


class Page:
    """A scripted browser on the library page: its elements and the latest content of each."""

    def __init__(self, app: LibraryApp) -> None:
        self.c = PageClient(app.port)
        self.c.find("Upload a flight")
        self.scene: dict[str, dict[str, Any]] = {}  # node name -> its latest message

    def pump(self, seconds: float = 0.05) -> None:
        """Read what the server sends, keeping scene messages too (PageClient keeps GUI ones)."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                raw = self.c.ws.recv(timeout=left)
            except TimeoutError:
                return
            if not isinstance(raw, bytes):
                continue
            for m in _decode(raw):
                t = str(m.get("type", ""))
                if t.startswith("Gui") and t.endswith("Message") and "props" in m and "uuid" in m:
                    self.c.elements[str(m["uuid"])] = m
                elif t == "GuiUpdateMessage":
                    self.c.updates.append(m)
                elif t == "LineSegmentsMessage":
                    self.scene[str(m["name"])] = m

    def html(self, marker: str) -> str:
        """The latest content of the HTML element whose first content held `marker`."""
        self.pump()
        for uid, m in self.c.elements.items():
            first = str(m.get("props", {}).get("content", ""))
            if marker in first:
                latest = first
                for u in self.c.updates:
                    if u.get("uuid") == uid and "content" in u.get("updates", {}):
                        latest = str(u["updates"]["content"])
                return latest
        raise LookupError(marker)

    def wait_html(self, marker: str, has: str, timeout_s: float = 60) -> str:
        """Wait until that element's content holds `has`; returns that content."""
        seen = [""]

        def holds() -> bool:
            seen[0] = self.html(marker)
            return has in seen[0]

        _wait(holds, timeout_s, f"{has!r} in {marker}")
        return seen[0]

    def send(self, msg: dict[str, Any]) -> None:
        self.c.ws.send(msgspec.msgpack.encode(msg))

    def start_upload(self, name: str, size: int, parts: int) -> str:
        tid = uuid.uuid4().hex
        self.send({"type": "FileTransferStartUpload", "source_component_uuid":
                   self.c.find("Upload a flight"), "transfer_uuid": tid, "filename": name,
                   "mime_type": "application/octet-stream", "part_count": parts,
                   "size_bytes": size})  # fmt: skip
        return tid

    def part(self, tid: str, i: int, content: bytes) -> None:
        self.send({"type": "FileTransferPart", "source_component_uuid":
                   self.c.find("Upload a flight"), "transfer_uuid": tid, "part_index": i,
                   "content": content})  # fmt: skip

    def upload(self, name: str, data: bytes) -> None:
        chunks = [data[i : i + PART] for i in range(0, len(data), PART)]
        tid = self.start_upload(name, len(data), len(chunks))
        for i, ch in enumerate(chunks):
            self.part(tid, i, ch)

    def choose(self, label: str, value: str) -> None:
        """Pick `value` in the dropdown `label` (a folder may share the label)."""
        self.c.pump(0.1)
        [uid] = [u for u, m in self.c.elements.items() if m["type"] == "GuiDropdownMessage"
                 and m["props"].get("label") == label]  # fmt: skip
        _wait(lambda: value in self._options(uid), 10, f"{value!r} among the choices")
        self.c.send_update(uid, {"value": value})

    def _options(self, uid: str) -> list[str]:
        self.pump()
        opts = list(self.c.elements[uid]["props"].get("options", ()))
        for u in self.c.updates:
            if u.get("uuid") == uid and "options" in u.get("updates", {}):
                opts = list(u["updates"]["options"])
        return [str(o) for o in opts]

    def click(self, label: str) -> None:
        self.c.click(self.c.find(label))


def _contents(d: Path) -> list[str]:
    """What DIR holds besides the index."""
    return sorted(
        p.relative_to(d).as_posix()
        for p in d.rglob("*")
        if p.is_file() and not p.name.startswith(".safeland-library")
    )


@pytest.fixture
def lib(tmp_path: Path) -> Iterator[Callable[..., LibraryApp]]:
    apps: list[LibraryApp] = []

    def start(**kw: Any) -> LibraryApp:
        d = tmp_path / f"lib{len(apps)}"
        d.mkdir()
        for name in kw.pop("files", ()):
            shutil.copy(name, d / Path(name).name)
        app = build_library(d, port=0, rescan_s=0, **kw)
        apps.append(app)
        _wait(lambda: not app._scanner.is_alive(), 120, "the first scan")
        return app

    try:
        yield start
    finally:
        for a in apps:
            a.stop()


def _get(url: str) -> int:
    with urllib.request.urlopen(url, timeout=10) as r:
        return int(r.status)


def test_a_client_that_leaves_mid_upload_leaves_nothing_and_the_server_keeps_serving(
    lib: Callable[..., LibraryApp], shared_dir: Path
) -> None:
    app = lib()
    d = app.index.root
    data = (shared_dir / "data/logs/ardupilot_vtol.tlog").read_bytes()
    assert len(data) > PART  # two parts: the first is sent, then the tab is closed
    p = Page(app)
    tid = p.start_upload("vtol.tlog", len(data), 2)
    p.part(tid, 0, data[:PART])
    p.wait_html("sl-upload-status", "receiving 1.0 MB")
    p.c.close()
    _wait(lambda: not app._views, 10, "the server to see the client go")
    assert _contents(d) == [] and not (d / UPLOAD_DIR).exists()
    assert _get(app.url) == 200 and app.index.summaries() == []

    # the next client's upload of the same file goes through, whole
    q = Page(app)
    q.upload("vtol.tlog", data)
    status = q.wait_html("sl-upload-status", "stored as")
    assert "vtol.tlog: stored as uploads/" in status and "(tlog)" in status
    [stored] = _contents(d)
    assert (d / stored).read_bytes() == data and not any((d / TMP_DIR).iterdir())
    q.c.close()


def test_a_client_that_sends_more_than_it_declared_is_cut_off(
    lib: Callable[..., LibraryApp], shared_dir: Path
) -> None:
    app = lib(max_upload_mb=2)
    p = Page(app)
    tid = p.start_upload("small.tlog", 1000, 3)
    p.part(tid, 0, b"\xfe" * PART)
    status = p.wait_html("sl-upload-status", "data-state='refused'")
    assert f"small.tlog: sent {PART} bytes, more than the 1000 it declared" in status
    p.part(tid, 1, b"\xfe" * PART)  # the rest of the transfer is ignored
    p.part(tid, 2, b"\xfe" * 10)
    p.c.pump(0.5)
    assert _contents(app.index.root) == [] and app.index.summaries() == []
    # over the limit by its declared size: refused at the start, its parts never buffered
    big = (shared_dir / "data/logs/arducopter_log171.bin").read_bytes()[:2_500_000]
    tid = p.start_upload("big.bin", len(big), 5)
    status = html.unescape(p.wait_html("sl-upload-status", "big.bin"))
    assert status.endswith("big.bin: 2.5 MB is over this server's upload limit of 2 MB "
                           "(--max-upload-mb); nothing was stored</div>")  # fmt: skip
    n_updates = len(p.c.updates)
    for i in range(5):
        p.part(tid, i, big[i * PART : (i + 1) * PART])
    p.c.pump(1.0)
    assert html.unescape(p.html("sl-upload-status")) == status  # no part was taken in
    assert not any("ardupilot" in str(u) or "checking" in str(u) for u in p.c.updates[n_updates:])
    assert _contents(app.index.root) == []
    # the same connection can still upload a real file
    p.upload("bin.bin", (shared_dir / "data/logs/ardupilot_pymavlink_test.bin").read_bytes())
    assert "stored as uploads/" in p.wait_html("sl-upload-status", "data-state='ok'")
    p.c.close()


def test_with_a_token_uploads_need_it(lib: Callable[..., LibraryApp], shared_dir: Path) -> None:
    app = lib(upload_token=TOKEN)
    d = app.index.root
    data = (shared_dir / "data/logs/px4_sample_log_small.ulg").read_bytes()
    p = Page(app)
    p.upload("px4.ulg", data)
    status = p.wait_html("sl-upload-status", "data-state='refused'")
    assert "px4.ulg: uploads on this server need the upload token" in status
    p.c.send_update(p.c.find("Upload token"), {"value": TOKEN[:-1] + "X"})
    p.c.pump(0.3)
    p.upload("px4.ulg", data)
    _wait(lambda: p.html("sl-upload-status").count("need the upload token") == 1, 10, "refusal")
    p.c.pump(0.5)
    assert _contents(d) == []

    p.c.send_update(p.c.find("Upload token"), {"value": TOKEN})
    p.wait_html("sl-upload-status", "token accepted")
    p.upload("px4.ulg", data)
    assert "px4.ulg: stored as uploads/" in p.wait_html("sl-upload-status", "stored as")
    assert len(_contents(d)) == 1
    # another browser has not typed it: its uploads are still refused
    q = Page(app)
    q.upload("px4.ulg", data)
    assert "need the upload token" in q.wait_html("sl-upload-status", "data-state='refused'")
    assert len(_contents(d)) == 1
    p.c.close()
    q.c.close()


def test_open_a_campaign_a_recording_and_the_fleet_report(
    lib: Callable[..., LibraryApp],
) -> None:
    app = lib(files=[REPO / "tests/unit/analysis/data/truth_excerpt_results.json",
                     REPO / "replays/clean_landing.mcap"])  # fmt: skip
    p = Page(app)
    p.wait_html("sl-library", "data-total='2'")
    p.choose("Flight", "truth_excerpt_results.json")
    p.click("Open")
    view = p.wait_html("sl-view", "data-kind='campaign'")
    assert "iframe" in view and "srcdoc" in view and "success" in view.lower()
    p.click("Back to library")
    _wait(lambda: "data-kind" not in p.html("sl-view"), 10, "back to the library")

    p.choose("Flight", "clean_landing.mcap")
    p.click("Open")
    view = p.wait_html("sl-view", "data-kind='replay'", 120)
    url = view.split("href='")[1].split("'")[0]
    assert url.startswith("http://127.0.0.1:") and url != app.url and _get(url) == 200
    child = PageClient(int(url.rsplit(":", 1)[1].strip("/")))
    try:
        child.pump(1.0)
        contents = [str(m["props"].get("_markdown", "")) for m in child.elements.values()]
        backs = [c for c in contents if "Back to the library" in c]
        assert backs == [f"[← Back to the library]({app.url})"]
    finally:
        child.close()

    p.click("Back to library")
    p.click("Fleet report")
    view = p.wait_html("sl-view", "data-kind='fleet'")
    assert "clean_landing.mcap" in view and "truth_excerpt_results.json" in view
    p.c.close()


def test_compare_overlays_the_tracks_at_the_alignment_point(
    lib: Callable[..., LibraryApp], shared_dir: Path
) -> None:
    app = lib(files=[REPO / "replays/clean_landing.mcap", REPO / "replays/pause_resume.mcap",
                     shared_dir / "data/logs/ardupilot_vtol.tlog"])  # fmt: skip
    p = Page(app)
    p.wait_html("sl-library", "data-total='3'")
    p.choose("Flight", "clean_landing.mcap")
    p.click("Compare")  # one flight is not a comparison
    assert "choose two or more" in p.wait_html("sl-flight-status", "data-state='refused'")
    for name in ("clean_landing.mcap", "pause_resume.mcap", "ardupilot_vtol.tlog"):
        p.choose("Flight", name)
        p.click("Add to compare")
    p.choose("Align on", "touchdown")
    p.click("Compare")
    view = p.wait_html("sl-view", "data-kind='compare'", 120)
    assert "data-n='3'" in view and "Tracks from above, touchdown at 0, 0" in view
    assert "Descent profiles, aligned on touchdown" in view
    _wait(lambda: {"/compare/0", "/compare/1", "/compare/2"} <= set(p.scene), 30, "the tracks")
    for i in range(3):
        seg = np.asarray(p.scene[f"/compare/{i}"]["props"]["points"]).reshape(-1, 2, 3)
        assert len(seg) > 10
        # each flight's touchdown is at the origin: the recordings end there (unaligned: 8.5 m
        # from their start), the tlog passes through it (unaligned: never within 23 m of home)
        end = seg[-1, 1, :2] if i < 2 else seg[np.hypot(seg[:, 1, 0], seg[:, 1, 1]).argmin(), 1, :2]
        assert float(np.hypot(*end)) < 1.0, (i, end)
    assert "3 flights compared, aligned on touchdown" in p.html("sl-flight-status")
    p.click("Clear compare")
    _wait(lambda: "data-kind" not in p.html("sl-view"), 10, "back to the library")
    p.c.close()


def test_two_browsers_upload_at_once(lib: Callable[..., LibraryApp], shared_dir: Path) -> None:
    app = lib()
    d = app.index.root
    logs = shared_dir / "data/logs"
    a, b = (
        (logs / "arducopter_log171.bin").read_bytes(),
        (logs / "ardupilot_vtol.tlog").read_bytes(),
    )
    p, q = Page(app), Page(app)
    # interleave the two transfers part by part, as two tabs sending at once do
    ca = [a[i : i + PART] for i in range(0, len(a), PART)]
    cb = [b[i : i + PART] for i in range(0, len(b), PART)]
    ta = p.start_upload("../../a.bin", len(a), len(ca))
    tb = q.start_upload("b;rm -rf.tlog", len(b), len(cb))
    for i in range(max(len(ca), len(cb))):
        if i < len(ca):
            p.part(ta, i, ca[i])
        if i < len(cb):
            q.part(tb, i, cb[i])
    sa = p.wait_html("sl-upload-status", "stored as", 120)
    sb = q.wait_html("sl-upload-status", "stored as", 120)
    assert "a.bin: stored as uploads/" in sa and "(dataflash)" in sa
    assert "b_rm -rf.tlog: stored as uploads/" in sb and "(tlog)" in sb
    stored = _contents(d)
    assert len(stored) == 2 and all(s.startswith(f"{UPLOAD_DIR}/") for s in stored)
    assert sorted((d / s).read_bytes() for s in stored) == sorted([a, b])
    assert not any((d / TMP_DIR).iterdir())
    # each browser's table lists both
    for page in (p, q):
        page.wait_html("sl-library", "data-total='2'", 30)
    p.c.close()
    q.c.close()


def test_behind_a_proxy_pages_on_their_own_port_are_not_offered(
    lib: Callable[..., LibraryApp],
) -> None:
    from webui.network import NetworkPolicy, default_policy, set_default_policy

    before = default_policy()
    set_default_policy(NetworkPolicy(behind_proxy=True))
    try:
        app = lib(upload_token=TOKEN, files=[REPO / "replays/clean_landing.mcap",
                  REPO / "tests/unit/analysis/data/truth_excerpt_results.json"])  # fmt: skip
    finally:
        set_default_policy(before)
    p = Page(app)
    p.wait_html("sl-library", "data-total='2'")
    p.choose("Flight", "clean_landing.mcap")
    p.click("Open")
    status = p.wait_html("sl-flight-status", "data-state='refused'")
    assert "clean_landing.mcap: the replay page opens on a port of its own" in status
    assert f"safeland replay {app.index.root / 'clean_landing.mcap'}" in status
    assert "data-kind" not in p.html("sl-view") and len(app._children) == 0
    p.choose("Flight", "truth_excerpt_results.json")  # served in place: still opens
    p.click("Open")
    p.wait_html("sl-view", "data-kind='campaign'")
    p.c.close()
