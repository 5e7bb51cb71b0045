"""`make_segmenter(cfg)`: the one place that turns a `SegmentationConfig` into a backend."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from ..config import SegmentationConfig
from ..errors import SegmentationError
from .base import Segmenter
from .truth import TruthSegmenter

__all__ = ["BACKENDS", "make_segmenter"]

#: Backend names `make_segmenter` accepts (the values of `segmentation.backend`).
BACKENDS = ("truth", "noisy", "model", "segformer", "onnx")

#: Where the simulator's noisy segmenter lives ("module:class"); it takes keyword arguments.
NOISY_SEGMENTER = "safeland.sim.segmenters:NoisySegmenter"


def make_segmenter(cfg: SegmentationConfig, **kwargs: Any) -> Segmenter:
    """Build the configured segmenter.

    Backends: "truth" (the frame's truth ids at 1/4), "noisy" (the simulator's noisy truth; extra
    keyword arguments such as `seed` go to it), "model" (the shipped model, onnxruntime, or torch
    when onnxruntime is missing; `model_path` may name another model folder), "segformer" (a
    `save_pretrained` folder in `model_path`), "onnx" (an .onnx file, or a folder holding
    model.onnx, in `model_path`). Threads come from `cfg.threads`.

    Raises:
        SegmentationError: unknown backend, missing model path, or a model that cannot be loaded.
    """
    backend = cfg.backend
    if backend == "truth":
        return TruthSegmenter(downsample=int(kwargs.get("downsample", 4)))
    if backend == "noisy":
        mod_name, cls_name = NOISY_SEGMENTER.split(":")
        try:
            cls = getattr(importlib.import_module(mod_name), cls_name)
        except (ImportError, AttributeError) as err:
            raise SegmentationError(
                f"noisy: the simulator's noisy segmenter is not available ({err})"
            ) from err
        return cls(**kwargs)  # type: ignore[no-any-return]
    from .backends import OnnxSegmenter, SegformerSegmenter, shipped_model_dir

    if backend == "model":
        folder = Path(cfg.model_path) if cfg.model_path else shipped_model_dir()
        try:
            importlib.import_module("onnxruntime")
        except ImportError:
            return SegformerSegmenter(folder, threads=cfg.threads)
        return OnnxSegmenter(folder, threads=cfg.threads)
    if backend in ("segformer", "onnx"):
        if not cfg.model_path:
            raise SegmentationError(f"segmentation.model_path: the {backend} backend needs a model")
        if backend == "segformer":
            return SegformerSegmenter(cfg.model_path, threads=cfg.threads)
        return OnnxSegmenter(cfg.model_path, threads=cfg.threads)
    raise SegmentationError(
        f"segmentation.backend: unknown backend {backend!r}; one of {', '.join(BACKENDS)}"
    )
