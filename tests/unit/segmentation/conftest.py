"""Fixtures: a tiny SegFormer saved with save_pretrained (+ its ONNX export), real aerial pairs."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

AERIAL = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "aerial"


@pytest.fixture(scope="session")
def aerial_root() -> Path:
    if not AERIAL.is_dir():
        pytest.skip(f"real aerial data not found at {AERIAL}")
    return AERIAL.resolve()


@pytest.fixture(scope="session")
def two_pairs(aerial_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An aerial folder with one Aeroscapes and one TU Graz pair from the held-out sequences."""
    root = tmp_path_factory.mktemp("aerial2")
    for seq in ("aeroscapes_seq7", "graz_seq6"):
        src = aerial_root / seq
        img = sorted((src / "images").iterdir())[0]
        for sub, path in (("images", img), ("labels", src / "labels" / (img.stem + ".png"))):
            (root / seq / sub).mkdir(parents=True, exist_ok=True)
            shutil.copy(path, root / seq / sub / path.name)
    return root


@pytest.fixture(scope="session")
def tiny_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A randomly initialised micro SegFormer (20 labels) as a model folder, with model.onnx."""
    import torch

    from safeland.segmentation.model import build_segformer, save_model_folder
    from safeland.segmentation.preprocess import Preprocessing

    torch.manual_seed(0)
    model = build_segformer("test-micro")
    with torch.no_grad():  # HF's small init gives a near-uniform softmax: spread the logits
        model.decode_head.classifier.weight.mul_(300.0)
        model.decode_head.classifier.bias.normal_(0.0, 1.0)
    folder = tmp_path_factory.mktemp("tiny") / "model"
    save_model_folder(model.eval(), folder, Preprocessing(max_side_px=256), fp16=False, onnx=True)
    return folder
