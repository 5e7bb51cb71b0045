"""The models the package ships: small, documented, loading through every backend that runs them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from safeland.core.classes import NUM_CLASSES
from safeland.core.config import SegmentationConfig
from safeland.segmentation import make_segmenter
from safeland.segmentation.backends import (
    OnnxSegmenter,
    SegformerSegmenter,
    shipped_model_dir,
)
from safeland.segmentation.cnn import CNN_CONFIG_FILE

#: the CNN shipped beside the default model (not the default: see its card)
CNN_FOLDER = shipped_model_dir().parent / "safeland-cnn"


@pytest.mark.parametrize("folder", [shipped_model_dir(), CNN_FOLDER])
def test_shipped_models_are_small_and_have_a_card(folder: Path) -> None:
    files = {p.name: p.stat().st_size for p in folder.iterdir() if p.is_file()}
    config = CNN_CONFIG_FILE if CNN_CONFIG_FILE in files else "config.json"
    for f in (config, "model.safetensors", "model.onnx", "safeland_preprocessing.json"):
        assert f in files
    assert "MODEL_CARD.md" in files
    assert sum(files.values()) <= 8 * 1024 * 1024
    card = (folder / "MODEL_CARD.md").read_text()
    for word in ("Aeroscapes", "Graz", "research", "person", "IoU", "ms"):
        assert word in card


def _graz_frame(aerial_root: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(sorted((aerial_root / "graz_seq6" / "images").iterdir())[0]))
    assert img is not None
    return img


@pytest.mark.parametrize("folder", [shipped_model_dir(), CNN_FOLDER])
def test_shipped_model_onnx_and_torch_agree(aerial_root: Path, folder: Path) -> None:
    """The ONNX export against the same weights (fp16 file) run by torch."""
    import torch

    from safeland.segmentation.cnn import load_cnn_folder
    from safeland.segmentation.model import SoftmaxModel
    from safeland.segmentation.preprocess import Preprocessing

    img = _graz_frame(aerial_root)
    cfg = SegmentationConfig(
        backend="model", model_path="" if folder == shipped_model_dir() else str(folder)
    )
    seg = make_segmenter(cfg)
    assert isinstance(seg, OnnxSegmenter)
    a = seg.probs(img)
    assert a.shape == (NUM_CLASSES, 104, 160)  # 640x426 -> 640x416 input -> 1/4
    if (folder / CNN_CONFIG_FILE).is_file():
        net = SoftmaxModel(load_cnn_folder(folder)).eval()
        with torch.no_grad():
            b = net(torch.from_numpy(Preprocessing.load(folder).prepare(img)))[0].numpy()
    else:
        b = SegformerSegmenter(folder).probs(img)
    assert np.mean(a.argmax(0) == b.argmax(0)) > 0.98
    np.testing.assert_allclose(a, b, atol=2e-2)
