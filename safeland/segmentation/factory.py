"""`make_segmenter(cfg)`: the one place that turns a `SegmentationConfig` into a backend.

Backends are a registry: the model backends and `truth` register here; the simulator registers
`noisy` when `safeland.sim` is imported (so this package never imports the simulator).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from safeland.core.config import SegmentationConfig
from safeland.core.errors import SegmentationError
from safeland.core.segmenter import Segmenter
from safeland.segmentation.truth import TruthSegmenter

__all__ = ["BACKENDS", "SegmenterBuilder", "make_segmenter", "register_backend"]

#: Backend names `make_segmenter` accepts (the values of `segmentation.backend`).
BACKENDS = ("truth", "noisy", "model", "segformer", "onnx")

#: builds a backend from its config section and backend-specific keyword arguments
SegmenterBuilder = Callable[..., Segmenter]

_BUILDERS: dict[str, SegmenterBuilder] = {}

#: who registers a backend that is not built in (named in the error when it is missing)
_PLUGIN_OF = {"noisy": "safeland.sim"}


def register_backend(name: str, builder: SegmenterBuilder) -> None:
    """Make `segmentation.backend = name` build with `builder(cfg, **kwargs)`.

    Raises:
        ValueError: `name` is not one of `BACKENDS`.
    """
    if name not in BACKENDS:
        raise ValueError(f"unknown segmentation backend {name!r}; one of {', '.join(BACKENDS)}")
    _BUILDERS[name] = builder


def make_segmenter(cfg: SegmentationConfig, **kwargs: Any) -> Segmenter:
    """Build the configured segmenter.

    Backends: "truth" (the frame's truth ids at 1/4), "noisy" (the simulator's noisy truth; extra
    keyword arguments such as `seed` go to it), "model" (the shipped model, onnxruntime;
    `model_path` may name another model folder), "segformer" (a `save_pretrained` folder in
    `model_path`),
    "onnx" (an .onnx file, or a folder holding model.onnx, in `model_path`). Threads come from
    `cfg.threads`. A model trained on another label set needs a label map: `cfg.label_map`, or
    `label_map.toml` in the model's folder (see `safeland.segmentation.label_map`).

    Raises:
        SegmentationError: unknown backend, missing model path, or a model that cannot be loaded.
    """
    builder = _BUILDERS.get(cfg.backend)
    if builder is not None:
        return builder(cfg, **kwargs)
    if cfg.backend in _PLUGIN_OF:
        raise SegmentationError(
            f"segmentation.backend: {cfg.backend!r} is registered by {_PLUGIN_OF[cfg.backend]}, "
            "which is not loaded"
        )
    raise SegmentationError(
        f"segmentation.backend: unknown backend {cfg.backend!r}; one of {', '.join(BACKENDS)}"
    )


def _truth(cfg: SegmentationConfig, *, downsample: int = 4, **_: Any) -> Segmenter:
    return TruthSegmenter(downsample=int(downsample))


def _model(cfg: SegmentationConfig, **_: Any) -> Segmenter:
    from safeland.segmentation.backends import OnnxSegmenter, shipped_model_dir

    folder = Path(cfg.model_path) if cfg.model_path else shipped_model_dir()
    return OnnxSegmenter(folder, threads=cfg.threads, label_map=cfg.label_map or None)


def _from_path(cfg: SegmentationConfig, **_: Any) -> Segmenter:
    from safeland.segmentation.backends import OnnxSegmenter, SegformerSegmenter

    if not cfg.model_path:
        raise SegmentationError(f"segmentation.model_path: the {cfg.backend} backend needs a model")
    label_map = cfg.label_map or None
    if cfg.backend == "segformer":
        return SegformerSegmenter(cfg.model_path, threads=cfg.threads, label_map=label_map)
    return OnnxSegmenter(cfg.model_path, threads=cfg.threads, label_map=label_map)


register_backend("truth", _truth)
register_backend("model", _model)
register_backend("segformer", _from_path)
register_backend("onnx", _from_path)
