"""Evaluation of a segmenter on labelled aerial images: mIoU, per-class IoU, pixel accuracy, and
what a landing needs: safe-ground IoU and whether the spot finder finds room where the labels do.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import CLASS_NAMES, DEFAULT_SAFE_CLASSES, NUM_CLASSES, UNKNOWN, Cls
from safeland.core.mapping import MapSnapshot
from safeland.core.spots import check_zone, find_candidates, select_spot
from safeland.segmentation.data import LabelledImage

__all__ = [
    "ConfusionMatrix",
    "PersonInstances",
    "SpotAgreement",
    "SpotSettings",
    "evaluate_images",
    "upsample_argmax",
]


def upsample_argmax(
    probs: npt.NDArray[np.float32], width_px: int, height_px: int
) -> npt.NDArray[np.uint8]:
    """Class ids at (height, width) from a (C, h, w) softmax: bilinear per channel, then argmax.

    Only for scoring against full-resolution labels; the pipeline itself never upsamples.
    """
    c, h, w = probs.shape
    hwc = np.ascontiguousarray(probs.transpose(1, 2, 0))
    # cv2.resize takes at most 512 channels; 20 is fine
    up = cv2.resize(hwc, (width_px, height_px), interpolation=cv2.INTER_LINEAR)
    if up.ndim == 2:
        up = up[:, :, None]
    return up.argmax(axis=2).astype(np.uint8)


class ConfusionMatrix:
    """Accumulates a (C, C) confusion matrix, rows = truth, columns = prediction; 255 ignored."""

    def __init__(self, num_classes: int = NUM_CLASSES) -> None:
        self.n = num_classes
        self.m = np.zeros((num_classes, num_classes), dtype=np.int64)
        self.images = 0

    def add(self, truth: npt.NDArray[np.uint8], pred: npt.NDArray[np.uint8]) -> None:
        """Add one image's truth and prediction (same shape)."""
        t = truth.ravel().astype(np.int64)
        p = pred.ravel().astype(np.int64)
        ok = t < self.n
        self.m += np.bincount(t[ok] * self.n + p[ok], minlength=self.n * self.n).reshape(
            self.n, self.n
        )
        self.images += 1

    def safe_ground(self, safe_classes: Sequence[int] = DEFAULT_SAFE_CLASSES) -> dict[str, Any]:
        """Safe ground (the safe classes as one class) against everything else, in percent:
        `{"safe_ground_iou", "safe_ground_recall", "safe_ground_precision"}` (None where the
        truth, or the prediction for precision, has no safe pixel)."""
        s = np.asarray(sorted(set(int(c) for c in safe_classes)), dtype=np.int64)
        tp = float(self.m[np.ix_(s, s)].sum())
        gt = float(self.m[s, :].sum())
        pr = float(self.m[:, s].sum())
        union = gt + pr - tp

        def pct(num: float, den: float) -> float | None:
            return round(100.0 * num / den, 2) if den > 0 else None

        return {
            "safe_ground_iou": pct(tp, union) if gt > 0 else None,
            "safe_ground_recall": pct(tp, gt),
            "safe_ground_precision": pct(tp, pr),
        }

    def summary(self) -> dict[str, Any]:
        """`{"miou", "per_class", "pixel_accuracy", "images", ...}`, IoU and accuracy in percent.

        mIoU averages the classes present in the truth; `per_class` lists those classes only.
        """
        tp = np.diag(self.m).astype(np.float64)
        gt = self.m.sum(axis=1).astype(np.float64)
        pr = self.m.sum(axis=0).astype(np.float64)
        union = gt + pr - tp
        present = gt > 0
        iou = np.where(union > 0, tp / np.maximum(union, 1), 0.0) * 100.0
        recall = np.where(gt > 0, tp / np.maximum(gt, 1), 0.0) * 100.0
        names = CLASS_NAMES[: self.n]
        per_class = {names[c]: round(float(iou[c]), 2) for c in range(self.n) if present[c]}
        per_class_recall = {
            names[c]: round(float(recall[c]), 2) for c in range(self.n) if present[c]
        }
        p = int(Cls.PERSON)
        return {
            "miou": round(float(iou[present].mean()), 2) if present.any() else 0.0,
            "per_class": per_class,
            "pixel_accuracy": round(float(tp.sum() / max(gt.sum(), 1) * 100.0), 2),
            "images": self.images,
            "person_iou": round(float(iou[p]), 2) if present[p] else None,
            "person_recall": round(float(recall[p]), 2) if present[p] else None,
            "person_precision": round(float(tp[p] / pr[p] * 100.0), 2) if pr[p] > 0 else None,
            "per_class_recall": per_class_recall,
            "scored_pixels": int(gt.sum()),
        }


class PersonInstances:
    """Object-level person recall: a labelled person (a connected blob of person pixels, at least
    `min_px` pixels) counts as found when any pixel inside it is predicted person. That is what the
    map's conservative person rule needs: one person cell in the landing zone stops the descent."""

    def __init__(self, *, min_px: int = 16) -> None:
        self.min_px = min_px
        self.people = 0
        self.found = 0

    def add(self, truth: npt.NDArray[np.uint8], pred: npt.NDArray[np.uint8]) -> None:
        """Add one image's truth and prediction (same shape)."""
        mask = (truth == Cls.PERSON).astype(np.uint8)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        hit = pred == Cls.PERSON
        for k in range(1, n):
            if stats[k, cv2.CC_STAT_AREA] < self.min_px:
                continue
            self.people += 1
            if hit[lab == k].any():
                self.found += 1

    def summary(self) -> dict[str, Any]:
        """`{"people", "found", "recall"}` (recall in percent, None without people)."""
        rec = round(100.0 * self.found / self.people, 2) if self.people else None
        return {"people": self.people, "found": self.found, "recall": rec}


@dataclass(frozen=True, slots=True)
class SpotSettings:
    """How a labelled frame becomes a ground grid for the spot finder.

    The frames carry no pose, height or intrinsics, so the image plane is taken as a nadir view
    over flat ground from `altitude_m` through a camera of `hfov_deg` across the image width:
    metres per pixel = 2 h tan(hfov / 2) / width, the same for both axes (30 m and 60 degrees:
    0.054 m/px for a 640 px frame, a 35 x 23 m view of a TU Graz frame; that dataset was flown at
    5 to 30 m). Not the pipeline's 15 m search altitude: one frame from 15 m (17 x 12 m) never
    holds a 6 m free disc in these scenes (graz_seq6: largest clearance 2.1 m), the map builds
    that room from many frames. The grid is resampled (nearest) to the map's cells and the
    pipeline's own spot finder (`safeland.core.spots.find_candidates`) runs on it. For an oblique
    frame (Aeroscapes) the scale is only right near the image centre.

    Attributes:
        altitude_m: assumed height above the ground.
        hfov_deg: assumed horizontal field of view across the image width.
        cell_m: the ground map's cell size.
        r_safe_m: the spot's required clearance (the pipeline's `spots.r_safe_m`).
        safe_classes: the landable classes (the pipeline's `spots.safe_classes`).
        m_per_px: a fixed ground sampling distance instead (0 = from altitude and hfov).
    """

    altitude_m: float = 30.0
    hfov_deg: float = 60.0
    cell_m: float = 0.25
    r_safe_m: float = 3.0
    safe_classes: tuple[int, ...] = tuple(int(c) for c in DEFAULT_SAFE_CLASSES)
    m_per_px: float = 0.0

    def __post_init__(self) -> None:
        for name in ("altitude_m", "cell_m", "r_safe_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SpotSettings: {name} must be positive, got {v!r}")
        if not (0.0 < self.hfov_deg < 179.0):
            raise ValueError(f"SpotSettings: hfov_deg must be in (0, 179), got {self.hfov_deg!r}")
        if not (math.isfinite(self.m_per_px) and self.m_per_px >= 0):
            raise ValueError(f"SpotSettings: m_per_px must be >= 0, got {self.m_per_px!r}")

    def gsd_m(self, width_px: int) -> float:
        """Metres per pixel of an image `width_px` wide."""
        if self.m_per_px > 0:
            return self.m_per_px
        return 2.0 * self.altitude_m * math.tan(math.radians(self.hfov_deg) / 2.0) / width_px

    def to_json(self) -> dict[str, Any]:
        """Plain dict (class names, not ids)."""
        return {
            "altitude_m": self.altitude_m,
            "hfov_deg": self.hfov_deg,
            "cell_m": self.cell_m,
            "r_safe_m": self.r_safe_m,
            "safe_classes": [CLASS_NAMES[c] for c in self.safe_classes],
            "m_per_px": self.m_per_px or None,
        }


def ground_grid(ids: npt.NDArray[np.uint8], settings: SpotSettings) -> MapSnapshot:
    """A (H, W) class image as a one-frame map snapshot at the map's cell size (nearest);
    ignored / unlabelled pixels (255) become UNKNOWN cells, which are never safe."""
    H, W = ids.shape
    scale = settings.gsd_m(W) / settings.cell_m
    w, h = max(1, round(W * scale)), max(1, round(H * scale))
    cells = np.asarray(cv2.resize(ids, (w, h), interpolation=cv2.INTER_NEAREST), dtype=np.uint8)
    return MapSnapshot(
        classes=cells,
        origin_xy_m=(0.0, 0.0),
        cell_m=settings.cell_m,
        observed=cells != UNKNOWN,
        z_ground_m=0.0,
        stamp_ns=0,
    )


class SpotAgreement:
    """Does the spot finder, run on the model's output, find room where the labels have some?

    Per frame: candidates on the labels' grid and on the prediction's grid (`ground_grid`).
    Counted: frames whose labels give a spot (`spot_frames`), of those the frames where the
    prediction gives one too (`spot_found`; their share is `spot_recall`); frames where the
    prediction selects a spot (`spot_selected`, the pipeline's choice: largest clearance) and of
    those the ones whose r_safe zone the labels show free of any labelled non-safe pixel
    (`spot_selected_safe`; the share is `spot_precision`: a selected spot outside it would land
    on something the labels say is not landable).
    """

    def __init__(self, settings: SpotSettings | None = None) -> None:
        self.settings = settings or SpotSettings()
        self.frames = 0
        self.truth_frames = 0
        self.found = 0
        self.selected = 0
        self.selected_safe = 0

    def add(self, truth: npt.NDArray[np.uint8], pred: npt.NDArray[np.uint8]) -> None:
        """Add one image's truth and prediction (same shape)."""
        st = self.settings
        t_snap = ground_grid(truth, st)
        p_snap = ground_grid(pred, st)
        t_spots = find_candidates(t_snap, safe_classes=st.safe_classes, r_safe_m=st.r_safe_m)
        p_spots = find_candidates(p_snap, safe_classes=st.safe_classes, r_safe_m=st.r_safe_m)
        self.frames += 1
        if t_spots:
            self.truth_frames += 1
            self.found += bool(p_spots)
        sel = select_spot(p_spots, safe_classes=st.safe_classes)
        if sel is not None:
            self.selected += 1
            zc = check_zone(
                t_snap, sel.x_m, sel.y_m, r_safe_m=st.r_safe_m, safe_classes=st.safe_classes
            )
            self.selected_safe += not zc.has_unsafe

    def summary(self) -> dict[str, Any]:
        """Counts and shares (percent; None where there is nothing to divide by)."""

        def pct(num: int, den: int) -> float | None:
            return round(100.0 * num / den, 2) if den else None

        return {
            "spot_frames": self.truth_frames,
            "spot_found": self.found,
            "spot_recall": pct(self.found, self.truth_frames),
            "spot_selected": self.selected,
            "spot_selected_safe": self.selected_safe,
            "spot_precision": pct(self.selected_safe, self.selected),
        }


class _Scores:
    """Everything scored over one set of images."""

    def __init__(self, spots: SpotSettings) -> None:
        self.cm = ConfusionMatrix()
        self.people = PersonInstances()
        self.spots = SpotAgreement(spots)

    def add(self, truth: npt.NDArray[np.uint8], pred: npt.NDArray[np.uint8]) -> None:
        self.cm.add(truth, pred)
        self.people.add(truth, pred)
        self.spots.add(truth, pred)

    def summary(self) -> dict[str, Any]:
        return {
            **self.cm.summary(),
            **self.cm.safe_ground(self.spots.settings.safe_classes),
            **self.spots.summary(),
            "person_instances": self.people.summary(),
        }


def evaluate_images(
    probs_of: Callable[[npt.NDArray[np.uint8]], npt.NDArray[np.float32]],
    images: Iterable[LabelledImage],
    *,
    by_sequence: bool = True,
    progress: Any = None,
    spots: SpotSettings | None = None,
) -> dict[str, Any]:
    """Score `probs_of(image_bgr) -> (C, h, w)` on labelled images.

    Returns the summary of all images (`ConfusionMatrix.summary`, `safe_ground`,
    `SpotAgreement.summary`, `person_instances`, `spot_settings`), with
    `"sequences": {name: summary}` when `by_sequence`.
    """
    settings = spots or SpotSettings()
    total = _Scores(settings)
    seqs: dict[str, _Scores] = {}
    for item in images:
        probs = probs_of(item.image)
        H, W = item.labels.shape
        pred = upsample_argmax(probs, W, H)
        total.add(item.labels, pred)
        if by_sequence:
            seq = item.name.split("/")[0]
            seqs.setdefault(seq, _Scores(settings)).add(item.labels, pred)
        if progress is not None:
            progress.update(1)
    out = total.summary()
    out["spot_settings"] = settings.to_json()
    if by_sequence:
        out["sequences"] = {k: sc.summary() for k, sc in sorted(seqs.items())}
    return out
