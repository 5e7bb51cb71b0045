"""Labelled aerial folders: `NAME/images/*.jpg` with `NAME/labels/*.png`; dataset from NAME."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.errors import SegmentationError
from safeland.segmentation.labels import dataset_of, map_labels

__all__ = ["LabelledImage", "find_pairs", "find_sequences", "load_pair"]


@dataclass(frozen=True, slots=True)
class LabelledImage:
    """One image with unified labels.

    Attributes:
        name: "<sequence>/<stem>".
        image: BGR uint8 (H, W, 3).
        labels: unified class ids (H, W) uint8, 255 = ignore.
    """

    name: str
    image: npt.NDArray[np.uint8]
    labels: npt.NDArray[np.uint8]


def find_sequences(root: str | Path) -> list[Path]:
    """`root` itself when it holds `images/`, else its sub-folders that do (sorted).

    Raises:
        SegmentationError: no such folder, or no labelled sequence in it.
    """
    r = Path(root)
    if not r.is_dir():
        raise SegmentationError(f"{r}: no such folder")
    if (r / "images").is_dir() and (r / "labels").is_dir():
        return [r]
    seqs = sorted(p for p in r.iterdir() if (p / "images").is_dir() and (p / "labels").is_dir())
    if not seqs:
        raise SegmentationError(
            f"{r}: no labelled sequence (expected */images/*.jpg, */labels/*.png)"
        )
    return seqs


def find_pairs(seq: Path) -> list[tuple[Path, Path]]:
    """(image, label) paths of one sequence, matched by stem; images without a label are skipped."""
    pairs = []
    for img in sorted((seq / "images").iterdir()):
        if img.suffix.lower() not in (".jpg", ".jpeg", ".png"):
            continue
        lab = seq / "labels" / (img.stem + ".png")
        if lab.is_file():
            pairs.append((img, lab))
    return pairs


def load_pair(image_path: Path, label_path: Path, dataset: str | None = None) -> LabelledImage:
    """Read one pair and map its labels onto the unified classes (same size as the image).

    Raises:
        SegmentationError: unreadable file, or a label image that is not single-channel.
    """
    ds = dataset or dataset_of(image_path.parent.parent.name)
    img = cv2.imread(str(image_path), cv2.IMREAD_COLOR)
    if img is None:
        raise SegmentationError(f"{image_path}: cannot read image")
    lab = cv2.imread(str(label_path), cv2.IMREAD_UNCHANGED)
    if lab is None:
        raise SegmentationError(f"{label_path}: cannot read label image")
    if lab.ndim != 2:
        raise SegmentationError(f"{label_path}: label image must be single-channel class indices")
    ids = map_labels(np.asarray(lab, dtype=np.uint8), ds)
    if ids.shape != img.shape[:2]:
        # a label of another size than its image: nearest-neighbour to the image
        ids = np.asarray(
            cv2.resize(ids, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_NEAREST),
            dtype=np.uint8,
        )
    name = f"{image_path.parent.parent.name}/{image_path.stem}"
    return LabelledImage(name, np.asarray(img, dtype=np.uint8), ids)


def iter_folder(root: str | Path) -> Iterator[LabelledImage]:
    """Every labelled image under an aerial folder, sequence by sequence."""
    for seq in find_sequences(root):
        ds = dataset_of(seq.name)
        for img, lab in find_pairs(seq):
            yield load_pair(img, lab, ds)
