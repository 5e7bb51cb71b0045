"""`safeland serve`: the review server. A library of every flight under DIR in the browser.

- **Library**: the index of `safeland.analysis.library` as a table (sort by any column, filter by
  outcome), rescanned in the background, so files dropped into DIR show up.
- **Upload** (viser's upload button): the content is sniffed and read with the same readers as
  `safeland report`; a bad file is refused with their one-line message and not stored; a good one
  is written to a hidden temp file, checked, then renamed to `DIR/uploads/<generated name>`
  (never a name or path from the client), so nothing half-written is ever listed. The size limit
  (`--max-upload-mb`) is checked on the transfer's declared size before a byte is buffered and
  again on what arrived. Uploads need the token (`--upload-token` / SAFELAND_UPLOAD_TOKEN) when
  one is set, and one must be set on a non-loopback host.
- **Open**: a recording opens today's replay page, an autopilot log the telemetry review page
  (each served beside this one on a free port, with a link back to the library); a campaign's
  RESULTS.json opens its report here, in a window closed by one click.
- **Compare** two or more flights: tracks overlaid in the 3D view, descent profiles and latency
  tables side by side, aligned on touchdown or on the first intervention.
- **Fleet report**: the report of `safeland report DIR` in a window.

Every control is built per browser (viser's client GUI), so one reviewer's sorting, selection
and token never reach another's page.
"""

from __future__ import annotations

import contextlib
import hmac
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from html import escape
from pathlib import Path
from typing import Any

import numpy as np
import viser

from safeland.analysis.library import FlightIndex, FlightTrack, flight_track
from safeland.core.errors import ConfigError, SafelandError
from webui.library_store import UploadResult, UploadStore, check_upload_host, safe_display_name
from webui.library_views import (
    ALIGN_CHOICES,
    COLORS,
    SORT_KEYS,
    aligned_xyz,
    compare_html,
    drop_zone_html,
    iframe,
    library_table_html,
    sort_flights,
)

__all__ = ["LibraryApp", "build_library"]

#: child pages (replay, telemetry review) kept open at once; the oldest is stopped beyond
_MAX_CHILD_PAGES = 3
#: formats whose page is the telemetry review (the others replay)
_LOG_FORMATS = ("ulog", "dataflash", "dataflash_text", "tlog")

# -- the server ---------------------------------------------------------------------------------


@dataclass
class _Child:
    """A page served beside the library (a replay or a telemetry review)."""

    rel: str
    url: str
    app: Any


@dataclass
class _ClientView:
    """One browser's controls and what it has chosen."""

    client: Any
    authorised: bool
    handles: dict[str, Any] = field(default_factory=dict)
    compare: list[str] = field(default_factory=list)
    modal: Any = None
    lock: threading.RLock = field(default_factory=threading.RLock)


class LibraryApp:
    """The review server: the library page, uploads, child pages.

    Args:
        data_dir: DIR (created when missing).
        host, port: where to serve (port 0: any free port).
        max_upload_mb: the upload size limit.
        upload_token: required for uploads when set (must be set on a non-loopback host).
        rescan_s: how often DIR is rescanned for files copied in (0: only on request).
    """

    def __init__(
        self,
        data_dir: str | Path,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        max_upload_mb: float = 512,
        upload_token: str = "",
        rescan_s: float = 30.0,
        log: Callable[[str], None] | None = None,
    ) -> None:
        from webui import guard
        from webui.app import check_network_bind, check_port_free, is_loopback
        from webui.network import default_policy, serving

        if not 0 < max_upload_mb <= 1_000_000:
            raise ConfigError(f"--max-upload-mb: must be in (0, 1000000], got {max_upload_mb}")
        policy = default_policy()
        check_upload_host(host, upload_token, behind_proxy=policy.behind_proxy)
        if not is_loopback(host):
            check_network_bind(host, behind_proxy=policy.behind_proxy)
        root = Path(data_dir)
        try:
            root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigError(f"--data {root}: cannot create ({err.strerror or err})") from err
        check_port_free(host, port)
        self.host = host
        self.behind_proxy = policy.behind_proxy
        self.token = upload_token
        self.log = log or (lambda line: None)
        self.index = FlightIndex(root)
        self.store = UploadStore(self.index, max_bytes=int(max_upload_mb * 1e6))
        self.store.clean_tmp()
        self._scan_lock = threading.Lock()
        self._stop = threading.Event()
        self._views: dict[int, _ClientView] = {}
        self._views_lock = threading.Lock()
        self._children: dict[str, _Child] = {}
        self._children_lock = threading.Lock()
        self.scanning = False
        self.scan_error = ""
        guard.install()
        with serving(policy, host):
            self.server = viser.ViserServer(host=host, port=port, label="SafeLand", verbose=False)
        if port and self.server.get_port() != port:
            self.server.stop()
            raise ConfigError(f"--port {port}: in use (another process took it); pick another")
        self.server.gui.configure_theme(control_width="large", dark_mode=False)
        self.server.initial_camera.position = (-40.0, -40.0, 40.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self.rescan_s = rescan_s
        self._scanner = threading.Thread(target=self._scan_loop, name="library-scan", daemon=True)
        self._scanner.start()

    # -- serving ------------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        return f"http://{self._public_host()}:{self.port}/"

    def _public_host(self) -> str:
        h = self.host
        if h in ("0.0.0.0", "::", ""):
            return "localhost"
        return f"[{h}]" if ":" in h else h

    @property
    def station(self) -> LibraryApp:  # what `webui.demo.serve_forever` reads the URL from
        return self

    def stop(self) -> None:
        """Stop the scanner, the child pages and the server."""
        self._stop.set()
        with self._children_lock:
            children = list(self._children.values())
            self._children.clear()
        for c in children:
            with contextlib.suppress(Exception):
                c.app.stop()
        self.server.stop()

    # -- the index ----------------------------------------------------------------------------
    def rescan(self) -> None:
        """Bring the index up to date (one scan at a time in this process) and redraw."""
        with self._scan_lock:
            self.scanning = True
            try:
                ch = self.index.update(workers=1)
                self.scan_error = ""
                if ch.read or ch.removed:
                    self.log(
                        f"safeland: library: {len(ch.added)} new, {len(ch.changed)} changed, "
                        f"{len(ch.removed)} removed, {ch.unchanged} unchanged"
                    )
            except SafelandError as err:
                self.scan_error = str(err)
            finally:
                self.scanning = False
        self.redraw_all()

    def _scan_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.rescan()
            except Exception as err:  # the server keeps serving whatever the folder holds
                self.scan_error = f"{type(err).__name__}: {err}"
            if self.rescan_s <= 0 or self._stop.wait(self.rescan_s):
                return

    # -- per client ---------------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        view = _ClientView(client, authorised=not self.token)
        with self._views_lock:
            self._views[client.client_id] = view
        try:
            self._build(view)
        except Exception as err:  # a client that left while its page was built
            self.log(f"safeland: library: client {client.client_id}: {err}")

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            self._views.pop(client.client_id, None)

    def _build(self, v: _ClientView) -> None:
        from viser import _messages

        gui, h = v.client.gui, v.handles
        gui.configure_theme(control_width="large", dark_mode=False)
        h["back"] = gui.add_button("Back to library", visible=False, order=-10)
        h["title"] = gui.add_markdown("**SafeLand flight library**")
        h["view"] = gui.add_html("<div id='sl-view'></div>", visible=False, order=-9)
        h["upload_folder"] = gui.add_folder("Upload")
        with h["upload_folder"]:
            if self.token:
                h["token"] = gui.add_text("Upload token", initial_value="")
            h["drop"] = gui.add_html(drop_zone_html())
            h["upload"] = gui.add_upload_button("Upload a flight", icon=viser.Icon.UPLOAD)
            h["upload_status"] = gui.add_html(self._status_html("", "idle"))
        h["library_folder"] = gui.add_folder("Library")
        with h["library_folder"]:
            h["sort"] = gui.add_dropdown("Sort by", tuple(SORT_KEYS), initial_value="needs a look")
            h["desc"] = gui.add_checkbox("Descending", initial_value=True)
            h["outcome"] = gui.add_dropdown("Outcome", ("all",), initial_value="all")
            h["table"] = gui.add_html(self._table_for(v))
            h["rescan"] = gui.add_button("Rescan folder")
            h["fleet"] = gui.add_button("Fleet report")
        with gui.add_folder("Flight"):
            h["flight"] = gui.add_dropdown("Flight", ("-",), initial_value="-")
            h["open"] = gui.add_button("Open")
            h["add"] = gui.add_button("Add to compare")
            h["align"] = gui.add_dropdown("Align on", ALIGN_CHOICES, initial_value="touchdown")
            h["compare_list"] = gui.add_markdown("Compare: none chosen")
            h["compare"] = gui.add_button("Compare")
            h["clear"] = gui.add_button("Clear compare")
            h["flight_status"] = gui.add_html(self._status_html("", "idle", "sl-flight-status"))
        self._refresh_choices(v)

        for key in ("sort", "desc", "outcome"):
            h[key].on_update(lambda _e, v=v: self.redraw(v))
        h["rescan"].on_click(lambda _e: threading.Thread(target=self.rescan, daemon=True).start())
        h["fleet"].on_click(lambda _e, v=v: self._show_fleet(v))
        h["open"].on_click(lambda _e, v=v: self._open(v, str(h["flight"].value)))
        h["add"].on_click(lambda _e, v=v: self._add_compare(v, str(h["flight"].value)))
        h["clear"].on_click(lambda _e, v=v: self._clear_compare(v))
        h["compare"].on_click(lambda _e, v=v: self._compare(v))
        h["back"].on_click(lambda _e, v=v: self._back(v))
        if "token" in h:
            h["token"].on_update(lambda _e, v=v: self._check_token(v))
        h["upload"].on_upload(lambda _e, v=v: self._on_upload(v))
        # the declared size is known before a byte is buffered: refuse there
        iface = v.client.gui._websock_interface
        iface.register_handler(
            _messages.FileTransferStartUpload, lambda cid, msg, v=v: self._on_transfer(v, msg)
        )
        # a client that sends more than it declared (or than the limit) is cut off at that part
        iface.register_handler(
            _messages.FileTransferPart, lambda cid, msg, v=v: self._on_part(v, msg)
        )

    @staticmethod
    def _status_html(text: str, state: str, el: str = "sl-upload-status") -> str:
        color = {"ok": "#1a7f37", "refused": "#cf222e", "busy": "#9a6700"}.get(state, "#555")
        return (
            f"<div id='{el}' data-state='{state}' style='font-size:12px;color:{color};"
            f"word-break:break-word'>{escape(text)}</div>"
        )

    def _set_status(self, v: _ClientView, text: str, state: str) -> None:
        with contextlib.suppress(Exception):
            v.handles["upload_status"].content = self._status_html(text, state)

    def _flight_status(self, v: _ClientView, text: str, state: str) -> None:
        with contextlib.suppress(Exception):
            v.handles["flight_status"].content = self._status_html(text, state, "sl-flight-status")

    def _check_token(self, v: _ClientView) -> None:
        given = str(v.handles["token"].value)
        v.authorised = bool(self.token) and hmac.compare_digest(given.encode(), self.token.encode())
        self._set_status(
            v, "token accepted" if v.authorised else "", "ok" if v.authorised else "idle"
        )

    def _on_transfer(self, v: _ClientView, msg: Any) -> None:
        """A transfer starts: refuse it before any part is buffered when too big or unauthorised."""
        display = safe_display_name(str(msg.filename))
        why = self.store.too_big(int(msg.size_bytes), display)
        if not why and not v.authorised:
            why = f"{display}: uploads on this server need the upload token (type it above first)"
        if why:
            v.client.gui._current_file_upload_states.pop(msg.transfer_uuid, None)
            self._set_status(v, why, "refused")
            self.log(f"safeland: upload refused: {why}")
        elif int(msg.size_bytes) > 0:  # an empty file is finished (and refused) at once
            self._set_status(v, f"{display}: receiving {int(msg.size_bytes) / 1e6:.1f} MB", "busy")

    def _on_part(self, v: _ClientView, msg: Any) -> None:
        """A part arrived (viser buffered it): drop the transfer once it holds more bytes than it
        declared or than the limit, so a lying client cannot fill the server's memory."""
        states = v.client.gui._current_file_upload_states
        st = states.get(msg.transfer_uuid)
        if st is None:
            return
        got = int(st["transferred_bytes"])
        if got <= min(int(st["total_bytes"]), self.store.max_bytes):
            return
        states.pop(msg.transfer_uuid, None)
        display = safe_display_name(str(st["filename"]))
        why = (
            f"{display}: sent {got} bytes, more than the {int(st['total_bytes'])} it declared "
            "(or the upload limit); nothing was stored"
        )
        self._set_status(v, why, "refused")
        self.log(f"safeland: upload refused: {why}")

    def _on_upload(self, v: _ClientView) -> None:
        f = v.handles["upload"].value
        if not v.authorised:
            self._set_status(v, "uploads on this server need the upload token", "refused")
            return
        self._set_status(v, f"{safe_display_name(f.name)}: checking", "busy")
        try:
            r = self.store.accept(f.name, f.content)
        except Exception as err:  # never let one upload take the server down
            r = UploadResult(False, f"{safe_display_name(f.name)}: {type(err).__name__}: {err}")
        self.log(f"safeland: upload {'stored' if r.ok else 'refused'}: {r.message}")
        self._set_status(v, r.message, "ok" if r.ok else "refused")
        self.redraw_all()
        if r.ok:  # the uploaded flight is the one to open or compare next
            with contextlib.suppress(Exception), v.lock:
                v.handles["flight"].value = r.rel

    # -- drawing ------------------------------------------------------------------------------
    def _table_for(self, v: _ClientView) -> str:
        flights = self.index.summaries()
        h = v.handles
        key = str(h["sort"].value) if "sort" in h else "needs a look"
        desc = bool(h["desc"].value) if "desc" in h else True
        outcome = str(h["outcome"].value) if "outcome" in h else "all"
        rows = sort_flights(flights, key, descending=desc, outcome=outcome)
        note = " (indexing...)" if self.scanning else ""
        if self.scan_error:
            note += f" (index: {self.scan_error})"
        return library_table_html(rows, total=len(flights)) + (
            f"<div style='font-size:11px;color:#666'>{escape(note)}</div>" if note else ""
        )

    def _refresh_choices(self, v: _ClientView) -> None:
        flights = self.index.summaries()
        names = tuple(f.name for f in flights if f.status == "ok") or ("-",)
        outcomes = ("all", *sorted({f.outcome for f in flights if f.status == "ok"}), "refused")
        h = v.handles
        with v.lock:
            if tuple(h["flight"].options) != names:
                cur = h["flight"].value
                h["flight"].options = names
                if cur in names:
                    h["flight"].value = cur
            if tuple(h["outcome"].options) != outcomes:
                cur = h["outcome"].value
                h["outcome"].options = outcomes
                h["outcome"].value = cur if cur in outcomes else "all"

    def redraw(self, v: _ClientView) -> None:
        """Redraw one browser's table and choices."""
        with contextlib.suppress(Exception):  # a client that just left
            self._refresh_choices(v)
            v.handles["table"].content = self._table_for(v)

    def redraw_all(self) -> None:
        with self._views_lock:
            views = list(self._views.values())
        for v in views:
            self.redraw(v)

    def _show(self, v: _ClientView, html: str) -> None:
        """Show a page in place of the library; Back to library restores it in one click."""
        h = v.handles
        with v.lock:
            h["view"].content = html
            h["view"].visible = True
            h["back"].visible = True
            h["upload_folder"].visible = False
            h["library_folder"].visible = False

    def _back(self, v: _ClientView) -> None:
        h = v.handles
        with v.lock:
            h["view"].visible = False
            h["view"].content = "<div id='sl-view'></div>"
            h["back"].visible = False
            h["upload_folder"].visible = True
            h["library_folder"].visible = True

    # -- open, compare, fleet -----------------------------------------------------------------
    def _open(self, v: _ClientView, rel: str) -> None:
        s = self.index.get(rel)
        if s is None or s.status != "ok":
            self._flight_status(v, f"{rel}: not in the library", "refused")
            return
        path = self.index.root / rel
        self._flight_status(v, f"{rel}: opening...", "busy")
        try:
            if s.format == "results":
                from safeland.analysis.campaign import (
                    campaign_metrics,
                    campaign_report_html,
                    load_results,
                )

                doc = campaign_report_html(rel, campaign_metrics(load_results(path)))
                self._show(v, "<div id='sl-view' data-kind='campaign'>" + iframe(doc) + "</div>")
                self._flight_status(v, f"{rel}: campaign report", "ok")
                return
            if self.behind_proxy:  # a page on a port of its own: not what the proxy forwards
                kind = "telemetry review" if s.format in _LOG_FORMATS else "replay"
                self._flight_status(
                    v,
                    f"{rel}: the {kind} page opens on a port of its own, which the reverse "
                    f"proxy does not forward; on the server: safeland replay {path}",
                    "refused",
                )
                return
            child = self._child_page(rel, path, s.format)
        except SafelandError as err:
            self._flight_status(v, str(err), "refused")
            return
        except Exception as err:
            self._flight_status(v, f"{rel}: {type(err).__name__}: {err}", "refused")
            return
        kind = "telemetry review" if s.format in _LOG_FORMATS else "replay"
        self._show(
            v,
            f"<div id='sl-view' data-kind='{kind}'><p><b>{escape(rel)}</b>: the {kind} page "
            f"is open beside this one.</p><p><a id='sl-open-link' href='{escape(child.url)}' "
            f"target='_self'>Open the {kind} of {escape(rel)}</a> (its page has a link back "
            "here)</p></div>",
        )
        self._flight_status(v, f"{rel}: {kind} at {child.url}", "ok")

    def _child_page(self, rel: str, path: Path, fmt: str) -> _Child:
        with self._children_lock:
            if rel in self._children:
                return self._children[rel]
        back = f"[← Back to the library]({self.url})"
        if fmt in _LOG_FORMATS:
            from webui.log_replay import build_log_replay

            app: Any = build_log_replay(path, host=self.host, port=0)
            server = app.station.server
        else:
            from webui.replay import build_replay

            app = build_replay(path, host=self.host, port=0, progress=False)
            server = app.station.server
        server.gui.add_markdown(back, order=-1e9)
        url = f"http://{self._public_host()}:{server.get_port()}/"
        child = _Child(rel, url, app)
        with self._children_lock:
            self._children[rel] = child
            old = list(self._children)[:-_MAX_CHILD_PAGES]
            stale = [self._children.pop(k) for k in old]
        for c in stale:
            with contextlib.suppress(Exception):
                c.app.stop()
        return child

    def _add_compare(self, v: _ClientView, rel: str) -> None:
        s = self.index.get(rel)
        if s is None or s.status != "ok" or s.format == "results":
            self._flight_status(v, f"{rel}: only recordings and logs have a track", "refused")
            return
        if rel not in v.compare:
            v.compare.append(rel)
        v.handles["compare_list"].content = "Compare: " + ", ".join(v.compare)

    def _clear_compare(self, v: _ClientView) -> None:
        v.compare.clear()
        v.handles["compare_list"].content = "Compare: none chosen"
        with contextlib.suppress(Exception):
            v.client.scene.remove_by_name("/compare")
        self._back(v)

    def _compare(self, v: _ClientView) -> None:
        if len(v.compare) < 2:
            self._flight_status(v, "choose two or more flights (Add to compare)", "refused")
            return
        self._flight_status(v, f"comparing {len(v.compare)} flights...", "busy")
        tracks, problems = [], []
        for rel in v.compare:
            try:
                tracks.append(flight_track(self.index.root / rel, name=rel))
            except Exception as err:
                problems.append(f"{rel}: {err}")
        if len(tracks) < 2:
            self._flight_status(v, "; ".join(problems) or "nothing to compare", "refused")
            return
        align = str(v.handles["align"].value)
        self._draw_tracks(v, tracks, align)
        doc = compare_html(tracks, align=align)
        self._show(
            v,
            f"<div id='sl-view' data-kind='compare' data-n='{len(tracks)}'>"
            + iframe(doc)
            + "</div>",
        )
        self._flight_status(v, f"{len(tracks)} flights compared, aligned on {align}"
                            + (f"; {'; '.join(problems)}" if problems else ""), "ok")  # fmt: skip

    def _draw_tracks(self, v: _ClientView, tracks: Sequence[FlightTrack], align: str) -> None:
        """The tracks overlaid in this browser's 3D view, each moved so that the alignment
        points coincide at the origin (flights from other homes overlay where they matter)."""
        scene = v.client.scene
        with contextlib.suppress(Exception):
            scene.remove_by_name("/compare")
        for i, t in enumerate(tracks):
            xyz = aligned_xyz(t, align).astype(np.float32)
            if len(xyz) < 2:
                continue
            step = max(1, len(xyz) // 4000)
            pts = xyz[::step]
            seg = np.stack([pts[:-1], pts[1:]], axis=1)
            rgb = tuple(int(COLORS[i % len(COLORS)][k : k + 2], 16) for k in (1, 3, 5))
            scene.add_line_segments(
                f"/compare/{i}", points=seg, colors=rgb, thickness=2.5, thickness_units="screen"
            )
            scene.add_label(f"/compare/{i}/label", t.name, position=tuple(pts[-1].tolist()))

    def _show_fleet(self, v: _ClientView) -> None:
        from safeland.analysis.fleet import build_fleet_report, fleet_report_html

        r = build_fleet_report(self.index.root.resolve().name, self.index.summaries())
        self._show(
            v, "<div id='sl-view' data-kind='fleet'>" + iframe(fleet_report_html(r)) + "</div>"
        )


def build_library(
    data_dir: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    max_upload_mb: float = 512,
    upload_token: str = "",
    rescan_s: float = 30.0,
    log: Callable[[str], None] | None = None,
) -> LibraryApp:
    """Start the review server (returns once it serves; the first scan runs in the background)."""
    return LibraryApp(
        data_dir, host=host, port=port, max_upload_mb=max_upload_mb, upload_token=upload_token,
        rescan_s=rescan_s, log=log,
    )  # fmt: skip
