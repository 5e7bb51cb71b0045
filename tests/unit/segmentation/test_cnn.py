"""The CNN architecture: model folder, ONNX export against torch, loading errors, training."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safeland.cli.main import main
from safeland.core.classes import NUM_CLASSES
from safeland.core.config import SegmentationConfig
from safeland.core.errors import SegmentationError
from safeland.segmentation import make_segmenter
from safeland.segmentation.backends import OnnxSegmenter, SegformerSegmenter
from safeland.segmentation.cnn import CNN_CONFIG_FILE, build_cnn, load_cnn_folder
from safeland.segmentation.model import build_model, is_cnn, save_model_folder
from safeland.segmentation.preprocess import Preprocessing


def _varied_cnn(seed: int, arch: str = "cnn-micro", num_labels: int = NUM_CLASSES) -> object:
    """A CNN whose weights and batch-norm statistics are far from the initialisation, so an
    export that dropped a batch norm or the context term would show."""
    import torch

    torch.manual_seed(seed)
    m = build_cnn(arch, num_labels=num_labels)
    with torch.no_grad():
        for name, t in m.state_dict().items():
            if name.endswith("running_mean"):
                t.uniform_(-0.5, 0.5)
            elif name.endswith("running_var"):
                t.uniform_(0.5, 2.0)
            elif t.is_floating_point() and t.ndim > 1:
                t.normal_(0.0, 0.4)
    return m.eval()


@pytest.fixture(scope="module")
def cnn_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("cnn") / "model"
    save_model_folder(_varied_cnn(0), folder, Preprocessing(max_side_px=256), fp16=False)
    return folder


def test_build_model_knows_both_kinds() -> None:
    assert is_cnn("cnn-tiny") and not is_cnn("safeland-tiny")
    assert is_cnn(build_model("cnn-micro")) and not is_cnn(build_model("test-micro"))
    with pytest.raises(SegmentationError, match="unknown architecture 'cnn-huge'.*cnn-tiny"):
        build_model("cnn-huge")


def test_cnn_logits_are_at_a_quarter_of_the_input() -> None:
    import torch

    m = build_cnn("cnn-micro", num_labels=7).eval()
    with torch.no_grad():
        out = m(pixel_values=torch.zeros(2, 3, 96, 160)).logits
    assert tuple(out.shape) == (2, 7, 24, 40)


def test_cnn_folder_onnx_matches_torch(cnn_folder: Path) -> None:
    import torch

    from safeland.segmentation.model import SoftmaxModel

    files = {f.name for f in cnn_folder.iterdir()}
    assert files == {
        CNN_CONFIG_FILE,
        "model.safetensors",
        "model.onnx",
        "safeland_preprocessing.json",
    }
    torch_model = SoftmaxModel(load_cnn_folder(cnn_folder)).eval()
    seg = make_segmenter(SegmentationConfig(backend="onnx", model_path=str(cnn_folder)))
    assert isinstance(seg, OnnxSegmenter)
    prep = Preprocessing.load(cnn_folder)
    rng = np.random.default_rng(1)
    for w, h in [(320, 240), (200, 300)]:  # dynamic input size
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        with torch.no_grad():
            a = torch_model(torch.from_numpy(prep.prepare(img)))[0].numpy()
        b = seg.probs(img)
        assert a.shape == b.shape and a.shape[0] == NUM_CLASSES
        np.testing.assert_allclose(a, b, atol=1e-4)
        assert float((a - a.mean(axis=(1, 2), keepdims=True)).std()) > 0.01  # not constant


def test_fp16_cnn_weights_load_as_float32(tmp_path: Path) -> None:
    import torch

    m = _varied_cnn(2)
    save_model_folder(m, tmp_path / "half", Preprocessing(), fp16=True, onnx=False)
    back = load_cnn_folder(tmp_path / "half")
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        a, b = m(pixel_values=x).logits, back(pixel_values=x).logits
    assert b.dtype == torch.float32 and not back.training
    torch.testing.assert_close(a, b, rtol=2e-2, atol=2e-2)


def test_cnn_folder_errors_are_one_line(cnn_folder: Path, tmp_path: Path) -> None:
    def one_line(err: pytest.ExceptionInfo[SegmentationError]) -> str:
        msg = str(err.value)
        assert msg and "\n" not in msg
        return msg

    with pytest.raises(SegmentationError) as e:  # no config.json: not a SegFormer folder
        SegformerSegmenter(cnn_folder)
    assert "config.json" in one_line(e)
    with pytest.raises(SegmentationError) as e:
        load_cnn_folder(tmp_path)
    assert CNN_CONFIG_FILE in one_line(e)
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("model.safetensors", "safeland_preprocessing.json"):
        (bad / name).write_bytes((cnn_folder / name).read_bytes())
    (bad / CNN_CONFIG_FILE).write_text(json.dumps({"arch": "cnn-gigantic", "num_labels": 20}))
    with pytest.raises(SegmentationError) as e:
        load_cnn_folder(bad)
    assert "cnn-gigantic" in one_line(e)
    (bad / CNN_CONFIG_FILE).write_text(json.dumps({"arch": "cnn-tiny", "num_labels": 20}))
    with pytest.raises(SegmentationError) as e:  # cnn-micro weights in a cnn-tiny folder
        load_cnn_folder(bad)
    assert "do not fit cnn-tiny" in one_line(e)
    (bad / CNN_CONFIG_FILE).write_text("{not json")
    with pytest.raises(SegmentationError) as e:
        load_cnn_folder(bad)
    assert "not a CNN model config" in one_line(e)


def test_train_segmenter_cnn_init_resume_and_errors(
    two_pairs: Path,
    tiny_folder: Path,
    cnn_folder: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "run"
    args = ["train-segmenter", "--data", str(two_pairs), "--out", str(out), "--arch", "cnn-micro"]
    args += ["--batch", "2", "--crop", "64", "--holdout", "graz_seq6", "--minutes", "5"]
    # a near-zero learning rate: after two steps the weights are still the --init ones (batch
    # norm's running statistics do move, so compare a conv weight)
    assert main([*args, "--max-steps", "2", "--lr", "1e-12", "--init", str(cnn_folder)]) == 0
    err = capsys.readouterr().err
    assert "initialised from" in err and "step cap reached at step 2" in err
    rec = json.loads((out / "train_record.json").read_text())
    assert rec["steps"] == 2 and rec["config"]["arch"] == "cnn-micro"
    assert set(rec["weights_bytes"]) == {
        CNN_CONFIG_FILE,
        "model.onnx",
        "model.safetensors",
        "safeland_preprocessing.json",
    }
    a = load_cnn_folder(cnn_folder).state_dict()
    b = load_cnn_folder(out / "model").state_dict()
    w = "classifier.weight"
    np.testing.assert_allclose(b[w].numpy(), a[w].numpy(), rtol=2e-3, atol=1e-3)  # fp16 file
    assert main(["eval-segmenter", str(two_pairs), "--model", str(out / "model")]) == 0
    # resumed: two more steps from the checkpoint
    assert main([*args, "--max-steps", "4"]) == 0
    assert "resumed" in capsys.readouterr().err
    assert json.loads((out / "train_record.json").read_text())["steps"] == 4

    bad = [
        (["--init", str(tiny_folder)], "not a cnn-micro model folder"),
        (["--arch", "cnn-tiny", "--init", str(cnn_folder)], "holds cnn-micro"),
    ]
    for extra, words in bad:
        assert main([*args, "--out", str(tmp_path / "bad"), *extra]) == 2
        e = capsys.readouterr().err.strip()
        assert e.startswith("safeland: error:") and words in e and "\n" not in e, e
    # the checkpoint in `out` is cnn-micro's: another --arch refuses to resume it
    assert main([*args, "--arch", "test-micro"]) == 2
    e = capsys.readouterr().err.strip()
    assert e.startswith("safeland: error:") and "\n" not in e, e
    assert "the checkpoint is cnn-micro, not --arch test-micro" in e
