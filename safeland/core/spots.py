"""Landing spots by distance transform, the landing history, the zone checks (docs/method.md §5)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core import _kernels
from safeland.core.classes import CLASS_NAMES, DYNAMIC_CLASSES, UNKNOWN
from safeland.core.errors import InvalidInputError
from safeland.core.mapping import MapSnapshot

__all__ = [
    "HistoryEntry",
    "LandingSpot",
    "SpotHistory",
    "ZoneCheck",
    "check_zone",
    "find_candidates",
    "history_key",
    "safe_mask",
    "select_spot",
]


@dataclass(frozen=True, slots=True)
class LandingSpot:
    """A candidate landing point in the world frame.

    Attributes:
        x_m, y_m: world ENU position of the spot's cell centre.
        clearance_m: distance from the spot to the nearest non-segment cell (or map border).
        cls: class id of the segment (one of the safe classes).
    """

    x_m: float
    y_m: float
    clearance_m: float
    cls: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x_m) and math.isfinite(self.y_m)):
            raise ValueError("LandingSpot: position must be finite")
        if not (self.clearance_m >= 0):
            raise ValueError("LandingSpot: clearance must be >= 0")

    def distance_to(self, x_m: float, y_m: float) -> float:
        """Horizontal distance to a world point, metres."""
        return math.hypot(self.x_m - x_m, self.y_m - y_m)

    def to_json(self) -> dict[str, float | int | str]:
        """Plain dict for JSON outputs."""
        return {
            "x_m": round(self.x_m, 3),
            "y_m": round(self.y_m, 3),
            "clearance_m": round(self.clearance_m, 3),
            "class": CLASS_NAMES[self.cls],
        }


def safe_mask(classes: npt.NDArray[np.uint8], safe_classes: Sequence[int]) -> npt.NDArray[np.bool_]:
    """Cells whose filtered class is in the safe set (UNKNOWN is never safe)."""
    return np.isin(classes, np.asarray(safe_classes, dtype=np.uint8))


def _clearance_m(mask: npt.NDArray[np.bool_], cell_m: float) -> npt.NDArray[np.float32]:
    """Distance in metres from each segment cell to the nearest cell outside it.

    The map border counts as border (one ring of padding); the distance is taken to the edge of
    the nearest outside cell, i.e. centre-to-centre minus half a cell.
    """
    padded = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = mask
    dt = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    # The exact distance is the root of an integer; OpenCV's float result differs in its last
    # bits from process to process (SIMD paths), which flipped ties between cells of the same
    # segment and made trials irreproducible. The kernel snaps to the integer square first.
    out = np.empty(mask.shape, dtype=np.float32)
    _kernels.clearance_from_distance(dt, mask, np.float32(cell_m), out)
    return out


def _class_boxes(
    classes: npt.NDArray[np.uint8], ids: Sequence[int]
) -> dict[int, tuple[int, int, int, int]]:
    """{class id: (r0, r1, c0, c1)} of each of `ids` present in the map: the rows and columns
    where `classes == id` has a cell (one compiled pass over a uint8 map for all ids)."""
    wanted = sorted({int(c) for c in ids})
    if classes.dtype == np.uint8 and classes.ndim == 2 and all(0 <= c < 256 for c in wanted):
        bounds = np.empty((len(wanted), 4), dtype=np.int64)
        _kernels.class_bounds(
            np.ascontiguousarray(classes), np.asarray(wanted, dtype=np.uint8), bounds
        )
        return {c: (r0, r1, c0, c1) for c, (r0, r1, c0, c1) in zip(wanted, bounds.tolist()) if r1}
    out = {}
    for c in wanted:
        hit = classes == c
        rows = np.flatnonzero(hit.any(axis=1))
        if rows.size:
            cols = np.flatnonzero(hit.any(axis=0))
            out[c] = (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)
    return out


def find_candidates(
    snapshot: MapSnapshot,
    *,
    safe_classes: Sequence[int],
    r_safe_m: float,
) -> list[LandingSpot]:
    """One candidate per safe segment (connected component of one class) with clearance >= r_safe.

    Each candidate sits at its segment's maximum of the distance transform.
    """
    if r_safe_m <= 0:
        raise InvalidInputError(f"spots: r_safe must be positive, got {r_safe_m}")
    classes = snapshot.classes
    out: list[LandingSpot] = []
    boxes = _class_boxes(classes, safe_classes)
    for c in safe_classes:
        box = boxes.get(int(c))
        if box is None:
            continue
        # work on the class's bounding box: everything outside it is border anyway
        r0, r1, c0, c1 = box
        mask = classes[r0:r1, c0:c1] == c
        clearance = _clearance_m(mask, snapshot.cell_m)
        good = clearance >= r_safe_m
        if not good.any():
            continue
        n_labels, labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=8)
        # each segment's good cell of largest clearance, by label (one compiled pass: the
        # nonzero / lexsort version cost 3x as much)
        top_r, top_c, top_m = _kernels.segment_maxima(labels, n_labels, clearance, good)
        for r, col, clear_m in zip(top_r.tolist(), top_c.tolist(), top_m.tolist()):
            x_m, y_m = snapshot.center_of(r + r0, col + c0)
            out.append(LandingSpot(x_m, y_m, clear_m, int(c)))
    return out


def select_spot(
    candidates: Sequence[LandingSpot],
    *,
    safe_classes: Sequence[int],
    policy: str = "clearance",
    uav_xy_m: tuple[float, float] | None = None,
) -> LandingSpot | None:
    """Choose a spot: largest clearance, class rank breaking ties ("nearest": nearest the UAV)."""
    if not candidates:
        return None
    rank = {int(c): i for i, c in enumerate(safe_classes)}
    if policy == "nearest" and uav_xy_m is not None:
        return min(candidates, key=lambda s: (s.distance_to(*uav_xy_m), rank.get(s.cls, 99)))
    return max(candidates, key=lambda s: (round(s.clearance_m, 6), -rank.get(s.cls, 99)))


@dataclass(frozen=True, slots=True)
class ZoneCheck:
    """Result of checking the landing zone (disc of r_safe) around a spot.

    Attributes:
        unsafe_cells: observed (known) cells in the zone whose class is not safe.
        dynamic_cells: cells in the zone whose class is a dynamic obstacle.
        unknown_cells: cells in the zone still UNKNOWN (they do not invalidate a spot).
        in_map: False when the zone is not inside the map at all.
        near_dynamic_cells: cells of the guarded classes (people) in the ring from r_safe out to
            r_safe + near_m (0 when no ring was asked for).
        nearest_dynamic_m: distance from the spot to the nearest dynamic-obstacle cell in the
            zone, or guarded cell in the ring; None when there is none.
        nearest_dynamic_class: that nearest cell's class.
        recent_dynamic_cells: cells in the zone the map has seen hold a person or an animal
            within the last `mapping.STILL_GRACE_NS` (they show one now, or a detection was
            missed since); 0 where the map follows no such cells.
    """

    unsafe_cells: int
    dynamic_cells: int
    unknown_cells: int
    in_map: bool
    dynamic_class: int | None = None
    near_dynamic_cells: int = 0
    nearest_dynamic_m: float | None = None
    nearest_dynamic_class: int | None = None
    recent_dynamic_cells: int = 0

    @property
    def has_dynamic(self) -> bool:
        """A dynamic obstacle (person, animal, bicycle, vehicle, drone) is in the zone."""
        return self.dynamic_cells > 0

    @property
    def has_dynamic_near(self) -> bool:
        """A guarded obstacle (a person) is in the ring just outside the zone."""
        return self.near_dynamic_cells > 0

    @property
    def had_dynamic(self) -> bool:
        """A person or an animal was in the zone within the last second (a spot there is not
        chosen: one missed detection turns the cells under someone back to grass)."""
        return self.recent_dynamic_cells > 0

    @property
    def has_unsafe(self) -> bool:
        """Some cell in the zone is observed as unsafe (dynamic obstacles included)."""
        return self.unsafe_cells > 0

    def reason(self) -> str:
        """A short human reason, empty when the zone is clear."""
        if self.has_dynamic:
            name = CLASS_NAMES[self.dynamic_class] if self.dynamic_class is not None else "obstacle"
            return f"{name} in the landing zone ({self.dynamic_cells} cells)"
        if self.has_unsafe:
            return f"unsafe ground in the landing zone ({self.unsafe_cells} cells)"
        if self.has_dynamic_near and self.nearest_dynamic_m is not None:
            c = self.nearest_dynamic_class
            name = CLASS_NAMES[c] if c is not None else "obstacle"
            return f"{name} {self.nearest_dynamic_m:.1f} m from the landing spot (guard ring)"
        return ""


@lru_cache(maxsize=64)
def _class_table(classes: tuple[int, ...]) -> npt.NDArray[np.bool_]:
    """Membership over all uint8 ids: table[ids] is np.isin(ids, classes)."""
    table = np.zeros(256, dtype=bool)
    table[np.asarray(classes, dtype=np.uint8)] = True
    table.flags.writeable = False
    return table


def _is_in(ids: npt.NDArray[np.uint8], classes: Sequence[int]) -> npt.NDArray[np.bool_]:
    """np.isin(ids, classes) for uint8 ids by table lookup (np.isin's set logic costs ~20 us a
    call, and check_zone runs on every tick)."""
    if ids.dtype != np.uint8:
        return np.isin(ids, np.asarray(classes, dtype=np.uint8))
    return _class_table(tuple(classes))[ids]


#: empty stand-ins for the kernel when there is no guard ring or no still-cell list
_NO_CLASSES = np.zeros(256, dtype=bool)
_NO_CLASSES.flags.writeable = False
_NO_ROWS = np.zeros(0, dtype=np.int32)
_NO_SECONDS = np.zeros(0, dtype=np.float32)
_F32_MAX = float(np.finfo(np.float32).max)


def check_zone(
    snapshot: MapSnapshot,
    x_m: float,
    y_m: float,
    *,
    r_safe_m: float,
    safe_classes: Sequence[int],
    dynamic_classes: Sequence[int] = DYNAMIC_CLASSES,
    near_m: float = 0.0,
    near_classes: Sequence[int] = (),
    still_s: float = math.inf,
) -> ZoneCheck:
    """Count unsafe, dynamic and unknown cells whose centres lie within r_safe of (x, y).

    With `near_m > 0` also count the cells of `near_classes` (people) in the ring from r_safe
    out to r_safe + near_m: people close enough to walk in during the final descent, when the
    camera no longer sees the whole zone. A blob of them (8-connected) that holds a cell the map
    has seen occupied for `still_s` or longer (`MapSnapshot.still`) is someone standing still
    and does not count in the ring; inside r_safe everyone counts.
    """
    if not (near_m >= 0.0 and math.isfinite(near_m)):
        raise ValueError(f"check_zone: near_m must be finite and >= 0, got {near_m!r}")
    classes = snapshot.classes
    still = snapshot.still
    stand_on = still is not None and math.isfinite(still_s)
    if (
        classes.dtype != np.uint8
        or classes.ndim != 2
        or (stand_on and not abs(still_s) <= _F32_MAX)
        or (
            still is not None
            and not (
                still.rows.dtype == np.int32
                and still.cols.dtype == np.int32
                and still.seconds.dtype == np.float32
            )
        )
    ):
        return _check_zone_numpy(
            snapshot,
            x_m,
            y_m,
            r_safe_m=r_safe_m,
            safe_classes=safe_classes,
            dynamic_classes=dynamic_classes,
            near_m=near_m,
            near_classes=near_classes,
            still_s=still_s,
        )
    n_rows, n_cols = classes.shape
    cell = snapshot.cell_m
    r_out_m = r_safe_m + near_m
    rad = int(math.ceil(r_out_m / cell)) + 1
    rc, cc = snapshot.cell_of(x_m, y_m)
    r0, r1 = max(rc - rad, 0), min(rc + rad + 1, n_rows)
    c0, c1 = max(cc - rad, 0), min(cc + rad + 1, n_cols)
    if r1 <= r0 or c1 <= c0:
        return ZoneCheck(0, 0, 0, in_map=False)
    ring_on = near_m > 0.0 and len(near_classes) > 0
    out = np.empty(8, dtype=np.int64)
    best = _kernels.zone_check(
        classes,
        r0,
        r1,
        c0,
        c1,
        float(snapshot.origin_xy_m[1]),
        float(snapshot.origin_xy_m[0]),
        float(cell),
        float(x_m),
        float(y_m),
        float(r_safe_m * r_safe_m),
        float(r_out_m * r_out_m),
        _class_table(tuple(dynamic_classes)),
        _class_table(tuple(safe_classes)),
        _class_table(tuple(near_classes)) if ring_on else _NO_CLASSES,
        ring_on,
        still.rows if still is not None else _NO_ROWS,
        still.cols if still is not None else _NO_ROWS,
        still.seconds if still is not None else _NO_SECONDS,
        still is not None,
        stand_on,
        np.float32(still_s) if stand_on else np.float32(0.0),
        out,
    )
    k = int(out[5])
    return ZoneCheck(
        unsafe_cells=int(out[0]),
        dynamic_cells=int(out[1]),
        unknown_cells=int(out[2]),
        in_map=True,
        dynamic_class=int(out[3]) if out[3] >= 0 else None,
        near_dynamic_cells=int(out[4]),
        nearest_dynamic_m=float(math.sqrt(float(best))) if k >= 0 else None,
        nearest_dynamic_class=int(classes[r0 + k // (c1 - c0), c0 + k % (c1 - c0)])
        if k >= 0
        else None,
        recent_dynamic_cells=int(out[6]),
    )


def _check_zone_numpy(
    snapshot: MapSnapshot,
    x_m: float,
    y_m: float,
    *,
    r_safe_m: float,
    safe_classes: Sequence[int],
    dynamic_classes: Sequence[int] = DYNAMIC_CLASSES,
    near_m: float = 0.0,
    near_classes: Sequence[int] = (),
    still_s: float = math.inf,
) -> ZoneCheck:
    """`check_zone` in plain numpy: the reference (tests) and the fallback for other inputs."""
    if not (near_m >= 0.0 and math.isfinite(near_m)):
        raise ValueError(f"check_zone: near_m must be finite and >= 0, got {near_m!r}")
    n_rows, n_cols = snapshot.classes.shape
    cell = snapshot.cell_m
    r_out_m = r_safe_m + near_m
    rad = int(math.ceil(r_out_m / cell)) + 1
    rc, cc = snapshot.cell_of(x_m, y_m)
    r0, r1 = max(rc - rad, 0), min(rc + rad + 1, n_rows)
    c0, c1 = max(cc - rad, 0), min(cc + rad + 1, n_cols)
    if r1 <= r0 or c1 <= c0:
        return ZoneCheck(0, 0, 0, in_map=False)
    block = snapshot.classes[r0:r1, c0:c1]
    ys = snapshot.origin_xy_m[1] + (np.arange(r0, r1) + 0.5) * cell - y_m
    xs = snapshot.origin_xy_m[0] + (np.arange(c0, c1) + 0.5) * cell - x_m
    d2 = ys[:, None] ** 2 + xs[None, :] ** 2
    disc = d2 <= r_safe_m * r_safe_m
    dyn_all = disc & _is_in(block, dynamic_classes)
    vals = block[disc]
    known = vals != UNKNOWN
    dyn = dyn_all[disc]
    unsafe = known & ~_is_in(vals, safe_classes)
    dyn_cls = None
    if dyn.any():
        ids, counts = np.unique(vals[dyn], return_counts=True)
        dyn_cls = int(ids[np.argmax(counts)])
    # the map's followed person cells in the block: seconds seen standing, -1 where none
    still = snapshot.still.seconds_in((r0, r1, c0, c1)) if snapshot.still is not None else None
    recent = int(np.count_nonzero(disc & (still >= 0.0))) if still is not None else 0
    near_cells, nearest_m, nearest_cls = 0, None, None
    if near_m > 0.0 and len(near_classes):
        watched = _is_in(block, near_classes)
        ring = (d2 <= r_out_m * r_out_m) & ~disc & watched
        if ring.any() and still is not None and math.isfinite(still_s):
            ring &= ~_standing(watched, still >= still_s)
        near_cells = int(ring.sum())
        dyn_all |= ring
    if dyn_all.any():
        d2_dyn = np.where(dyn_all, d2, np.inf)
        k = int(np.argmin(d2_dyn))
        nearest_m = float(math.sqrt(float(d2_dyn.flat[k])))
        nearest_cls = int(block.flat[k])
    return ZoneCheck(
        unsafe_cells=int(unsafe.sum()),
        dynamic_cells=int(dyn.sum()),
        unknown_cells=int((~known).sum()),
        in_map=True,
        dynamic_class=dyn_cls,
        near_dynamic_cells=near_cells,
        nearest_dynamic_m=nearest_m,
        nearest_dynamic_class=nearest_cls,
        recent_dynamic_cells=recent,
    )


def _standing(
    watched: npt.NDArray[np.bool_], still: npt.NDArray[np.bool_]
) -> npt.NDArray[np.bool_]:
    """The cells of `watched` in blobs (8-connected) that hold a `still` cell."""
    still = still & watched
    if not still.any():
        return still
    _, labels = cv2.connectedComponents(watched.astype(np.uint8), connectivity=8)
    keep = np.unique(labels[still])
    return np.isin(labels, keep[keep > 0])


@dataclass(frozen=True, slots=True)
class HistoryEntry:
    """A spot seen at least once, in world coordinates, for rerouting."""

    spot: LandingSpot
    first_seen_ns: int
    last_seen_ns: int
    sightings: int = 1
    rejected_until_ns: int = 0
    reject_reason: str = ""

    def available(self, stamp_ns: int) -> bool:
        """Not currently rejected."""
        return stamp_ns >= self.rejected_until_ns


class SpotHistory:
    """Every candidate seen, merged within `merge_radius_m` (r_safe), in world coordinates."""

    def __init__(self, *, merge_radius_m: float) -> None:
        self.merge_radius_m = merge_radius_m
        self._entries: list[HistoryEntry] = []

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def entries(self) -> tuple[HistoryEntry, ...]:
        """All entries, oldest first."""
        return tuple(self._entries)

    def _nearest(self, x_m: float, y_m: float) -> int | None:
        best, best_d = None, self.merge_radius_m
        for i, e in enumerate(self._entries):
            d = e.spot.distance_to(x_m, y_m)
            if d <= best_d:
                best, best_d = i, d
        return best

    def add(self, candidates: Sequence[LandingSpot], stamp_ns: int) -> None:
        """Merge candidates: a sighting within the merge radius updates the entry to the latest."""
        for s in candidates:
            i = self._nearest(s.x_m, s.y_m)
            if i is None:
                self._entries.append(HistoryEntry(s, stamp_ns, stamp_ns))
            else:
                e = self._entries[i]
                self._entries[i] = replace(
                    e, spot=s, last_seen_ns=stamp_ns, sightings=e.sightings + 1
                )

    def reject(self, x_m: float, y_m: float, stamp_ns: int, *, until_ns: int, reason: str) -> None:
        """Mark the entry near a point rejected until `until_ns` (e.g. after an abort there)."""
        i = self._nearest(x_m, y_m)
        if i is None:
            s = LandingSpot(x_m, y_m, 0.0, 0)
            self._entries.append(HistoryEntry(s, stamp_ns, stamp_ns, 0, until_ns, reason))
        else:
            self._entries[i] = replace(
                self._entries[i], rejected_until_ns=until_ns, reject_reason=reason
            )

    def is_rejected(self, x_m: float, y_m: float, stamp_ns: int) -> bool:
        """True when the point is within the merge radius of a currently rejected entry."""
        return any(
            not e.available(stamp_ns) and e.spot.distance_to(x_m, y_m) <= self.merge_radius_m
            for e in self._entries
        )

    def ranked(
        self,
        stamp_ns: int,
        *,
        rank: dict[int, int],
        near_xy_m: tuple[float, float] | None = None,
    ) -> list[LandingSpot]:
        """The spots to reroute to, best first (`history_key`): every entry seen at least once
        that is not within the merge radius of a currently rejected one (entries drift as they
        are re-sighted, so a rejected spot can reappear as a new entry next to the old one)."""
        rejected = [e.spot for e in self._entries if not e.available(stamp_ns)]
        avail = [
            e.spot
            for e in self._entries
            if e.sightings > 0
            and not any(
                r.distance_to(e.spot.x_m, e.spot.y_m) <= self.merge_radius_m for r in rejected
            )
        ]
        avail.sort(key=lambda s: history_key(s, rank, near_xy_m), reverse=True)
        return avail

    def best(
        self,
        stamp_ns: int,
        *,
        safe_classes: Sequence[int],
        near_xy_m: tuple[float, float] | None = None,
    ) -> LandingSpot | None:
        """The first of `ranked`: largest clearance; ties broken by distance to `near_xy_m`."""
        rank = {int(c): i for i, c in enumerate(safe_classes)}
        spots = self.ranked(stamp_ns, rank=rank, near_xy_m=near_xy_m)
        return spots[0] if spots else None


def history_key(
    spot: LandingSpot, rank: dict[int, int], near_xy_m: tuple[float, float] | None
) -> tuple[float, int, float]:
    """Order of history spots (larger is better): clearance, then class rank (`rank`: class id
    -> position in the safe list), then nearness to `near_xy_m`."""
    d = spot.distance_to(*near_xy_m) if near_xy_m is not None else 0.0
    return (round(spot.clearance_m, 6), -rank.get(spot.cls, 99), -d)
