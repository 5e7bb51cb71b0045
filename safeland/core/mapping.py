"""The metric ground map: registration, projection of a softmax onto it, Bayesian fusion, decay.

Method (docs/method.md §2-§4). The map is world-aligned, `N x N` cells of `cell_m`, centred under
the UAV with its origin snapped to whole cells, so registration is an exact whole-cell shift.

Storage, chosen so one frame touches only its footprint:

- a ring buffer indexed by world cell index modulo N: registration clears the rows and columns
  that enter and never moves data;
- lazy decay: each cell keeps its class values as of its last observation and the frame index of
  that observation; the decayed value `max(0, v - alpha * frames_since)` equals applying
  `max(0, v - alpha)` once per unobserved frame (clamped linear decay composes exactly);
- per-cell summaries (best non-person value and class, person value) so the filtered class map
  of the whole map costs a few passes over N x N scalars, not N x N x 20.

`fuse_observed` and `decay_unobserved` are the pure reference rules; `GroundMap` applies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from time import perf_counter

import numpy as np
import numpy.typing as npt

from safeland.core import _kernels
from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, UNKNOWN, Cls
from safeland.core.config import FusionConfig, MapConfig
from safeland.core.errors import InvalidInputError
from safeland.core.geometry import footprint_on_ground

__all__ = [
    "GroundMap",
    "MapSnapshot",
    "Observation",
    "StillCells",
    "decay_unobserved",
    "filtered_classes",
    "fuse_observed",
    "known_bounds",
]

F32 = npt.NDArray[np.float32]
PERSON = int(Cls.PERSON)
#: the classes whose standing time the map follows (`MapSnapshot.still`)
STILL_CLASSES: tuple[int, ...] = (int(Cls.PERSON), int(Cls.ANIMAL))
_STILL_IDS = np.asarray(STILL_CLASSES, dtype=np.uint8)
#: a followed cell observed clear for longer than this is dropped (shorter: a missed detection)
STILL_GRACE_NS = 1_000_000_000
_EPS = 1e-12


def fuse_observed(
    prior: npt.ArrayLike,
    likelihood: npt.ArrayLike,
    *,
    alpha: float,
    person_rule: str = "certain",
    prior_floor: float = 0.05,
    dtype: npt.DTypeLike = np.float32,
) -> npt.NDArray[np.floating]:
    """Bayes update + EMA for observed cells; class axis last.

    `Q` is the prior normalised (uniform where it holds no evidence) mixed with `prior_floor` of a
    uniform distribution, so a class the map has never seen (a person walking onto grass) can
    still win. If the likelihood's argmax is person, its person value is forced to 1 and, with
    `person_rule="certain"` (the default), every other class to 0: a soft person detection over a
    confidently mapped lawn must win at once, which the literal rule cannot guarantee.
    `P = L*Q / sum(L*Q)` (epsilon-guarded) and `M_t = alpha * M_{t-1} + (1 - alpha) * P`.

    Args:
        prior: `M_{t-1}` (..., C), values in [0, 1], per-cell sum <= 1.
        likelihood: projected softmax (..., C); any non-negative values (all zeros allowed).
        dtype: the arithmetic's precision (float64 for an exact reference).
    Returns:
        `M_t` (..., C) in `dtype`.
    """
    M = np.asarray(prior, dtype=dtype)
    L = np.array(likelihood, dtype=dtype, copy=True)
    C = M.shape[-1]
    if L.shape != M.shape:
        raise InvalidInputError(f"fusion: likelihood shape {L.shape} != map shape {M.shape}")
    L = np.nan_to_num(L, nan=0.0, posinf=1.0, neginf=0.0)
    np.clip(L, 0.0, None, out=L)
    if person_rule not in ("certain", "literal", "off"):
        raise InvalidInputError(f"fusion: unknown person rule {person_rule!r}")
    if person_rule != "off":
        is_person = (np.argmax(L, axis=-1) == PERSON) & (L[..., PERSON] > 0)
        if person_rule == "certain":
            L[is_person] = 0.0
        L[..., PERSON] = np.where(is_person, 1.0, L[..., PERSON])
    s = M.sum(axis=-1, keepdims=True)
    Q = np.where(s > _EPS, M / np.maximum(s, _EPS), 1.0 / C)
    Q = (1.0 - prior_floor) * Q + prior_floor / C
    LQ = L * Q
    norm = LQ.sum(axis=-1, keepdims=True)
    P = np.where(norm > _EPS, LQ / np.maximum(norm, _EPS), 0.0)
    out = alpha * M + (1.0 - alpha) * P
    return np.clip(out, 0.0, 1.0).astype(dtype)


def decay_unobserved(
    values: npt.ArrayLike, *, alpha: float, frames: int = 1, dtype: npt.DTypeLike = np.float32
) -> npt.NDArray[np.floating]:
    """Linear decay of every class but person for cells out of view; class axis last."""
    M = np.array(values, dtype=dtype, copy=True)
    keep = M[..., PERSON].copy()
    M = np.maximum(M - M.dtype.type(alpha * frames), 0.0)
    M[..., PERSON] = keep
    return M


def filtered_classes(values: npt.ArrayLike, *, threshold: float) -> npt.NDArray[np.uint8]:
    """argmax class where the largest value reaches `threshold`, else UNKNOWN; class axis last.

    Person wins ties (the conservative choice).
    """
    M = np.asarray(values, dtype=np.float32)
    others = M.copy()
    others[..., PERSON] = -1.0
    best = others.max(axis=-1)
    cls = others.argmax(axis=-1).astype(np.uint8)
    person = M[..., PERSON]
    person_wins = (person >= best) & (person >= threshold)
    out = np.where(best >= threshold, cls, np.uint8(UNKNOWN)).astype(np.uint8)
    out[person_wins] = PERSON
    return out


def known_bounds(classes: npt.ArrayLike, *, block: int = 1) -> tuple[int, int, int, int] | None:
    """Rows r0:r1 and columns c0:c1 holding every known (not UNKNOWN) cell of a class map,
    widened outwards to whole `block`s and clipped to the map; None when nothing is known."""
    if block < 1:
        raise ValueError("known_bounds: block must be >= 1")
    known = np.asarray(classes) != UNKNOWN
    rows = np.flatnonzero(known.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(known.any(axis=0))
    n_rows, n_cols = known.shape
    r0, c0 = (int(rows[0]) // block) * block, (int(cols[0]) // block) * block
    r1 = min(n_rows, -(-(int(rows[-1]) + 1) // block) * block)
    c1 = min(n_cols, -(-(int(cols[-1]) + 1) // block) * block)
    return r0, r1, c0, c1


@dataclass(frozen=True, slots=True)
class Observation:
    """One segmented frame, ready to map.

    Attributes:
        probs: softmax (C, h, w) float32 at the segmenter's output resolution.
        camera: intrinsics at that resolution.
        T_world_cam: 4x4 camera pose in the world (ENU).
        z_ground_m: ground height for this frame, `z_uav - agl`.
        agl_m: height of the camera above that ground, metres.
    """

    probs: F32
    camera: PinholeCamera
    T_world_cam: npt.NDArray[np.float64]
    z_ground_m: float
    agl_m: float

    def __post_init__(self) -> None:
        p = self.probs
        if not isinstance(p, np.ndarray) or p.ndim != 3 or p.shape[0] != NUM_CLASSES:
            shape = getattr(p, "shape", None)
            raise InvalidInputError(f"softmax: expected shape ({NUM_CLASSES}, h, w), got {shape}")
        if p.shape[1:] != (self.camera.height_px, self.camera.width_px):
            raise InvalidInputError(
                f"softmax: {p.shape[2]}x{p.shape[1]} does not match the camera's "
                f"{self.camera.width_px}x{self.camera.height_px}"
            )
        if not (math.isfinite(self.z_ground_m) and math.isfinite(self.agl_m) and self.agl_m > 0):
            raise InvalidInputError(f"agl: must be a positive number, got {self.agl_m!r}")


@dataclass(frozen=True, slots=True)
class StillCells:
    """Cells (map coordinates) that show a person or an animal, and how long the map has seen
    one standing on each: from the first sighting on that cell to the latest (out of view the
    value stays as last seen)."""

    rows: npt.NDArray[np.int32]
    cols: npt.NDArray[np.int32]
    seconds: npt.NDArray[np.float32]

    def seconds_in(self, block: tuple[int, int, int, int]) -> npt.NDArray[np.float32]:
        """(r1 - r0, c1 - c0) float32: each followed cell's seconds in the block, -1 elsewhere."""
        r0, r1, c0, c1 = block
        out = np.full((r1 - r0, c1 - c0), -1.0, dtype=np.float32)
        sel = (self.rows >= r0) & (self.rows < r1) & (self.cols >= c0) & (self.cols < c1)
        out[self.rows[sel] - r0, self.cols[sel] - c0] = self.seconds[sel]
        return out

    def as_dict(self) -> dict[tuple[int, int], float]:
        """{(row, col): seconds}, for tests and debugging."""
        return {
            (int(r), int(c)): float(s)
            for r, c, s in zip(self.rows, self.cols, self.seconds, strict=True)
        }


@dataclass(frozen=True, slots=True)
class MapSnapshot:
    """The filtered map in map coordinates, for spots, the UI and recordings.

    Attributes:
        classes: (N, N) uint8 class ids or UNKNOWN; row r is y = origin_y + (r + 0.5) * cell_m
            (north increases with the row), column c is x = origin_x + (c + 0.5) * cell_m.
        origin_xy_m: world position of the corner of cell (0, 0).
        cell_m: cell size.
        observed: (N, N) bool, cells updated by the latest frame.
        z_ground_m: ground height of the latest frame.
        stamp_ns: stamp of the latest frame.
        still: the cells that show a person or an animal, with how long the map has seen one
            standing on each (`StillCells`); None where nobody follows them.
    """

    classes: npt.NDArray[np.uint8]
    origin_xy_m: tuple[float, float]
    cell_m: float
    observed: npt.NDArray[np.bool_]
    z_ground_m: float
    stamp_ns: int
    still: StillCells | None = None

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, col) of the cell containing a world point (may be outside the map)."""
        col = int(math.floor((x_m - self.origin_xy_m[0]) / self.cell_m))
        row = int(math.floor((y_m - self.origin_xy_m[1]) / self.cell_m))
        return row, col

    def center_of(self, row: float, col: float) -> tuple[float, float]:
        """World xy of a cell centre."""
        return (
            self.origin_xy_m[0] + (col + 0.5) * self.cell_m,
            self.origin_xy_m[1] + (row + 0.5) * self.cell_m,
        )


class GroundMap:
    """The fused semantic ground map (docs/method.md §3 and §4).

    `update(obs, uav_xy_m, stamp_ns)` registers the map under the UAV, fuses one observation and
    returns per-stage timings; `snapshot()` gives the filtered classes in map coordinates.
    """

    def __init__(self, map_cfg: MapConfig | None = None, fusion_cfg: FusionConfig | None = None):
        self.map_cfg = map_cfg or MapConfig()
        self.fusion_cfg = fusion_cfg or FusionConfig()
        self.n = self.map_cfg.cells
        self.cell_m = float(self.map_cfg.cell_m)
        n = self.n
        #: stored class values as of each cell's last observation, ring coordinates (N, N, C)
        self._values = np.zeros((n, n, NUM_CLASSES), dtype=np.float32)
        self._best = np.zeros((n, n), dtype=np.float32)
        self._best_cls = np.zeros((n, n), dtype=np.uint8)
        self._person = np.zeros((n, n), dtype=np.float32)
        self._last_obs = np.zeros((n, n), dtype=np.int32)
        self._observed = np.zeros((n, n), dtype=bool)
        self.frame_index = 0
        #: world cell index (i east, j north) of map cell (0, 0); None before the first update
        self.origin_ij: tuple[int, int] | None = None
        self.z_ground_m = 0.0
        self.stamp_ns = 0
        self.observed_cells = 0
        self._lik = np.empty((0, 0, NUM_CLASSES), dtype=np.float32)
        #: the latest frame's footprint block (map coordinates), for the stillness tracking
        self._block: tuple[int, int, int, int] | None = None
        #: world cell box (i_lo, i_hi, j_lo, j_hi), half-open, holding every cell fused since it
        #: was last cleared (a superset; None: no cell holds evidence); `_classify` reads only it
        self._evidence: tuple[int, int, int, int] | None = None
        #: ring coordinates: first and latest stamp_ns a person or animal was seen on the cell
        #: while it went on showing one (first -1: nobody)
        self._still_first = np.full((n, n), -1, dtype=np.int64)
        self._still_last = np.zeros((n, n), dtype=np.int64)
        #: flat ring indices of every followed cell (and of some cleared since)
        self._still_active = np.zeros(0, dtype=np.int64)
        self._still_cells: StillCells | None = None
        self._still_frame = 0

    # -- registration -------------------------------------------------------------------------
    def origin_for(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Whole-cell origin that centres the map under a world point."""
        return (
            int(math.floor(x_m / self.cell_m)) - self.n // 2,
            int(math.floor(y_m / self.cell_m)) - self.n // 2,
        )

    def register(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Re-centre under the UAV: an exact whole-cell shift; entering cells become unknown.

        Returns:
            The shift (di, dj) in cells.
        """
        new = self.origin_for(x_m, y_m)
        old = self.origin_ij
        self.origin_ij = new
        if old is None:
            return (0, 0)
        self._clear_entering(old[0], new[0], axis=1)
        self._clear_entering(old[1], new[1], axis=0)
        if self._evidence is not None:  # cells off the map are cleared before they come back
            i_lo, i_hi, j_lo, j_hi = self._evidence
            i_lo, i_hi = max(i_lo, new[0]), min(i_hi, new[0] + self.n)
            j_lo, j_hi = max(j_lo, new[1]), min(j_hi, new[1] + self.n)
            self._evidence = (i_lo, i_hi, j_lo, j_hi) if i_lo < i_hi and j_lo < j_hi else None
        return (new[0] - old[0], new[1] - old[1])

    def _clear_entering(self, old0: int, new0: int, *, axis: int) -> None:
        n = self.n
        d = new0 - old0
        if d == 0:
            return
        if abs(d) >= n:
            idx = np.arange(n)
        elif d > 0:  # cells old0+n .. new0+n-1 enter
            idx = np.arange(old0 + n, new0 + n) % n
        else:  # cells new0 .. old0-1 enter
            idx = np.arange(new0, old0) % n
        if axis == 1:
            self._values[:, idx, :] = 0.0
            for a in (self._best, self._person, self._observed):
                a[:, idx] = 0
            self._last_obs[:, idx] = self.frame_index
            self._still_first[:, idx] = -1
        else:
            self._values[idx, :, :] = 0.0
            for a in (self._best, self._person, self._observed):
                a[idx, :] = 0
            self._last_obs[idx, :] = self.frame_index
            self._still_first[idx, :] = -1

    # -- projection + fusion ------------------------------------------------------------------
    def _max_range_m(self, agl_m: float) -> float:
        """How far from below the camera a ground point is still mapped, metres."""
        return min(self.map_cfg.max_range_agl_factor * agl_m, self.map_cfg.max_range_m)

    def footprint_block(self, obs: Observation) -> tuple[int, int, int, int] | None:
        """Map-coordinate bounding box (r0, r1, c0, c1) of the footprint, clipped to the map."""
        if self.origin_ij is None:
            raise InvalidInputError("map: register before projecting")
        max_range = self._max_range_m(obs.agl_m)
        xy = footprint_on_ground(obs.camera, obs.T_world_cam, obs.z_ground_m, max_range_m=max_range)
        i0, j0 = self.origin_ij
        c0 = int(math.floor(xy[:, 0].min() / self.cell_m)) - i0
        c1 = int(math.floor(xy[:, 0].max() / self.cell_m)) - i0 + 1
        r0 = int(math.floor(xy[:, 1].min() / self.cell_m)) - j0
        r1 = int(math.floor(xy[:, 1].max() / self.cell_m)) - j0 + 1
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, self.n), min(r1, self.n)
        if c1 <= c0 or r1 <= r0:
            return None
        return r0, r1, c0, c1

    def update(
        self, obs: Observation, uav_xy_m: tuple[float, float], stamp_ns: int
    ) -> dict[str, float]:
        """Register under the UAV, project the observation (`s = [K|0] T_cam_world m~` per cell
        centre, nearest pixel) and fuse it.

        Returns:
            Stage timings in milliseconds: register, footprint, fuse (projection + fusion).
        """
        t0 = perf_counter()
        self.frame_index += 1
        self.register(*uav_xy_m)
        self._observed[:] = False
        t1 = perf_counter()
        block = self.footprint_block(obs)
        t2 = perf_counter()
        self.observed_cells = 0
        self._block = block
        if block is not None:
            self._grow_evidence(block)
            self.observed_cells = self._fuse_block(obs, block)
        t3 = perf_counter()
        self.z_ground_m, self.stamp_ns = obs.z_ground_m, stamp_ns
        return {
            "register": (t1 - t0) * 1e3,
            "footprint": (t2 - t1) * 1e3,
            "fuse": (t3 - t2) * 1e3,
        }

    def _grow_evidence(self, block: tuple[int, int, int, int]) -> None:
        assert self.origin_ij is not None
        i0, j0 = self.origin_ij
        r0, r1, c0, c1 = block
        box = (i0 + c0, i0 + c1, j0 + r0, j0 + r1)
        if self._evidence is not None:
            e = self._evidence
            box = (min(e[0], box[0]), max(e[1], box[1]), min(e[2], box[2]), max(e[3], box[3]))
        self._evidence = box

    def _fuse_block(self, obs: Observation, block: tuple[int, int, int, int]) -> int:
        assert self.origin_ij is not None
        fc = self.fusion_cfg
        cam = obs.camera
        i0, j0 = self.origin_ij
        T_cam_world = np.linalg.inv(obs.T_world_cam)
        R = np.ascontiguousarray(T_cam_world[:3, :3])
        t = T_cam_world[:3, 3] + R[:, 2] * obs.z_ground_m
        max_range = self._max_range_m(obs.agl_m)
        probs = np.ascontiguousarray(obs.probs, dtype=np.float32)
        C, h, w = probs.shape
        if self._lik.shape != (h, w, C):
            self._lik = np.empty((h, w, C), dtype=np.float32)
        rule = {"off": 0, "literal": 1, "certain": 2}[fc.person_rule]
        _kernels.prepare_likelihood(probs, rule, self._lik)
        r0, r1, c0, c1 = block
        return int(
            _kernels.fuse_footprint(
                self._values,
                self._best,
                self._best_cls,
                self._person,
                self._last_obs,
                self._observed,
                self._lik,
                r0,
                r1,
                c0,
                c1,
                i0,
                j0,
                self.cell_m,
                R,
                np.ascontiguousarray(t),
                cam.fx,
                cam.fy,
                cam.cx,
                cam.cy,
                np.asarray(cam.dist, dtype=np.float64),
                float(obs.T_world_cam[0, 3]),
                float(obs.T_world_cam[1, 3]),
                max_range * max_range,
                self.frame_index,
                fc.alpha,
                fc.prior_floor,
            )
        )

    # -- read-out -----------------------------------------------------------------------------
    def _unroll(self, ring: np.ndarray, axes: tuple[int, int] = (0, 1)) -> np.ndarray:
        """Ring coordinates -> map coordinates (rows, cols on `axes`)."""
        if self.origin_ij is None:
            return ring
        i0, j0 = self.origin_ij
        r = j0 % self.n
        c = i0 % self.n
        if r == 0 and c == 0:
            return ring
        return np.roll(ring, shift=(-r, -c), axis=axes)

    def classes(self) -> npt.NDArray[np.uint8]:
        """Filtered classes (N, N) in map coordinates, UNKNOWN below the evidence threshold."""
        return self._classify()[0]

    def _classify(self) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.bool_]]:
        i0, j0 = self.origin_ij or (0, 0)
        out_cls = np.empty((self.n, self.n), dtype=np.uint8)
        out_obs = np.empty((self.n, self.n), dtype=bool)
        idx = np.arange(self.n)
        thr = self.map_cfg.evidence_threshold
        alpha = self.fusion_cfg.alpha
        # the whole map, unless only the evidence box can hold a class: a cell never fused since
        # it was cleared (best = person = 0, not observed, age >= 0) is UNKNOWN, as
        # eff = -alpha * age <= 0 < thr
        r_lo, r_hi, c_lo, c_hi = 0, self.n, 0, self.n
        if np.float32(thr) > 0 and 0 <= np.float32(alpha) < np.inf and self.origin_ij is not None:
            r_lo = r_hi = c_lo = c_hi = 0
            if self._evidence is not None:
                i_lo, i_hi, j_lo, j_hi = self._evidence
                c_lo, c_hi = max(i_lo - i0, 0), min(i_hi - i0, self.n)
                r_lo, r_hi = max(j_lo - j0, 0), min(j_hi - j0, self.n)
        _kernels.classify_unroll_window(
            self._best,
            self._best_cls,
            self._person,
            self._last_obs,
            self._observed,
            (j0 + idx) % self.n,
            (i0 + idx) % self.n,
            self.frame_index,
            alpha,
            thr,
            r_lo,
            r_hi,
            c_lo,
            c_hi,
            out_cls,
            out_obs,
        )
        return out_cls, out_obs

    def probabilities(self) -> F32:
        """Effective (decayed) class values (N, N, C) in map coordinates; slow, for tests and UI."""
        age = (self.frame_index - self._last_obs).astype(np.float32)
        vals = np.maximum(self._values - np.float32(self.fusion_cfg.alpha) * age[..., None], 0.0)
        vals[..., PERSON] = self._values[..., PERSON]
        return np.ascontiguousarray(self._unroll(vals))

    def snapshot(self) -> MapSnapshot:
        """The filtered map in map coordinates."""
        i0, j0 = self.origin_ij or (-(self.n // 2), -(self.n // 2))
        classes, observed = self._classify()
        if self._still_frame != self.frame_index:
            self._track_still(classes, observed)
        return MapSnapshot(
            classes=classes,
            origin_xy_m=(i0 * self.cell_m, j0 * self.cell_m),
            cell_m=self.cell_m,
            observed=observed,
            z_ground_m=self.z_ground_m,
            stamp_ns=self.stamp_ns,
            still=self._still_cells,
        )

    def _track_still(self, classes: npt.NDArray[np.uint8], observed: npt.NDArray[np.bool_]) -> None:
        """Follow the person and animal cells of the latest frame: a cell keeps its first
        sighting while it goes on showing one; it is dropped once observed clear for longer than
        `STILL_GRACE_NS` (a missed detection is not a person walking off) or when it leaves the
        map. `snapshot()` runs it once per update (the pipeline takes a snapshot every frame)."""
        self._still_frame = self.frame_index
        i0, j0 = self.origin_ij or (0, 0)
        r0, r1, c0, c1 = self._block if self._block is not None else (0, 0, 0, 0)
        self._still_active, rows, cols, secs = _kernels.track_still(
            classes,
            observed,
            r0,
            r1,
            c0,
            c1,
            i0,
            j0,
            _STILL_IDS,
            self._still_first,
            self._still_last,
            self._still_active,
            self.stamp_ns,
            STILL_GRACE_NS,
        )
        self._still_cells = StillCells(rows, cols, secs)
