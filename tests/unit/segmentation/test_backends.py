"""SegFormer (torch) and ONNX Runtime backends on a tiny save_pretrained checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES
from safeland.core.config import SegmentationConfig
from safeland.core.errors import SegmentationError
from safeland.core.pipeline import Frame
from safeland.segmentation import Segmenter, make_segmenter
from safeland.segmentation.backends import OnnxSegmenter, SegformerSegmenter
from safeland.segmentation.model import build_segformer, export_onnx, save_model_folder
from safeland.segmentation.preprocess import PREPROCESSING_FILE, Preprocessing


def _frame(w: int = 320, h: int = 240, seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    T = np.eye(4)
    T[2, 3] = 20.0
    return Frame(0, PinholeCamera.from_hfov(w, h, 60.0), T, 20.0, image=img)


def test_segformer_backend_loads_a_save_pretrained_folder(tiny_folder: Path) -> None:
    seg = make_segmenter(SegmentationConfig(backend="segformer", model_path=str(tiny_folder)))
    assert isinstance(seg, Segmenter)
    frame = _frame()
    out = seg.segment(frame)
    # max_side_px 256: 320x240 -> 256x192 input -> 64x48 output, camera resized to match
    assert out.probs.shape == (NUM_CLASSES, 48, 64)
    assert out.probs.dtype == np.float32
    np.testing.assert_allclose(out.probs.sum(axis=0), 1.0, atol=1e-5)
    assert (out.camera.width_px, out.camera.height_px) == (64, 48)
    assert out.camera.fx == pytest.approx(frame.camera.fx * 64 / 320)
    assert out.camera.cx == pytest.approx((frame.camera.cx + 0.5) * 64 / 320 - 0.5)


def test_onnx_export_gives_the_same_softmax(tiny_folder: Path) -> None:
    torch_seg = SegformerSegmenter(tiny_folder)
    onnx_seg = make_segmenter(
        SegmentationConfig(backend="onnx", model_path=str(tiny_folder / "model.onnx"))
    )
    assert isinstance(onnx_seg, OnnxSegmenter)
    for seed, (w, h) in enumerate([(320, 240), (200, 300)]):  # dynamic input size
        frame = _frame(w, h, seed)
        a = torch_seg.segment(frame).probs
        b = onnx_seg.segment(frame).probs
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, atol=1e-4)
        # not trivially uniform: the random model does discriminate
        assert float(a.max()) > 1.5 / NUM_CLASSES


def test_folded_head_is_the_same_function() -> None:
    """The export's folded decode head equals the SegFormer head followed by the softmax, with
    batch-norm statistics far from the identity (a fold that dropped the scale would show)."""
    import torch

    from safeland.segmentation.model import FoldedHeadModel, SoftmaxModel

    torch.manual_seed(3)
    m = build_segformer("test-micro").eval()
    bn = m.decode_head.batch_norm
    with torch.no_grad():
        for w in m.parameters():  # weights far from the tiny initialisation: varied outputs
            if w.ndim > 1:
                w.normal_(0.0, 0.3)
        bn.running_mean.uniform_(-2.0, 2.0)
        bn.running_var.uniform_(0.2, 4.0)
        bn.weight.uniform_(0.5, 2.0)
        bn.bias.uniform_(-1.0, 1.0)
    x = torch.randn(2, 3, 96, 160)
    with torch.no_grad():
        a = SoftmaxModel(m).eval()(x)
        b = FoldedHeadModel(m).eval()(x)
    assert a.shape == b.shape == (2, NUM_CLASSES, 24, 40)
    assert float((a - b).abs().max()) < 1e-5
    assert float((a - a.mean(dim=(2, 3), keepdim=True)).abs().max()) > 0.05  # not constant


def test_onnx_fixed_shape_sessions_match_the_dynamic_one(tiny_folder: Path) -> None:
    seg = OnnxSegmenter(tiny_folder / "model.onnx")
    x = np.random.default_rng(0).normal(size=(1, 3, 64, 96)).astype(np.float32)
    dynamic = seg.session.run(None, {seg.input_name: x})[0]
    fixed = seg._run(x)
    assert (1, 3, 64, 96) in seg._by_shape  # a session for this shape was built
    np.testing.assert_allclose(fixed, dynamic, atol=1e-5)
    for i in range(OnnxSegmenter.MAX_SHAPES + 2):  # bounded: later shapes use the dynamic one
        seg._run(np.zeros((1, 3, 32, 32 * (i + 1)), dtype=np.float32))
    assert len(seg._by_shape) == OnnxSegmenter.MAX_SHAPES


def test_export_leaves_the_model_in_its_mode(tmp_path: Path) -> None:
    # the legacy exporter restores the previous mode; left in train mode, outputs would drift
    m = build_segformer("test-micro").train()
    export_onnx(m, tmp_path / "m.onnx", height_px=64, width_px=64)
    assert m.training
    m.eval()
    export_onnx(m, tmp_path / "m.onnx", height_px=64, width_px=64)
    assert not m.training


def test_fp16_folder_loads_on_cpu_as_float32(tmp_path: Path) -> None:
    import torch

    torch.manual_seed(1)
    m = build_segformer("test-micro").eval()
    save_model_folder(m, tmp_path / "half", Preprocessing(max_side_px=128), fp16=True, onnx=False)
    seg = SegformerSegmenter(tmp_path / "half")
    probs = seg.probs(_frame(128, 96).image)  # type: ignore[arg-type]
    assert probs.dtype == np.float32 and probs.shape == (NUM_CLASSES, 24, 32)
    assert json.loads((tmp_path / "half" / PREPROCESSING_FILE).read_text())["max_side_px"] == 128


def _one_line(err: pytest.ExceptionInfo[SegmentationError]) -> str:
    msg = str(err.value)
    assert "\n" not in msg and msg
    return msg


def test_missing_checkpoint_is_one_clear_line(tmp_path: Path) -> None:
    with pytest.raises(SegmentationError) as err:
        make_segmenter(SegmentationConfig(backend="segformer", model_path=str(tmp_path / "nope")))
    assert "no checkpoint" in _one_line(err)
    with pytest.raises(SegmentationError) as err:
        make_segmenter(SegmentationConfig(backend="onnx", model_path=str(tmp_path / "x.onnx")))
    assert "no model" in _one_line(err)
    with pytest.raises(SegmentationError) as err:
        make_segmenter(SegmentationConfig(backend="segformer"))
    assert "model_path" in _one_line(err)


def test_corrupt_files_are_one_clear_line(tmp_path: Path) -> None:
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(SegmentationError) as err:
        SegformerSegmenter(tmp_path)
    assert "cannot load" in _one_line(err)
    (tmp_path / "bad.onnx").write_bytes(b"\x00garbage")
    with pytest.raises(SegmentationError) as err:
        OnnxSegmenter(tmp_path / "bad.onnx")
    assert "cannot load" in _one_line(err)


def test_wrong_number_of_labels(tmp_path: Path) -> None:
    m = build_segformer("test-micro", num_labels=7).eval()
    save_model_folder(m, tmp_path / "seven", Preprocessing(), fp16=False, onnx=True)
    with pytest.raises(SegmentationError) as err:
        SegformerSegmenter(tmp_path / "seven")
    assert "7 labels" in _one_line(err)
    with pytest.raises(SegmentationError) as err:
        OnnxSegmenter(tmp_path / "seven")
    assert "7 labels" in _one_line(err)


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((64, 64, 3), np.float32), "uint8"),
        (np.zeros((64, 64), np.uint8), r"\(H, W, 3\)"),
        (np.zeros((64, 64, 4), np.uint8), r"\(H, W, 3\)"),
        (np.zeros((8, 8, 3), np.uint8), "too small"),
        ([[0, 1], [2, 3]], "numpy array"),
    ],
)
def test_image_of_the_wrong_type(tiny_folder: Path, image: object, match: str) -> None:
    seg = OnnxSegmenter(tiny_folder)
    with pytest.raises(SegmentationError, match=match) as err:
        seg.probs(image)  # type: ignore[arg-type]
    _one_line(err)


def test_frame_without_image(tiny_folder: Path) -> None:
    seg = OnnxSegmenter(tiny_folder)
    f = _frame()
    bare = Frame(f.stamp_ns, f.camera, f.T_world_body, f.agl_m)
    with pytest.raises(SegmentationError, match="no image"):
        seg.segment(bare)


def test_truth_backend_from_the_factory() -> None:
    seg = make_segmenter(SegmentationConfig(backend="truth"))
    f = _frame(64, 48)
    ids = np.full((48, 64), 4, np.uint8)
    out = seg.segment(Frame(0, f.camera, f.T_world_body, 20.0, truth_classes=ids))
    assert out.probs.shape == (NUM_CLASSES, 12, 16)
    assert np.all(out.probs[4] == 1.0)


def test_preprocessing_normalises_bgr_as_imagenet_rgb() -> None:
    prep = Preprocessing()
    img = np.zeros((32, 32, 3), np.uint8)
    img[..., 2] = 255  # red in BGR
    x = prep.prepare(img)
    assert x.shape == (1, 3, 32, 32)
    np.testing.assert_allclose(x[0, 0], (1 - 0.485) / 0.229, rtol=1e-5)  # R channel first
    np.testing.assert_allclose(x[0, 2], (0 - 0.406) / 0.225, rtol=1e-5)
    assert prep.input_size(640, 360) == (640, 352)
    assert prep.input_size(1920, 1080) == (640, 352)
    assert prep.input_size(512, 512) == (512, 512)  # never upscaled


def test_bench_segmentation_reports_each_backend(tiny_folder: Path) -> None:
    from safeland.bench.segmentation import bench_segmentation

    out = bench_segmentation(
        sizes=((128, 96),),
        backends=("onnx", "segformer", "truth"),
        model=tiny_folder,
        repeats=3,
        warmup=1,
    )
    seg = out["segmentation"]
    assert set(seg) == {"onnx", "segformer", "truth"}
    for backend in seg.values():
        t = backend["128x96"]
        assert 0 < t["p50_ms"] <= t["p90_ms"]
    assert out["segmentation_context"]["threads"] == 2


def test_noisy_backend_from_the_factory() -> None:
    pytest.importorskip("safeland.sim.segmenters")
    seg = make_segmenter(SegmentationConfig(backend="noisy"), seed=1)
    assert isinstance(seg, Segmenter)
    f = _frame(64, 48)
    ids = np.full((48, 64), 4, np.uint8)
    out = seg.segment(Frame(0, f.camera, f.T_world_body, 20.0, truth_classes=ids))
    assert out.probs.shape[0] == NUM_CLASSES
    assert (out.camera.width_px, out.camera.height_px) == (out.probs.shape[2], out.probs.shape[1])
