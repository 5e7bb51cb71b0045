"""eval-segmenter on bad input: each a one-line error naming the file, exit status 2."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from safeland.cli.main import main


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("safeland: error:") and "\n" not in err, err
    return err


def _copy(two_pairs: Path, tmp_path: Path) -> Path:
    data = tmp_path / "data"
    shutil.copytree(two_pairs, data)
    return data


def test_folder_without_labels(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _copy(two_pairs, tmp_path)
    shutil.rmtree(data / "graz_seq6" / "labels")
    assert main(["eval-segmenter", str(data), "--model", str(tiny_folder)]) == 2
    err = _one_line(capsys)
    assert str(data / "graz_seq6") in err and "no labels/ folder" in err
    # the sequence folder itself
    assert main(["eval-segmenter", str(data / "graz_seq6"), "--model", str(tiny_folder)]) == 2
    assert "no labels/ folder" in _one_line(capsys)


def test_image_without_its_label(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _copy(two_pairs, tmp_path)
    lab = next((data / "aeroscapes_seq7" / "labels").iterdir())
    lab.unlink()
    assert main(["eval-segmenter", str(data), "--model", str(tiny_folder)]) == 2
    err = _one_line(capsys)
    assert f"{data / 'aeroscapes_seq7' / 'images' / lab.stem}" in err and "no label" in err


def test_labels_of_the_wrong_size(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _copy(two_pairs, tmp_path)
    lab = next((data / "graz_seq6" / "labels").iterdir())
    full = cv2.imread(str(lab), cv2.IMREAD_UNCHANGED)
    h, w = full.shape
    cv2.imwrite(str(lab), full[::2, ::2])
    assert main(["eval-segmenter", str(data), "--model", str(tiny_folder)]) == 2
    err = _one_line(capsys)
    assert str(lab) in err and f"labels are {(w + 1) // 2}x{(h + 1) // 2}" in err
    assert f"the image is {w}x{h}" in err


@pytest.mark.parametrize("how", ["garbage", "cut"])
def test_image_that_does_not_decode(
    two_pairs: Path,
    tiny_folder: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    how: str,
) -> None:
    data = _copy(two_pairs, tmp_path)
    img = next((data / "graz_seq6" / "images").iterdir())
    raw = img.read_bytes()
    img.write_bytes(b"not a jpeg at all" if how == "garbage" else raw[: len(raw) // 3])
    assert main(["eval-segmenter", str(data), "--model", str(tiny_folder)]) == 2
    err = _one_line(capsys)
    assert str(img) in err and "does not decode" in err


def test_label_that_does_not_decode(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _copy(two_pairs, tmp_path)
    lab = next((data / "graz_seq6" / "labels").iterdir())
    lab.write_bytes(b"\x89PNG broken")
    assert main(["eval-segmenter", str(data), "--model", str(tiny_folder)]) == 2
    err = _one_line(capsys)
    assert str(lab) in err and "label image does not decode" in err


@pytest.mark.parametrize("kind", ["onnx-file", "folder-onnx", "folder-config", "other-file"])
def test_model_that_is_not_a_model(
    two_pairs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    if kind == "onnx-file":
        model = tmp_path / "model.onnx"
        model.write_bytes(np.random.default_rng(0).bytes(4096))
        named = model
    elif kind == "folder-onnx":
        model = tmp_path / "m"
        model.mkdir()
        (model / "model.onnx").write_text("hello")
        named = model / "model.onnx"
    elif kind == "folder-config":
        model = tmp_path / "m"
        model.mkdir()
        (model / "config.json").write_text("{not json")
        named = model
    else:
        model = tmp_path / "weights.bin"
        model.write_bytes(b"\0" * 64)
        named = model
    assert main(["eval-segmenter", str(two_pairs), "--model", str(model)]) == 2
    err = _one_line(capsys)
    assert str(named) in err, err


def test_missing_model_path(
    two_pairs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope"
    assert main(["eval-segmenter", str(two_pairs), "--model", str(missing)]) == 2
    assert f"{missing}: no such model file or folder" in _one_line(capsys)


def test_model_folder_of_another_architecture(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a save_pretrained folder whose config names another model type, with real weights in it
    model = tmp_path / "bert"
    shutil.copytree(tiny_folder, model)
    (model / "model.onnx").unlink()
    (model / "config.json").write_text('{"model_type": "bert", "hidden_size": 8}')
    assert main(["eval-segmenter", str(two_pairs), "--model", str(model)]) == 2
    err = _one_line(capsys)
    assert f"{model} holds a 'bert' model, not a SegFormer" in err, err
