"""The 2D operator map panel and the per-browser "3D view" toggle.

The map (`webui.map2d`) is an image in the panel, not WebGL: a software-rendered browser draws
it as cheaply as the camera image. It is rendered once per snapshot for every browser (north up
or heading up, one choice shared by all), only when what it shows changed (a key of the
snapshot's drawn fields), into reused buffers, and sent (JPEG, or PNG while smaller) only when
its pixels changed. Pages without a semantic map (an autopilot log's review) draw their own
image (`webui.map2d.render_track2d`) and hand it to `publish`.

The 3D view is optional per browser: a "3D view" checkbox hides it with a per-client style, and
the page then stops drawing it (no WebGL draw calls; see `HIDE_3D_CSS`). Its default comes from
the browser itself: a small script in a per-client HTML element (viser inserts HTML as
innerHTML, so an `<img onload>` handler runs; a `<script>` would not) reads the WebGL renderer
string and, for a software renderer (SwiftShader, llvmpipe, ...) or no WebGL, leaves the view
off; otherwise it ticks the checkbox, which viser sends back like any click. `?view=3d` or
`?view=2d` in the page URL overrides the detection. The renderer string the page found is in
`document.documentElement.dataset.slRenderer`.
"""

from __future__ import annotations

import html
import threading
import zlib
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
import viser

from webui.map2d import (
    ORIENTATIONS,
    UNKNOWN_CELL_RGB,
    Map2D,
    Map2DBuffers,
    Map2DEncoder,
    Orientation,
    render_map2d,
)
from webui.snapshot import Snapshot

__all__ = ["HIDE_3D_CSS", "MAP_ANCHOR_ID", "Map2DPanel", "detect_3d_html"]

#: marks the map image: the div of this HTML element and the image's box are siblings
MAP_ANCHOR_ID = "sl-map2d-anchor"
#: with the 3D view off: move the 3D view's container, viser's in-view div (canvas < R3F's two
#: divs < that div), out of the window and shrink it to 16 px: its IntersectionObserver then
#: reads it as out of view and viser stops rendering (`DisableRender`), and a frame drawn anyway
#: is 16 x 16 pixels. (`display: none` on the canvas alone, or on that div, leaves three.js
#: drawing full-size frames every update into a hidden canvas.) The map is then drawn large
#: where the 3D view was, left of the panel.
HIDE_3D_CSS = (
    "<style>div:has(> div > div > canvas[data-engine]) { position: fixed !important;"
    " left: -20000px !important; top: 0 !important; width: 16px !important;"
    " height: 16px !important; }"
    f"div:has(> #{MAP_ANCHOR_ID}) + div img {{ position: fixed; left: 12px; top: 12px;"
    " width: auto !important; height: calc(100vh - 24px) !important;"
    " max-width: calc(100vw - 440px) !important; object-fit: contain; z-index: 1;"
    " border: 1px solid #ced4da; }</style>"
)
#: a 1x1 transparent GIF: its onload runs the detection once the element is in the page
_GIF = "data:image/gif;base64,R0lGODlhAQABAAAAACH5BAEKAAEALAAAAAABAAEAAAICTAEAOw=="
_SOFTWARE_RE = r"swiftshader|llvmpipe|softpipe|software|basic render|mesa offscreen|lavapipe"

_DETECT_JS = """(function () {
  var d = document.documentElement.dataset;
  var q = new URLSearchParams(location.search).get('view');
  var want = false, info = 'no webgl';
  try {
    var c = document.createElement('canvas');
    var gl = c.getContext('webgl2') || c.getContext('webgl');
    if (gl) {
      var ext = gl.getExtension('WEBGL_debug_renderer_info');
      info = String(ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL)
                        : gl.getParameter(gl.RENDERER));
      want = !/%(re)s/i.test(info);
      var lose = gl.getExtension('WEBGL_lose_context');
      if (lose) lose.loseContext();
    }
  } catch (e) { info = 'error: ' + e; }
  if (q === '3d') want = true;
  if (q === '2d') want = false;
  d.slRenderer = info;
  d.slWant3d = want ? '1' : '0';
  var tries = 0;
  (function sync() {
    var box = document.getElementById('%(uuid)s');
    if (box) {
      if (box.checked !== want) box.click();
      d.slView = want ? '3d' : '2d';
      return;
    }
    if (++tries < 1200) setTimeout(sync, 100);  // the GUI may come late on a busy machine
  })();
})();"""


def detect_3d_html(checkbox_uuid: str) -> str:
    """The per-client element that sets the "3D view" checkbox from the browser's renderer."""
    js = _DETECT_JS % {"re": _SOFTWARE_RE, "uuid": checkbox_uuid}
    return f'<img alt="" src="{_GIF}" style="display:none" onload="{html.escape(js, quote=True)}">'


class _ClientView:
    """One browser's 3D toggle: the checkbox, the style that hides the canvas, the detector."""

    def __init__(self, client: viser.ClientHandle, order: float) -> None:
        gui = client.gui
        self.checkbox = gui.add_checkbox(
            "3D view",
            initial_value=False,
            hint="Draw the 3D scene (off by default in a software-rendered browser)",
            order=order,
        )
        self.style = gui.add_html(HIDE_3D_CSS, order=order + 0.01)
        self.detector = gui.add_html(detect_3d_html(self.checkbox._impl.uuid), order=order + 0.02)

        @self.checkbox.on_update
        def _(_: viser.GuiEvent) -> None:
            content = "" if self.checkbox.value else HIDE_3D_CSS
            if self.style.content != content:
                self.style.content = content


def _arr_key(a: Any) -> Hashable:
    """A cheap key of an array's content (shape, dtype and CRC of its bytes)."""
    if a is None:
        return None
    arr = np.ascontiguousarray(a)
    return (
        arr.shape,
        arr.dtype.str,
        zlib.crc32(arr.reshape(-1).view(np.uint8).data) if arr.size else 0,
    )


def snapshot_key(s: Snapshot) -> Hashable:
    """What the operator map draws of a snapshot: equal keys, equal pixels (for the same
    orientation, window and options)."""
    return (
        _arr_key(s.map_classes),
        tuple(s.map_origin_xy_m),
        s.map_cell_m,
        s.z_ground_m,
        np.asarray(s.T_world_body, dtype=np.float64).tobytes(),
        np.asarray(s.T_world_cam, dtype=np.float64).tobytes(),
        repr(s.camera),
        repr(s.candidates),
        repr(s.selected),
        repr(s.history),
        tuple(e.available(s.stamp_ns) for e in s.history),
        repr(s.command),
        _arr_key(s.people_xy_m),
        _arr_key(s.trajectory_xyz_m),
        s.r_safe_m,
    )


class Map2DPanel:
    """The operator map image, its orientation control and every browser's 3D toggle.

    Build it inside the folder it belongs to; the per-client toggle follows the map's elements.

    Args:
        server: the page's server.
        size_px: the image's side, pixels.
        window_m: the ground it spans around the drone, metres.
        guard_m: width of the guard ring drawn around the selected spot (0: none).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        size_px: int = 480,
        window_m: float = 60.0,
        guard_m: float = 0.0,
    ) -> None:
        gui = server.gui
        self.server = server
        self.size_px = size_px
        self.window_m = window_m
        self.guard_m = guard_m
        self.show_people = True
        blank = np.empty((size_px, size_px, 3), dtype=np.uint8)
        blank[:] = UNKNOWN_CELL_RGB
        gui.add_html(f'<span id="{MAP_ANCHOR_ID}"></span>')
        self.image = gui.add_image(blank, format="jpeg", jpeg_quality=80)
        self.orientation = gui.add_dropdown("Map up", ORIENTATIONS, initial_value="north")
        self._client_order = float(self.orientation.order) + 0.5
        self._encoder = Map2DEncoder()
        # two buffers: one holds the image last sent, the next render goes into the other
        self._bufs = (Map2DBuffers(size_px), Map2DBuffers(size_px))
        self._next = 0
        self._last: np.ndarray | None = None  # the pixels last sent
        self._key: Hashable = None  # what they were drawn from
        self._snap: Snapshot | None = None
        #: redraws the current picture when the orientation changes (default: the last
        #: snapshot again; a page that calls `publish` sets its own)
        self.on_orientation: Callable[[], None] | None = None
        self._draw_lock = threading.RLock()
        self._lock = threading.Lock()
        self._views: dict[int, _ClientView] = {}
        #: rendered: images drawn; sent: images sent (a redraw with the same pixels sends none)
        self.rendered = 0
        self.sent = 0
        #: draw() calls (one per snapshot drawn; those whose key did not change render nothing)
        self.drawn = 0
        #: the last rendered map (its transform, scale bar), for tests and tools
        self.last_map: Map2D | None = None
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

        @self.orientation.on_update
        def _(_: viser.GuiEvent) -> None:
            if self.on_orientation is not None:
                self.on_orientation()
            elif self._snap is not None:
                self.draw(self._snap)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        view = _ClientView(client, self._client_order)
        with self._lock:
            self._views[client.client_id] = view

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._views.pop(client.client_id, None)

    def shows_3d(self, client_id: int) -> bool | None:
        """Whether that browser draws the 3D view (None: unknown client)."""
        with self._lock:
            view = self._views.get(client_id)
        return None if view is None else bool(view.checkbox.value)

    @property
    def up(self) -> Orientation:
        """The orientation chosen in the page."""
        return "heading" if self.orientation.value == "heading" else "north"

    def draw(self, s: Snapshot) -> None:
        """Render this snapshot's map when what it shows changed; send it when its pixels did."""
        with self._draw_lock:
            self._snap = s
            self.drawn += 1
            orientation = self.up
            key = (
                orientation,
                self.show_people,
                self.guard_m,
                self.size_px,
                self.window_m,
                snapshot_key(s),
            )
            if key == self._key:
                return
            self._key = key
            m = render_map2d(
                s,
                orientation=orientation,
                size_px=self.size_px,
                window_m=self.window_m,
                guard_m=self.guard_m,
                show_people=self.show_people,
                buffers=self._bufs[self._next],
            )
            self.last_map = m
            self.rendered += 1
            if self._publish(m.rgb):
                self._next = 1 - self._next

    def publish(self, rgb: np.ndarray) -> bool:
        """Send an image drawn elsewhere (same size); True when it was sent (pixels changed)."""
        with self._draw_lock:
            self.rendered += 1
            return self._publish(np.ascontiguousarray(rgb, dtype=np.uint8))

    def _publish(self, rgb: np.ndarray) -> bool:
        if self._last is not None and np.array_equal(self._last, rgb):
            return False
        self._last = rgb
        fmt, data = self._encoder.encode(rgb)
        # viser's `image` setter would encode again (in one fixed format); these are the two
        # props it sets itself, so the bytes encoded here go out as they are
        handle: Any = self.image
        if handle._format != fmt:
            handle._format = fmt
        handle._data = data
        self.sent += 1
        return True
