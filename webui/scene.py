"""3D scene layers: semantic map, spots, drone with frustum and trajectory, setpoint, people.

Every layer is a server-scoped viser node updated in place (property updates), so viser's
per-client buffers replace a stale update with the newer one: a slow browser drops frames.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from safeland.core.classes import colorize
from safeland.core.decision import CommandKind
from safeland.core.geometry import quat_from_rot
from safeland.core.mapping import known_bounds
from safeland.core.spots import LandingSpot
from webui.snapshot import Snapshot

__all__ = ["SceneLayers", "grid_segments", "map_rgba", "ring_segments"]

_RING_COLORS = {
    "selected": (255, 215, 0),
    "candidates": (255, 255, 255),
    "history": (0, 190, 255),
    "rejected": (230, 30, 30),
}
_RING_WIDTH_M = {"selected": 0.35, "candidates": 0.18, "history": 0.12, "rejected": 0.25}
_MAX_LABELS = 12
_GRID_SIZE_M = 200.0
_GRID_CELL_M = 5.0
_GRID_COLOR = (200, 200, 200)
_GRID_BELOW_M = 0.05
#: the map is drawn over its known cells only, widened to whole blocks so the drawn size changes
#: now and then; UNKNOWN cells outside would be transparent pixels a software renderer still shades
_MAP_BLOCK = 32


#: class id -> RGBA packed in one uint32 (a one-gather lookup, ~4x faster than an RGBA gather)
_LUT_RGBA32 = np.ascontiguousarray(colorize(np.arange(256, dtype=np.uint8), alpha=255)).view(
    np.uint32
)[:, 0]


def map_rgba(classes: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """Exact class colours, UNKNOWN transparent, rows flipped so north is the image top."""
    ids = np.asarray(classes, dtype=np.uint8)[::-1]
    return np.ascontiguousarray(_LUT_RGBA32[ids]).view(np.uint8).reshape(*ids.shape, 4)


def grid_segments(size_m: float, cell_m: float, piece_m: float = 50.0) -> npt.NDArray[np.float32]:
    """Line segments (N, 2, 3) of a square grid `size_m` across, centred on the origin, z = 0,
    every line cut into pieces of at most `piece_m`.

    Pieces, not whole lines: in headless chromium's software renderer a whole 200 m line
    showed through the map in places (likely its depth, interpolated along a line clipped at
    the near plane under the camera); 20 m and 50 m pieces did not, and 50 m ones cost less.
    """
    if not (size_m > 0 and cell_m > 0 and piece_m > 0):
        raise ValueError("grid_segments: size_m, cell_m and piece_m must be positive")
    half = size_m / 2
    ticks = np.arange(-half, half + cell_m / 2, cell_m)
    cuts = np.linspace(-half, half, int(math.ceil(size_m / piece_m - 1e-9)) + 1)
    a, b = np.meshgrid(ticks, cuts[:-1], indexing="ij")  # line position, piece start
    b1 = np.broadcast_to(cuts[1:], a.shape)  # piece end
    n = a.size
    out = np.zeros((2 * n, 2, 3), dtype=np.float32)
    out[:n, :, 0] = a.reshape(-1, 1)  # lines of constant x
    out[:n, 0, 1], out[:n, 1, 1] = b.reshape(-1), b1.reshape(-1)
    out[n:, :, 1] = a.reshape(-1, 1)  # lines of constant y
    out[n:, 0, 0], out[n:, 1, 0] = b.reshape(-1), b1.reshape(-1)
    return out


def ring_segments(
    spots: list[tuple[float, float]], r_m: float, z_m: float, n: int = 48
) -> npt.NDArray[np.float32]:
    """Line segments (len(spots) * n, 2, 3) of circles of radius `r_m` around each spot."""
    if not spots:
        return np.zeros((0, 2, 3), dtype=np.float32)
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    ring = np.stack([np.cos(a), np.sin(a)], axis=1) * r_m
    out = []
    for x, y in spots:
        p = ring + np.array([x, y])
        p3 = np.concatenate([p, np.full((n + 1, 1), z_m)], axis=1)
        out.append(np.stack([p3[:-1], p3[1:]], axis=1))
    return np.concatenate(out, axis=0).astype(np.float32)


def _wxyz(T: npt.NDArray[np.float64]) -> tuple[float, float, float, float]:
    return quat_from_rot(T[:3, :3])


class SceneLayers:
    """Owns the scene nodes and redraws them from a snapshot."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        sc = server.scene
        sc.set_up_direction("+z")
        # Nothing here needs shadows (the map is unlit and flat). viser's default light casts them
        # with three cascades: three extra shadow passes per frame and a PCF lookup per grid pixel,
        # which a software-rendering browser pays for on every frame of a 10 Hz stream.
        sc.configure_default_lights(enabled=True, cast_shadow=False)
        self.grid = self._add_grid()
        self.map: viser.ImageHandle | None = None
        self._map_classes: npt.NDArray[np.uint8] | None = None
        self._map_window: tuple[int, int, int, int] | None = None
        self.rings: dict[str, Any] = {}
        self._ring_key: dict[str, Any] = {}
        self.labels: list[viser.LabelHandle] = []
        self._label_key: Any = None
        self.drone = sc.add_frame("/drone", axes_length=2.0, axes_radius=0.12)
        self.frustum: Any = None
        self.traj: Any = None
        self._traj_len = -1
        self.setpoint = sc.add_icosphere(
            "/setpoint", radius=0.5, color=(255, 120, 0), visible=False
        )
        self.setpoint_line: Any = None
        self.people = sc.add_point_cloud(
            "/people",
            points=np.zeros((1, 3), dtype=np.float32),
            colors=(255, 0, 0),
            point_size=0.7,
            point_shape="circle",
            visible=False,
        )
        self.show_people = True
        self._seq_drawn = -1

    def _add_grid(self) -> Any:
        """The ground grid as 1-pixel line segments every 5 m. Not viser's grid plane: that runs
        a line-drawing shader on every pixel of the plane; in headless chromium (software WebGL)
        frames took 104-107 ms with these lines against 110-126 ms with the plane (trace)."""
        return self.server.scene.add_line_segments(
            "/ground_grid",
            points=grid_segments(_GRID_SIZE_M, _GRID_CELL_M),
            colors=_GRID_COLOR,
            thickness=1.0,
            thickness_units="screen",
            position=(0.0, 0.0, -_GRID_BELOW_M),
        )

    def draw(self, s: Snapshot, *, heavy: bool) -> None:
        """Update every layer; `heavy` also redraws the trajectory (throttled by the caller)."""
        self._draw_map(s)
        self._draw_spots(s)
        self._draw_drone(s, heavy=heavy)
        self._draw_setpoint(s)
        self._draw_people(s)
        self._seq_drawn = s.seq

    def _draw_map(self, s: Snapshot) -> None:
        if s.map_classes is None:
            return
        n_rows, n_cols = s.map_classes.shape
        cell = s.map_cell_m
        grid_xy = (
            s.map_origin_xy_m[0] + n_cols * cell / 2,
            s.map_origin_xy_m[1] + n_rows * cell / 2,
        )
        self.grid.position = (grid_xy[0], grid_xy[1], s.z_ground_m - _GRID_BELOW_M)
        changed = self._map_classes is None or not np.array_equal(self._map_classes, s.map_classes)
        self._map_classes = s.map_classes
        if changed:
            self._map_window = known_bounds(s.map_classes, block=_MAP_BLOCK)
        win = self._map_window
        if win is None:
            if self.map is not None:
                self.map.visible = False
            return
        r0, r1, c0, c1 = win
        # rows are south to north from the map origin, columns west to east
        w, h = (c1 - c0) * cell, (r1 - r0) * cell
        pos = (
            s.map_origin_xy_m[0] + c0 * cell + w / 2,
            s.map_origin_xy_m[1] + r0 * cell + h / 2,
            s.z_ground_m + 0.02,
        )
        if self.map is None:
            self.map = self.server.scene.add_image(
                "/map",
                map_rgba(s.map_classes[r0:r1, c0:c1]),
                w,
                h,
                format="png",
                position=pos,
                cast_shadow=False,
                receive_shadow=False,
            )
        else:
            if changed:  # PNG-encoded here, sent only when the classes changed
                self.map.image = map_rgba(s.map_classes[r0:r1, c0:c1])
            if (self.map.render_width, self.map.render_height) != (w, h):
                self.map.render_width, self.map.render_height = w, h
            self.map.position = pos
            if not self.map.visible:
                self.map.visible = True

    def _draw_spots(self, s: Snapshot) -> None:
        z = s.z_ground_m + 0.15
        sel = s.selected
        rejected = s.rejected
        rej_xy = [(e.spot.x_m, e.spot.y_m) for e in rejected]
        history = [
            (e.spot.x_m, e.spot.y_m) for e in s.history if e.available(s.stamp_ns) and e.sightings
        ]
        groups: dict[str, list[tuple[float, float]]] = {
            "selected": [] if sel is None else [(sel.x_m, sel.y_m)],
            "candidates": [(c.x_m, c.y_m) for c in s.candidates],
            "history": history,
            "rejected": rej_xy,
        }
        for name, pts in groups.items():
            key = (tuple((round(x, 2), round(y, 2)) for x, y in pts), round(z, 2), s.r_safe_m)
            if self._ring_key.get(name) == key:
                continue
            self._ring_key[name] = key
            segs = ring_segments(pts, s.r_safe_m, z + (0.05 if name == "selected" else 0.0))
            handle = self.rings.get(name)
            if handle is not None:
                handle.remove()
            if len(segs) == 0:
                self.rings.pop(name, None)
                continue
            self.rings[name] = self.server.scene.add_line_segments(
                f"/spots/{name}",
                points=segs,
                colors=_RING_COLORS[name],
                thickness=_RING_WIDTH_M[name],
            )
        labelled: list[tuple[LandingSpot, str]] = []
        if sel is not None:
            labelled.append((sel, f"selected {sel.clearance_m:.1f} m"))
        for c in s.candidates:
            if sel is None or c.distance_to(sel.x_m, sel.y_m) > 0.5:
                labelled.append((c, f"{c.clearance_m:.1f} m"))
        for e in rejected:
            labelled.append((e.spot, f"rejected: {e.reject_reason}"[:40]))
        labelled = labelled[:_MAX_LABELS]
        label_key = tuple((round(sp.x_m, 1), round(sp.y_m, 1), t) for sp, t in labelled)
        if label_key == self._label_key:
            return
        self._label_key = label_key
        while len(self.labels) < len(labelled):
            i = len(self.labels)
            self.labels.append(self.server.scene.add_label(f"/spots/label_{i}", text=""))
        for i, lab in enumerate(self.labels):
            if i < len(labelled):
                sp, text = labelled[i]
                lab.text = text
                lab.position = (sp.x_m, sp.y_m + s.r_safe_m, z + 0.3)
                lab.visible = True
            else:
                lab.visible = False

    def _draw_drone(self, s: Snapshot, *, heavy: bool) -> None:
        T = s.T_world_body
        self.drone.position = tuple(T[:3, 3])
        self.drone.wxyz = _wxyz(T)
        if self.frustum is None:
            cam = s.camera
            vfov = 2 * math.atan2(cam.height_px / 2, cam.fy)
            T_body_cam = np.linalg.inv(T) @ s.T_world_cam
            self.frustum = self.server.scene.add_camera_frustum(
                "/drone/camera",
                fov=vfov,
                aspect=cam.width_px / cam.height_px,
                scale=2.5,
                color=(40, 40, 40),
                wxyz=_wxyz(T_body_cam),
                position=tuple(T_body_cam[:3, 3]),
            )
        traj = s.trajectory_xyz_m
        if heavy and len(traj) >= 2 and len(traj) != self._traj_len:
            self._traj_len = len(traj)
            step = max(1, len(traj) // 300)
            pts = traj[::step].astype(np.float32)
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            if self.traj is None:
                self.traj = self.server.scene.add_line_segments(
                    "/trajectory", points=segs, colors=(30, 30, 200), thickness=0.12
                )
            else:
                self.traj.points = segs
        elif len(traj) < 2 and self.traj is not None:
            self.traj.remove()
            self.traj, self._traj_len = None, -1

    def _draw_setpoint(self, s: Snapshot) -> None:
        c = s.command
        on = c.kind is CommandKind.SETPOINT
        if on:
            self.setpoint.position = (c.x_m, c.y_m, c.z_m)
            p = s.T_world_body[:3, 3]
            seg = np.array([[p, (c.x_m, c.y_m, c.z_m)]], dtype=np.float32)
            if self.setpoint_line is None:
                self.setpoint_line = self.server.scene.add_line_segments(
                    "/setpoint_line", points=seg, colors=(255, 120, 0), thickness=0.06
                )
            else:
                self.setpoint_line.points = seg
        if self.setpoint.visible != on:
            self.setpoint.visible = on
            if self.setpoint_line is not None:
                self.setpoint_line.visible = on

    def _draw_people(self, s: Snapshot) -> None:
        p = s.people_xy_m
        on = self.show_people and p is not None and len(p) > 0
        if on and p is not None:
            pts = np.concatenate([p, np.full((len(p), 1), s.z_ground_m + 0.9)], axis=1).astype(
                np.float32
            )
            self.people.points = pts
            self.people.colors = np.tile(np.array([[255, 0, 0]], dtype=np.uint8), (len(p), 1))
        if self.people.visible != on:
            self.people.visible = on

    def ground_point(
        self, origin: tuple[float, float, float], direction: tuple[float, float, float], z_m: float
    ) -> tuple[float, float] | None:
        """Intersect a click ray with the ground plane z = z_m."""
        o, d = np.asarray(origin, dtype=np.float64), np.asarray(direction, dtype=np.float64)
        if abs(d[2]) < 1e-9:
            return None
        t = (z_m - o[2]) / d[2]
        if t <= 0:
            return None
        p = o + t * d
        return float(p[0]), float(p[1])
