"""The segmenter protocol: a frame in, a softmax over the 20 classes at model resolution out."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from safeland.core.camera import PinholeCamera

if TYPE_CHECKING:
    from safeland.core.pipeline import Frame

__all__ = ["Segmentation", "Segmenter"]


@dataclass(frozen=True, slots=True)
class Segmentation:
    """A segmenter's output.

    Attributes:
        probs: softmax (C, h, w) float32 over the 20 classes.
        camera: the frame's camera at (w, h), so the pipeline projects at this resolution.
    """

    probs: npt.NDArray[np.float32]
    camera: PinholeCamera


@runtime_checkable
class Segmenter(Protocol):
    """Anything that turns a frame into a `Segmentation`."""

    name: str

    def segment(self, frame: Frame) -> Segmentation:
        """Segment one frame.

        Raises:
            SegmentationError: the frame lacks what this backend needs (image, truth).
        """
        ...
