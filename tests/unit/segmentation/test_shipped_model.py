"""The model the package ships: small, documented, loads through every model backend."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safeland.core.classes import NUM_CLASSES
from safeland.core.config import SegmentationConfig
from safeland.segmentation import make_segmenter
from safeland.segmentation.backends import OnnxSegmenter, SegformerSegmenter, shipped_model_dir


def test_shipped_model_is_small_and_has_a_card() -> None:
    d = shipped_model_dir()
    files = {p.name: p.stat().st_size for p in d.iterdir() if p.is_file()}
    for f in (
        "config.json",
        "model.safetensors",
        "model.onnx",
        "safeland_preprocessing.json",
        "MODEL_CARD.md",
    ):
        assert f in files
    assert sum(files.values()) <= 8 * 1024 * 1024
    card = (d / "MODEL_CARD.md").read_text()
    for word in ("Aeroscapes", "Graz", "research", "person", "IoU", "ms"):
        assert word in card


def test_shipped_model_backends_agree(aerial_root: Path) -> None:
    import cv2

    img = cv2.imread(str(sorted((aerial_root / "graz_seq6" / "images").iterdir())[0]))
    seg = make_segmenter(SegmentationConfig(backend="model"))
    assert isinstance(seg, OnnxSegmenter)
    a = seg.probs(img)
    assert a.shape == (NUM_CLASSES, 104, 160)  # 640x426 -> 640x416 input -> 1/4
    # the fp16 safetensors through torch: the same classes almost everywhere
    b = SegformerSegmenter(shipped_model_dir()).probs(img)
    assert np.mean(a.argmax(0) == b.argmax(0)) > 0.98
    np.testing.assert_allclose(a, b, atol=2e-2)
