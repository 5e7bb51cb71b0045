"""Segmentation backends behind one protocol (docs/method.md §1).

`make_segmenter(cfg)` builds one from a `SegmentationConfig`: truth, noisy (simulator), model (the
shipped SegFormer), segformer (a `save_pretrained` folder), onnx (an ONNX export). Model backends
import torch / onnxruntime lazily.
"""

from __future__ import annotations

from safeland.core.segmenter import Segmentation, Segmenter
from safeland.segmentation.factory import BACKENDS, make_segmenter
from safeland.segmentation.preprocess import Preprocessing
from safeland.segmentation.truth import TruthSegmenter, one_hot_downsample

__all__ = [
    "BACKENDS",
    "Preprocessing",
    "Segmentation",
    "Segmenter",
    "TruthSegmenter",
    "make_segmenter",
    "one_hot_downsample",
]
