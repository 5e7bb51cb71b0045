"""Preprocessing that travels with a model: input size, colour order, normalisation.

It is stored as ``safeland_preprocessing.json`` next to the weights, so every backend (torch,
onnxruntime) and the trainer prepare images the same way. Written by hand rather than with
`SegformerImageProcessor`, which needs PIL or torchvision.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import CLASS_NAMES, NUM_CLASSES
from safeland.core.errors import SegmentationError

__all__ = ["PREPROCESSING_FILE", "Preprocessing", "check_image"]

#: File name of the preprocessing next to a model's weights.
PREPROCESSING_FILE = "safeland_preprocessing.json"
_FORMAT = "safeland-segmentation/1"
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def check_image(image: object, *, who: str) -> npt.NDArray[np.uint8]:
    """Return `image` as a (H, W, 3) uint8 BGR array.

    Raises:
        SegmentationError: not a numpy array, not uint8, not 3 channels, or empty.
    """
    if not isinstance(image, np.ndarray):
        raise SegmentationError(f"{who}: image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise SegmentationError(f"{who}: image must be uint8 BGR, got dtype {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise SegmentationError(f"{who}: image must be (H, W, 3) BGR, got shape {image.shape}")
    if image.shape[0] < 32 or image.shape[1] < 32:
        raise SegmentationError(f"{who}: image {image.shape[1]}x{image.shape[0]} is too small")
    return image


@dataclass(frozen=True, slots=True)
class Preprocessing:
    """How images are prepared for a model and what its output means.

    Attributes:
        max_side_px: a larger image is scaled down so its longer side is this many pixels.
        multiple_px: each side is then rounded to a multiple of this (the encoder's total stride).
        width_px, height_px: when both are > 0, a fixed input size instead (aspect not kept).
        mean, std: per-channel RGB normalisation after scaling to [0, 1] (ImageNet by default).
        output_stride: the model's output is 1/output_stride of its input (4 for SegFormer).
        class_names: the output channels' classes, in order (the 20 unified classes).
    """

    max_side_px: int = 640
    multiple_px: int = 32
    width_px: int = 0
    height_px: int = 0
    mean: tuple[float, float, float] = _IMAGENET_MEAN
    std: tuple[float, float, float] = _IMAGENET_STD
    output_stride: int = 4
    class_names: tuple[str, ...] = field(default=CLASS_NAMES)

    def __post_init__(self) -> None:
        if self.max_side_px < self.multiple_px or self.multiple_px < 1:
            raise SegmentationError("preprocessing: need max_side_px >= multiple_px >= 1")
        if (self.width_px > 0) != (self.height_px > 0):
            raise SegmentationError("preprocessing: give both width_px and height_px, or neither")
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise SegmentationError("preprocessing: mean and std need 3 values, std > 0")
        if self.output_stride < 1:
            raise SegmentationError("preprocessing: output_stride must be >= 1")

    @property
    def num_labels(self) -> int:
        """Number of output channels."""
        return len(self.class_names)

    def check_labels(self, num_labels: int, *, who: str) -> None:
        """Raise `SegmentationError` unless the model has the 20 unified classes."""
        if num_labels != NUM_CLASSES:
            raise SegmentationError(
                f"{who}: model has {num_labels} labels; SafeLand needs the {NUM_CLASSES} unified "
                f"classes ({', '.join(CLASS_NAMES[:3])}, ...) or a label map "
                "(label_map.toml in the model folder, --label-map, segmentation.label_map)"
            )
        if tuple(self.class_names) != CLASS_NAMES:
            raise SegmentationError(
                f"{who}: its {PREPROCESSING_FILE} lists other classes than the {NUM_CLASSES} "
                "unified ones, in another order"
            )

    def input_size(self, width_px: int, height_px: int) -> tuple[int, int]:
        """The model's input (width, height) for an image of this size."""
        if self.width_px > 0:
            return self.width_px, self.height_px
        s = min(1.0, self.max_side_px / max(width_px, height_px))  # never upscale
        m = self.multiple_px

        def fit(v: int) -> int:
            return max(m, int(round(v * s / m)) * m)

        return fit(width_px), fit(height_px)

    def prepare(self, image_bgr: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """BGR uint8 (H, W, 3) -> normalised RGB (1, 3, h, w) float32 at the input size."""
        H, W = image_bgr.shape[:2]
        w, h = self.input_size(W, H)
        img: npt.NDArray[np.uint8] = image_bgr
        if (w, h) != (W, H):
            interp = cv2.INTER_AREA if w < W else cv2.INTER_LINEAR
            img = np.asarray(cv2.resize(img, (w, h), interpolation=interp), dtype=np.uint8)
        return self.normalize(img)[None]

    def normalize(self, image_bgr: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """BGR uint8 (h, w, 3) -> normalised RGB (3, h, w) float32 (no resizing).

        Through a 256-entry table per channel, computed with the same float32 operations as
        `(v / 255 - mean) / std` elementwise (bit-identical; 5.6 -> 1.6 ms at 512 x 512)."""
        h, w = image_bgr.shape[:2]
        levels = np.arange(256, dtype=np.float32) * np.float32(1.0 / 255.0)
        out = np.empty((3, h, w), dtype=np.float32)
        for c in range(3):  # RGB out of BGR in
            lut = (levels - np.float32(self.mean[c])) / np.float32(self.std[c])
            np.take(lut, image_bgr[:, :, 2 - c], out=out[c])
        return out

    def to_json(self) -> str:
        """The JSON written next to the weights."""
        d: dict[str, Any] = {"format": _FORMAT, **asdict(self)}
        d["class_names"] = list(self.class_names)
        return json.dumps(d, indent=2) + "\n"

    def save(self, folder: str | Path) -> Path:
        """Write `safeland_preprocessing.json` into `folder`."""
        p = Path(folder) / PREPROCESSING_FILE
        p.write_text(self.to_json(), encoding="utf-8")
        return p

    @classmethod
    def load(cls, folder: str | Path) -> Preprocessing:
        """Read the preprocessing of a model folder; the defaults when the folder has none.

        Raises:
            SegmentationError: the file exists but is not valid.
        """
        p = Path(folder) / PREPROCESSING_FILE
        if not p.is_file():
            return cls()
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise SegmentationError(f"{p}: cannot read preprocessing ({err})") from err
        if not isinstance(d, dict) or d.pop("format", None) != _FORMAT:
            raise SegmentationError(f"{p}: not a {_FORMAT} preprocessing file")
        try:
            return cls(
                max_side_px=int(d.get("max_side_px", 640)),
                multiple_px=int(d.get("multiple_px", 32)),
                width_px=int(d.get("width_px", 0)),
                height_px=int(d.get("height_px", 0)),
                mean=tuple(float(v) for v in d.get("mean", _IMAGENET_MEAN)),  # type: ignore[arg-type]
                std=tuple(float(v) for v in d.get("std", _IMAGENET_STD)),  # type: ignore[arg-type]
                output_stride=int(d.get("output_stride", 4)),
                class_names=tuple(str(v) for v in d.get("class_names", CLASS_NAMES)),
            )
        except (TypeError, ValueError) as err:
            raise SegmentationError(f"{p}: bad preprocessing value ({err})") from err
