"""Evaluation of a segmenter on labelled aerial images: mIoU, per-class IoU, pixel accuracy."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import CLASS_NAMES, NUM_CLASSES, Cls
from safeland.segmentation.data import LabelledImage

__all__ = ["ConfusionMatrix", "PersonInstances", "evaluate_images", "upsample_argmax"]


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


def evaluate_images(
    probs_of: Callable[[npt.NDArray[np.uint8]], npt.NDArray[np.float32]],
    images: Iterable[LabelledImage],
    *,
    by_sequence: bool = True,
    progress: Any = None,
) -> dict[str, Any]:
    """Score `probs_of(image_bgr) -> (C, h, w)` on labelled images.

    Returns the summary of all images, with `"sequences": {name: summary}` when `by_sequence`.
    """
    total = ConfusionMatrix()
    people = PersonInstances()
    seqs: dict[str, tuple[ConfusionMatrix, PersonInstances]] = {}
    for item in images:
        probs = probs_of(item.image)
        H, W = item.labels.shape
        pred = upsample_argmax(probs, W, H)
        total.add(item.labels, pred)
        people.add(item.labels, pred)
        if by_sequence:
            seq = item.name.split("/")[0]
            cm, pi = seqs.setdefault(seq, (ConfusionMatrix(), PersonInstances()))
            cm.add(item.labels, pred)
            pi.add(item.labels, pred)
        if progress is not None:
            progress.update(1)
    out = total.summary()
    out["person_instances"] = people.summary()
    if by_sequence:
        out["sequences"] = {
            k: {**cm.summary(), "person_instances": pi.summary()}
            for k, (cm, pi) in sorted(seqs.items())
        }
    return out
