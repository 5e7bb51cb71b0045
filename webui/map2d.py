"""The 2D operator map: a top-down image of one `Snapshot`, drawn with numpy and OpenCV only.

What it shows (the same snapshot the 3D scene draws): the fused map in the exact class colours
(unknown cells light grey), candidate spots (white rings), the history (blue), rejected spots
(red rings with a cross), the selected spot (yellow r_safe disc and its dashed guard ring at
r_safe + guard_m), the drone (a dark blue arrow along its heading) with its camera footprint and
track, the setpoint (orange), simulator-truth people (white discs with a black rim and a red
centre: unlike person cells, which are red squares of the map), a scale bar and a north arrow.

The window is fixed, `window_m` across, centred on the drone; `orientation` is "north" (north
up, east right) or "heading" (the drone's heading up). No viser here: the page's panel
(`webui.map_panel`) sends the encoded image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import UNKNOWN, colorize
from safeland.core.decision import CommandKind
from safeland.core.errors import SafelandError
from safeland.core.geometry import footprint_on_ground, yaw_from_rot
from webui.snapshot import Snapshot

__all__ = [
    "ORIENTATIONS",
    "Map2D",
    "Map2DBuffers",
    "Map2DEncoder",
    "Orientation",
    "encode_map2d",
    "nice_scale_m",
    "render_map2d",
    "render_track2d",
    "view_affine",
]

Orientation = Literal["north", "heading"]
ORIENTATIONS: tuple[Orientation, ...] = ("north", "heading")

#: unknown cells: a light grey none of the classes uses (black would read as "background")
UNKNOWN_CELL_RGB = (222, 222, 222)
_LUT_RGBA = colorize(np.arange(256, dtype=np.uint8), alpha=255)
_LUT_RGBA[UNKNOWN, :3] = UNKNOWN_CELL_RGB
#: class id -> RGBA packed in one uint32: one gather (np.take) is ~7x faster than an RGB gather
_LUT_RGBA32 = np.ascontiguousarray(_LUT_RGBA).view(np.uint32)[:, 0]

SELECTED_RGB = (255, 215, 0)
CANDIDATE_RGB = (255, 255, 255)
HISTORY_RGB = (0, 150, 230)
REJECTED_RGB = (230, 30, 30)
DRONE_RGB = (20, 30, 140)
TRACK_RGB = (30, 30, 200)
FOOTPRINT_RGB = (40, 40, 40)
SETPOINT_RGB = (255, 120, 0)
SCALE_BAR_RGB = (0, 0, 0)
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_ONE = 1 << _SHIFT


@dataclass(frozen=True, slots=True)
class Map2D:
    """One rendered operator map.

    Attributes:
        rgb: (size_px, size_px, 3) uint8 image, RGB.
        A_px_world: (2, 3) affine from world xy (metres) to image (u right, v down) pixels, pixel
            centres at integer coordinates.
        px_per_m: image pixels per metre.
        orientation: "north" or "heading".
        up_rad: the world direction (ENU, 0 = east, CCW) that points up in the image.
        scale_bar_m: the scale bar's length, metres.
        scale_bar_px: its length in pixels (scale_bar_m * px_per_m, rounded).
        scale_bar_uv: (u0, u1, v): the bar's first and last pixel column and its row.
    """

    rgb: npt.NDArray[np.uint8]
    A_px_world: npt.NDArray[np.float64]
    px_per_m: float
    orientation: Orientation
    up_rad: float
    scale_bar_m: float
    scale_bar_px: int
    scale_bar_uv: tuple[int, int, int]

    def to_px(self, x_m: float, y_m: float) -> tuple[float, float]:
        """Image coordinates (u right, v down) of a world point."""
        u, v = self.A_px_world @ np.array([x_m, y_m, 1.0])
        return float(u), float(v)


class Map2DBuffers:
    """The arrays one render writes into, kept between renders of the same size (no allocation
    per frame). The image returned by a render that was given buffers *is* `rgb`: copy it (or
    keep two `Map2DBuffers` and alternate) to keep it past the next render.

    Attributes:
        ids: (size_px, size_px) uint8 class ids warped into the window.
        rgba32: (size_px, size_px) uint32 packed RGBA of those ids.
        rgb: (size_px, size_px, 3) uint8 the image.
    """

    def __init__(self, size_px: int) -> None:
        self.size_px = size_px
        self.ids = np.empty((size_px, size_px), dtype=np.uint8)
        self.rgba32 = np.empty((size_px, size_px), dtype=np.uint32)
        self.rgb = np.empty((size_px, size_px, 3), dtype=np.uint8)


def view_affine(
    centre_xy_m: tuple[float, float], up_rad: float, px_per_m: float, size_px: int
) -> npt.NDArray[np.float64]:
    """World xy -> image pixels: `centre_xy_m` at the image centre, world direction `up_rad`
    (ENU, 0 = east, counter-clockwise) pointing up, `px_per_m` pixels per metre.

    Rotating the world by (pi/2 - up_rad) brings `up_rad` onto +y (north); the image's v axis
    points down, so v = centre - y'.
    """
    a = math.pi / 2 - up_rad
    c, s = math.cos(a), math.sin(a)
    k = px_per_m
    cpx = (size_px - 1) / 2.0
    x0, y0 = centre_xy_m
    # u = cpx + k * (c (x - x0) - s (y - y0));  v = cpx - k * (s (x - x0) + c (y - y0))
    return np.array(
        [
            [k * c, -k * s, cpx - k * (c * x0 - s * y0)],
            [-k * s, -k * c, cpx + k * (s * x0 + c * y0)],
        ],
        dtype=np.float64,
    )


def nice_scale_m(px_per_m: float, max_px: float) -> float:
    """The longest 1-2-5 x 10^k metres that fits in `max_px` pixels."""
    if not (px_per_m > 0 and max_px > 0):
        raise ValueError("nice_scale_m: px_per_m and max_px must be positive")
    best = 0.0
    for e in range(-2, 5):
        for m in (1.0, 2.0, 5.0):
            length = m * 10.0**e
            if length * px_per_m <= max_px:
                best = max(best, length)
    return best if best > 0 else 10.0**-2


def _pts(A: npt.NDArray[np.float64], xy: npt.NDArray[np.float64]) -> npt.NDArray[np.int32]:
    """World xy (K, 2) -> fixed-point pixel points (K, 1, 2) for cv2 with `_SHIFT` bits."""
    uv = xy @ A[:, :2].T + A[:, 2]
    return np.round(uv * _ONE).astype(np.int32).reshape(-1, 1, 2)


def _pt(A: npt.NDArray[np.float64], x: float, y: float) -> tuple[int, int]:
    u = A[0, 0] * x + A[0, 1] * y + A[0, 2]
    v = A[1, 0] * x + A[1, 1] * y + A[1, 2]
    return int(round(u * _ONE)), int(round(v * _ONE))


def _r(px: float) -> int:
    return max(1, int(round(px * _ONE)))


def _blend_disc(
    img: npt.NDArray[np.uint8], centre: tuple[int, int], r_fp: int, rgb: tuple[int, ...], a: float
) -> None:
    """A translucent filled disc, blended over its bounding box only (cheap)."""
    h, w = img.shape[:2]
    cu, cv_, rr = centre[0] / _ONE, centre[1] / _ONE, r_fp / _ONE
    u0, u1 = max(0, int(cu - rr) - 1), min(w, int(cu + rr) + 2)
    v0, v1 = max(0, int(cv_ - rr) - 1), min(h, int(cv_ + rr) + 2)
    if u0 >= u1 or v0 >= v1:
        return
    roi = img[v0:v1, u0:u1]
    over = roi.copy()
    shifted = (centre[0] - u0 * _ONE, centre[1] - v0 * _ONE)
    cv2.circle(over, shifted, r_fp, rgb, -1, cv2.LINE_AA, _SHIFT)
    cv2.addWeighted(over, a, roi, 1.0 - a, 0.0, dst=roi)


def _dashed_circle(
    img: npt.NDArray[np.uint8],
    centre: tuple[int, int],
    r_fp: int,
    rgb: tuple[int, ...],
    *,
    dashes: int = 24,
) -> None:
    for i in range(dashes):
        a0 = 360.0 * i / dashes
        cv2.ellipse(
            img, centre, (r_fp, r_fp), 0.0, a0, a0 + 180.0 / dashes * 1.2, rgb, 2, cv2.LINE_AA,
            _SHIFT,
        )  # fmt: skip


def _text(
    img: npt.NDArray[np.uint8], text: str, org: tuple[int, int], *, scale: float = 0.45
) -> None:
    """Black text on a white halo (readable over any class colour)."""
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)


def render_map2d(
    s: Snapshot,
    *,
    orientation: Orientation = "north",
    size_px: int = 480,
    window_m: float = 60.0,
    guard_m: float = 0.0,
    show_people: bool = True,
    buffers: Map2DBuffers | None = None,
) -> Map2D:
    """Draw the operator map of one snapshot.

    Args:
        s: the snapshot (the one the 3D scene draws).
        orientation: "north" (north up) or "heading" (the drone's heading up).
        size_px: the square image's side, pixels.
        window_m: the ground the image spans, metres, centred on the drone.
        guard_m: width of the guard ring around the selected spot's r_safe disc (0: none).
        show_people: draw simulator-truth people (when the snapshot has them).
        buffers: arrays of this size to draw into (the returned image is then `buffers.rgb`).

    Returns:
        The image and the transform it was drawn with.
    """
    if orientation not in ORIENTATIONS:
        raise ValueError(f"render_map2d: orientation must be one of {ORIENTATIONS}")
    if not (size_px >= 64 and window_m > 0):
        raise ValueError("render_map2d: size_px must be >= 64 and window_m > 0")
    if buffers is None:
        buffers = Map2DBuffers(size_px)
    elif buffers.size_px != size_px:
        raise ValueError("render_map2d: buffers of another size")
    T = np.asarray(s.T_world_body, dtype=np.float64)
    x_d, y_d = float(T[0, 3]), float(T[1, 3])
    yaw = yaw_from_rot(T[:3, :3])
    up = math.pi / 2 if orientation == "north" else yaw
    k = size_px / window_m
    A = view_affine((x_d, y_d), up, k, size_px)

    # -- the fused map: class ids warped (nearest) into the window, then one colour lookup
    if s.map_classes is not None:
        cell = s.map_cell_m
        ox, oy = s.map_origin_xy_m
        # cell (c, r) has its centre at world (ox + (c + 0.5) cell, oy + (r + 0.5) cell)
        C = np.array([[cell, 0.0, ox + 0.5 * cell], [0.0, cell, oy + 0.5 * cell], [0, 0, 1]])
        M = A @ C
        cv2.warpAffine(
            np.ascontiguousarray(s.map_classes, dtype=np.uint8),
            M,
            (size_px, size_px),
            dst=buffers.ids,
            flags=cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=UNKNOWN,
        )
        np.take(_LUT_RGBA32, buffers.ids, out=buffers.rgba32)
        rgba = buffers.rgba32.view(np.uint8).reshape(size_px, size_px, 4)
        cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB, dst=buffers.rgb)
    else:
        buffers.rgb[:] = UNKNOWN_CELL_RGB
    img = buffers.rgb

    # -- the camera footprint and the track (under the spots and the drone)
    try:
        fp = footprint_on_ground(
            s.camera, s.T_world_cam, s.z_ground_m, max_range_m=window_m, per_side=2
        )
        cv2.polylines(img, [_pts(A, fp)], True, FOOTPRINT_RGB, 1, cv2.LINE_AA, _SHIFT)
    except (SafelandError, ValueError, np.linalg.LinAlgError):
        pass  # a camera that does not see the ground has no footprint
    traj = np.asarray(s.trajectory_xyz_m, dtype=np.float64)
    if len(traj) >= 2:
        step = max(1, len(traj) // 400)
        cv2.polylines(
            img, [_pts(A, traj[::step, :2])], False, TRACK_RGB, 2, cv2.LINE_AA, _SHIFT
        )  # fmt: skip

    # -- spots: history, candidates, rejected, then the selected one with its disc and guard ring
    r_fp = _r(s.r_safe_m * k)
    for e in s.history:
        if e.available(s.stamp_ns) and e.sightings:
            cv2.circle(
                img, _pt(A, e.spot.x_m, e.spot.y_m), r_fp, HISTORY_RGB, 1, cv2.LINE_AA, _SHIFT
            )
    for c in s.candidates:
        cv2.circle(img, _pt(A, c.x_m, c.y_m), r_fp, CANDIDATE_RGB, 2, cv2.LINE_AA, _SHIFT)
    for e in s.rejected:
        p = _pt(A, e.spot.x_m, e.spot.y_m)
        cv2.circle(img, p, r_fp, REJECTED_RGB, 2, cv2.LINE_AA, _SHIFT)
        d = int(r_fp * 0.7)
        cv2.line(
            img, (p[0] - d, p[1] - d), (p[0] + d, p[1] + d), REJECTED_RGB, 2, cv2.LINE_AA, _SHIFT
        )
        cv2.line(
            img, (p[0] - d, p[1] + d), (p[0] + d, p[1] - d), REJECTED_RGB, 2, cv2.LINE_AA, _SHIFT
        )
    sel = s.selected
    if sel is not None:
        p = _pt(A, sel.x_m, sel.y_m)
        _blend_disc(img, p, r_fp, SELECTED_RGB, 0.35)
        cv2.circle(img, p, r_fp, SELECTED_RGB, 2, cv2.LINE_AA, _SHIFT)
        if guard_m > 0:
            _dashed_circle(img, p, _r((s.r_safe_m + guard_m) * k), SELECTED_RGB)
        cv2.drawMarker(img, (p[0] >> _SHIFT, p[1] >> _SHIFT), SELECTED_RGB, cv2.MARKER_CROSS, 8, 2)

    # -- the setpoint, truth people, the drone
    cmd = s.command
    if cmd.kind is CommandKind.SETPOINT:
        sp = _pt(A, cmd.x_m, cmd.y_m)
        cv2.drawMarker(
            img, (sp[0] >> _SHIFT, sp[1] >> _SHIFT), SETPOINT_RGB, cv2.MARKER_TILTED_CROSS, 12, 2
        )
    if show_people and s.people_xy_m is not None and len(s.people_xy_m):
        for q in np.asarray(s.people_xy_m, dtype=np.float64)[:, :2]:
            p = _pt(A, float(q[0]), float(q[1]))
            cv2.circle(img, p, _r(7), (0, 0, 0), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(img, p, _r(5), (255, 255, 255), -1, cv2.LINE_AA, _SHIFT)
            cv2.circle(img, p, _r(2), (255, 0, 0), -1, cv2.LINE_AA, _SHIFT)
    cu = (size_px - 1) / 2.0
    _drone_arrow(img, (cu, cu), yaw - up)
    return _finish(img, A, k, orientation, up)


def _finish(
    img: npt.NDArray[np.uint8],
    A: npt.NDArray[np.float64],
    px_per_m: float,
    orientation: Orientation,
    up: float,
) -> Map2D:
    """The scale bar and north arrow drawn over `img`, and the `Map2D` that describes it."""
    bar_m, bar_px, bar_uv = _scale_bar(img, px_per_m)
    _north_arrow(img, orientation, up)
    return Map2D(
        rgb=img,
        A_px_world=A,
        px_per_m=px_per_m,
        orientation=orientation,
        up_rad=up,
        scale_bar_m=bar_m,
        scale_bar_px=bar_px,
        scale_bar_uv=bar_uv,
    )


def _drone_arrow(img: npt.NDArray[np.uint8], centre_uv: tuple[float, float], ang: float) -> None:
    """The drone: an arrow along its heading (`ang`: heading relative to image up, counter-
    clockwise), drawn in image space (a fixed size at any zoom)."""
    cu, cv = centre_uv
    fwd = np.array([-math.sin(ang), -math.cos(ang)])  # image direction of the heading
    left = np.array([-fwd[1], fwd[0]])
    tri = np.array(
        [[cu, cv] + 12 * fwd, [cu, cv] - 7 * fwd + 7 * left, [cu, cv] - 3 * fwd,
         [cu, cv] - 7 * fwd - 7 * left]
    )  # fmt: skip
    tri_fp = np.round(tri * _ONE).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(img, [tri_fp], DRONE_RGB, cv2.LINE_AA, _SHIFT)
    cv2.polylines(img, [tri_fp], True, (255, 255, 255), 1, cv2.LINE_AA, _SHIFT)


def _scale_bar(
    img: npt.NDArray[np.uint8], px_per_m: float
) -> tuple[float, int, tuple[int, int, int]]:
    """The scale bar, bottom left: (metres, pixels, (first column, last column, row))."""
    size_px = img.shape[0]
    bar_m = nice_scale_m(px_per_m, size_px / 4)
    bar_px = max(1, int(round(bar_m * px_per_m)))
    u0, v_bar = 12, size_px - 14
    cv2.rectangle(img, (u0 - 6, v_bar - 22), (u0 + bar_px + 6, v_bar + 6), (255, 255, 255), -1)
    img[v_bar - 1 : v_bar + 2, u0 : u0 + bar_px] = SCALE_BAR_RGB
    img[v_bar - 5 : v_bar + 2, u0] = SCALE_BAR_RGB
    img[v_bar - 5 : v_bar + 2, u0 + bar_px - 1] = SCALE_BAR_RGB
    label = f"{bar_m:g} m"
    cv2.putText(
        img, label, (u0, v_bar - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA
    )
    return bar_m, bar_px, (u0, u0 + bar_px - 1, v_bar)


def _north_arrow(img: npt.NDArray[np.uint8], orientation: Orientation, up: float) -> None:
    """The north arrow (top right) and the orientation's name (top left)."""
    size_px = img.shape[0]
    na = math.pi / 2 - up  # north relative to image up, counter-clockwise
    nc = np.array([size_px - 26.0, 30.0])
    nd = np.array([-math.sin(na), -math.cos(na)])
    cv2.circle(img, (int(nc[0]), int(nc[1])), 18, (255, 255, 255), -1, cv2.LINE_AA)
    tip, tail = nc + 13 * nd, nc - 11 * nd
    cv2.arrowedLine(
        img, (int(round(tail[0])), int(round(tail[1]))), (int(round(tip[0])), int(round(tip[1]))),
        (0, 0, 0), 2, cv2.LINE_AA, 0, 0.45,
    )  # fmt: skip
    # "N" beside the circle, on the side the arrow points to (left of it when north is up)
    n_at = nc + 25 * nd if orientation == "heading" else nc + np.array([-25.0, 0.0])
    n_at = np.clip(n_at, 8, size_px - 8)
    _text(img, "N", (int(n_at[0]) - 5, int(n_at[1]) + 5))
    _text(img, "north up" if orientation == "north" else "heading up", (8, 18))


#: the track map's background (no semantic map: only the flight)
TRACK_BACKGROUND_RGB = (246, 246, 242)
TOUCHDOWN_RGB = (207, 34, 46)


def render_track2d(
    track_xy_m: npt.NDArray[np.float64],
    segment_rgb: npt.NDArray[np.uint8] | None,
    vehicle_xy_m: tuple[float, float] | None,
    yaw_rad: float,
    *,
    orientation: Orientation = "north",
    size_px: int = 480,
    touchdowns_xy_m: npt.NDArray[np.float64] | None = None,
    min_window_m: float = 60.0,
) -> Map2D:
    """The operator map of a flight without a semantic map (an autopilot log): the whole track
    (each segment in its colour, e.g. the flight mode's), touchdowns, the vehicle, a scale bar.

    The window is fixed for the flight: centred on the track's bounding box and as wide as its
    diagonal (at least `min_window_m`), so the whole track stays in view at any heading.

    Args:
        track_xy_m: (N, 2) ENU positions, metres (NaN rows are skipped).
        segment_rgb: (N-1, 3) colour of each segment, or None (one colour).
        vehicle_xy_m: the vehicle's position now, or None (not drawn).
        yaw_rad: its heading (ENU, 0 = east, counter-clockwise).
        orientation: "north" or "heading" (the vehicle's heading up).
        size_px: the square image's side, pixels.
        touchdowns_xy_m: (K, 2) touchdown points, drawn as red crosses.
        min_window_m: the smallest window, metres.
    """
    if orientation not in ORIENTATIONS:
        raise ValueError(f"render_track2d: orientation must be one of {ORIENTATIONS}")
    if not (size_px >= 64 and min_window_m > 0):
        raise ValueError("render_track2d: size_px must be >= 64 and min_window_m > 0")
    xy = np.asarray(track_xy_m, dtype=np.float64).reshape(-1, 2)
    ok: npt.NDArray[np.bool_] = np.asarray(np.isfinite(xy).all(axis=1))
    if ok.any():
        lo, hi = xy[ok].min(axis=0), xy[ok].max(axis=0)
        centre = (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2)
        window = max(min_window_m, 1.1 * float(np.hypot(*(hi - lo))))
    else:
        centre, window = (0.0, 0.0), min_window_m
    if not math.isfinite(yaw_rad):  # no attitude: drawn pointing north
        yaw_rad = math.pi / 2
    up = math.pi / 2 if orientation == "north" else yaw_rad
    k = size_px / window
    A = view_affine(centre, up, k, size_px)
    img = np.empty((size_px, size_px, 3), dtype=np.uint8)
    img[:] = TRACK_BACKGROUND_RGB
    if len(xy) >= 2:
        pts = _pts(A, np.where(ok[:, None], xy, 0.0)).reshape(-1, 2)
        if segment_rgb is None:
            cols = np.broadcast_to(np.array(TRACK_RGB, dtype=np.uint8), (len(xy) - 1, 3))
        else:
            cols = np.asarray(segment_rgb, dtype=np.uint8).reshape(-1, 3)
        # one polyline per run of one colour (a log has a few modes, thousands of points)
        seg_ok = ok[:-1] & ok[1:]
        code = np.where(seg_ok, cols.astype(np.int64) @ np.array([1, 256, 65536]), -1)
        starts = np.flatnonzero(np.r_[True, code[1:] != code[:-1]])
        ends = np.r_[starts[1:], len(code)]
        for i, j in zip(starts.tolist(), ends.tolist()):
            if code[i] < 0:
                continue
            rgb = tuple(int(c) for c in cols[i])
            cv2.polylines(
                img, [pts[i : j + 1].reshape(-1, 1, 2)], False, rgb, 2, cv2.LINE_AA, _SHIFT
            )
    if touchdowns_xy_m is not None:
        for q in np.asarray(touchdowns_xy_m, dtype=np.float64).reshape(-1, 2):
            if np.isfinite(q).all():
                p = _pt(A, float(q[0]), float(q[1]))
                cv2.drawMarker(
                    img, (p[0] >> _SHIFT, p[1] >> _SHIFT), TOUCHDOWN_RGB, cv2.MARKER_CROSS, 14, 3
                )
    if vehicle_xy_m is not None and all(math.isfinite(v) for v in vehicle_xy_m):
        u, v = (A @ np.array([vehicle_xy_m[0], vehicle_xy_m[1], 1.0])).tolist()
        _drone_arrow(img, (u, v), yaw_rad - up)
    return _finish(img, A, k, orientation, up)


def _encode(bgr: npt.NDArray[np.uint8], fmt: str, jpeg_quality: int) -> bytes:
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    else:
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError(f"encode_map2d: OpenCV could not encode the image as {fmt}")
    return bytes(buf.tobytes())


def encode_map2d(rgb: npt.NDArray[np.uint8], *, jpeg_quality: int = 80) -> tuple[str, bytes]:
    """The image as ("jpeg" | "png", bytes), whichever is smaller (both are encoded)."""
    bgr = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), dtype=np.uint8)
    jpg, png = _encode(bgr, "jpeg", jpeg_quality), _encode(bgr, "png", jpeg_quality)
    return ("png", png) if len(png) <= len(jpg) else ("jpeg", jpg)


class Map2DEncoder:
    """Encodes a stream of maps as JPEG, or PNG while that is smaller.

    A PNG of this size costs several times a JPEG (about 10 ms against 1.5 ms here) and a map
    with much detail makes it twice as large, so both are tried only every `recheck_every`
    frames; in between the last winner is used (the maps of one flight change slowly).
    """

    def __init__(self, *, jpeg_quality: int = 80, recheck_every: int = 50) -> None:
        if recheck_every < 1:
            raise ValueError("Map2DEncoder: recheck_every must be >= 1")
        self.jpeg_quality = jpeg_quality
        self.recheck_every = recheck_every
        self.fmt = "jpeg"
        self._n = 0

    def encode(self, rgb: npt.NDArray[np.uint8]) -> tuple[str, bytes]:
        """("jpeg" | "png", bytes) of one map."""
        if self._n % self.recheck_every == 0:
            self.fmt, data = encode_map2d(rgb, jpeg_quality=self.jpeg_quality)
        else:
            bgr = np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), dtype=np.uint8)
            data = _encode(bgr, self.fmt, self.jpeg_quality)
        self._n += 1
        return self.fmt, data
