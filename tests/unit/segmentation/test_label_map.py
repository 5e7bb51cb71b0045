"""Bring your own model: 8-class UAVid-style models (ONNX and SegFormer) mapped onto the 20."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safeland.cli.main import main
from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.config import SegmentationConfig, load_config
from safeland.core.errors import SegmentationError
from safeland.core.pipeline import Frame, LandingPipeline
from safeland.segmentation import make_segmenter
from safeland.segmentation.label_map import LABEL_MAP_FILE, load_label_map

UAVID = (
    "Building",
    "Road",
    "Tree",
    "Low vegetation",
    "Moving car",
    "Static car",
    "Human",
    "Background clutter",
)
#: UAVid's classes onto SafeLand's (clutter ignored)
UAVID_MAP = {
    "Building": "roof",
    "Road": "road",
    "Tree": "tree",
    "Low vegetation": "grass",
    "Moving car": "vehicle",
    "Static car": "vehicle",
    "Human": "person",
    "Background clutter": "ignore",
}


def _toml(mapping: dict[str, str], classes: tuple[str, ...] | None = None) -> str:
    lines = []
    if classes is not None:
        lines.append("classes = [" + ", ".join(json.dumps(c) for c in classes) + "]")
    lines.append("[map]")
    lines += [f"{json.dumps(k)} = {json.dumps(v)}" for k, v in mapping.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def uavid_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny torch CNN with 8 output channels (logits at 1/4), exported to ONNX, no names."""
    import warnings

    import torch

    torch.manual_seed(1)

    class Tiny(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.a = torch.nn.Conv2d(3, 8, 4, stride=4)
            self.b = torch.nn.Conv2d(8, 8, 1)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.b(torch.relu(self.a(x))) * 5.0

    path = tmp_path_factory.mktemp("uavid_onnx") / "uavid.onnx"
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            Tiny().eval(),
            (torch.zeros(1, 3, 64, 64),),
            str(path),
            input_names=["x"],
            output_names=["logits"],
            dynamic_axes={"x": {0: "n", 2: "h", 3: "w"}},
            opset_version=17,
            dynamo=False,
        )
    return path


@pytest.fixture(scope="module")
def uavid_segformer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A micro SegFormer with UAVid's 8 labels in its config (save_pretrained folder)."""
    import torch

    from safeland.segmentation.model import build_segformer, quiet_hf

    torch.manual_seed(2)
    model = build_segformer("test-micro", num_labels=8)
    model.config.id2label = dict(enumerate(UAVID))
    model.config.label2id = {n: i for i, n in enumerate(UAVID)}
    with torch.no_grad():
        model.decode_head.classifier.weight.mul_(300.0)
    folder = tmp_path_factory.mktemp("uavid_segformer") / "model"
    with quiet_hf():
        model.eval().save_pretrained(str(folder), safe_serialization=True)
    return folder


def _image(seed: int = 0, w: int = 96, h: int = 64) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _raw_softmax(onnx_path: Path, image: np.ndarray) -> np.ndarray:
    """The model's own 8-class softmax, computed apart from the backend."""
    import onnxruntime as ort

    from safeland.segmentation.preprocess import Preprocessing

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    logits = sess.run(None, {"x": Preprocessing().prepare(image)})[0][0]
    e = np.exp(logits - logits.max(axis=0))
    return e / e.sum(axis=0)


def _check_mapped(probs: np.ndarray, raw: np.ndarray) -> None:
    """probs (20, h, w) must be raw (8, h, w) mapped by UAVID_MAP, clutter spread evenly."""
    assert probs.shape == (NUM_CLASSES, *raw.shape[1:])
    spread = raw[7] / NUM_CLASSES
    np.testing.assert_allclose(probs.sum(axis=0), 1.0, atol=1e-5)
    np.testing.assert_allclose(probs[Cls.GRASS], raw[3] + spread, atol=1e-5)
    np.testing.assert_allclose(probs[Cls.VEHICLE], raw[4] + raw[5] + spread, atol=1e-5)
    np.testing.assert_allclose(probs[Cls.PERSON], raw[6] + spread, atol=1e-5)
    np.testing.assert_allclose(probs[Cls.ROOF], raw[0] + spread, atol=1e-5)
    np.testing.assert_allclose(probs[Cls.GRAVEL], spread, atol=1e-5)


def test_onnx_model_with_a_label_map_by_index(uavid_onnx: Path, tmp_path: Path) -> None:
    lm = tmp_path / "uavid.toml"
    lm.write_text(_toml({str(i): UAVID_MAP[n] for i, n in enumerate(UAVID)}))
    seg = make_segmenter(
        SegmentationConfig(backend="onnx", model_path=str(uavid_onnx), label_map=str(lm))
    )
    img = _image()
    raw = _raw_softmax(uavid_onnx, img)
    assert raw.max() > 0.6  # the logits are far from uniform: the mapping is really tested
    _check_mapped(seg.probs(img), raw)  # type: ignore[attr-defined]


def test_label_map_in_the_model_folder_by_name_through_the_config(
    uavid_onnx: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "byo"
    folder.mkdir()
    (folder / "model.onnx").write_bytes(uavid_onnx.read_bytes())
    (folder / LABEL_MAP_FILE).write_text(_toml(UAVID_MAP, classes=UAVID))
    cfg_file = tmp_path / "cfg.toml"
    cfg_file.write_text(f'[segmentation]\nbackend = "onnx"\nmodel_path = "{folder}"\n')
    cfg = load_config(cfg_file)
    seg = make_segmenter(cfg.segmentation)
    img = _image(3, 128, 96)
    _check_mapped(seg.probs(img), _raw_softmax(uavid_onnx, img))  # type: ignore[attr-defined]
    # the pipeline runs on it: one frame gives a 20-class segmentation and a map
    pipe = LandingPipeline(cfg, segmenter=seg)
    T = np.eye(4)
    T[2, 3] = 20.0
    frame = Frame(0, PinholeCamera.from_hfov(128, 96, 60.0), T, 20.0, image=img)
    s = pipe.segment(frame)
    assert s.probs.shape[0] == NUM_CLASSES
    decision = pipe.step(frame)
    assert decision.perceived


def test_segformer_folder_with_a_label_map_by_name(uavid_segformer: Path, tmp_path: Path) -> None:
    import torch

    from safeland.segmentation.backends import SegformerSegmenter
    from safeland.segmentation.preprocess import Preprocessing

    (uavid_segformer / LABEL_MAP_FILE).write_text(_toml(UAVID_MAP))  # names from id2label
    try:
        seg = make_segmenter(
            SegmentationConfig(backend="segformer", model_path=str(uavid_segformer))
        )
        assert isinstance(seg, SegformerSegmenter)
        assert seg.label_map is not None and seg.label_map.source_names == UAVID
        img = _image(5)
        with torch.inference_mode():
            logits = seg.model(pixel_values=torch.from_numpy(Preprocessing().prepare(img))).logits
        raw = torch.softmax(logits, 1)[0].numpy()
        _check_mapped(seg.probs(img), raw)
    finally:
        (uavid_segformer / LABEL_MAP_FILE).unlink()


def test_eval_segmenter_scores_a_mapped_model(
    uavid_onnx: Path, two_pairs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lm = tmp_path / "uavid.toml"
    lm.write_text(_toml(UAVID_MAP, classes=UAVID))
    out = tmp_path / "s.json"
    args = ["eval-segmenter", str(two_pairs), "--model", str(uavid_onnx), "--label-map", str(lm)]
    assert main([*args, "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["images"] == 2 and res["label_map"] == str(lm) and res["backend"] == "onnx"
    assert "Low vegetation -> grass" in capsys.readouterr().out
    # classes no model class maps to are never predicted: their recall is 0 wherever labelled
    unreachable = {"gravel", "dirt", "water", "rock", "wall", "obstacle", "background"}
    scored = unreachable & set(res["per_class_recall"])
    assert scored and all(res["per_class_recall"][c] == 0.0 for c in scored)


def test_eight_classes_without_a_label_map_is_one_line(
    uavid_onnx: Path, two_pairs: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval-segmenter", str(two_pairs), "--model", str(uavid_onnx)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "8 labels" in err and "label map" in err


@pytest.mark.parametrize(
    ("mapping", "classes", "match"),
    [
        ({**UAVID_MAP, "Road": "tarmac"}, UAVID, "'tarmac' is not a SafeLand class"),
        ({**UAVID_MAP, "Roads": "road"}, UAVID, "maps 9 classes, the model has 8"),
        (
            {k: v for k, v in UAVID_MAP.items() if k != "Tree"} | {"Trees": "tree"},
            UAVID,
            "'Trees' is not one of the model's classes",
        ),
        (UAVID_MAP, (*UAVID, "Sky"), "lists 9 classes, the model has 8 outputs"),
        ({k: v for k, v in UAVID_MAP.items() if k != "Tree"}, UAVID, "not mapped: Tree"),
        ({"8": "road"}, None, "channel 8 does not exist: the model has 8 outputs"),
        (UAVID_MAP, None, "carries no class names"),
        (
            {**UAVID_MAP, "Low vegetation": "vegetation"},
            UAVID,
            "no model class maps to grass or gravel",
        ),
    ],
)
def test_bad_label_maps_are_one_line_errors_naming_the_file(
    uavid_onnx: Path,
    two_pairs: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    mapping: dict[str, str],
    classes: tuple[str, ...] | None,
    match: str,
) -> None:
    lm = tmp_path / "bad.toml"
    lm.write_text(_toml(mapping, classes))
    args = ["eval-segmenter", str(two_pairs), "--model", str(uavid_onnx), "--label-map", str(lm)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(lm) in err and match in err, err


def test_label_map_file_problems(tmp_path: Path) -> None:
    bad = tmp_path / "x.toml"
    bad.write_text("map = [\n")
    with pytest.raises(SegmentationError, match="invalid TOML"):
        load_label_map(bad, num_channels=8)
    bad.write_text('[mapping]\n0 = "grass"\n')
    with pytest.raises(SegmentationError, match="unknown key 'mapping'"):
        load_label_map(bad, num_channels=1)
    bad.write_text('[map]\n0 = "grass"\nBuilding = "roof"\n')
    with pytest.raises(SegmentationError, match="mapped twice"):
        load_label_map(bad, num_channels=2, model_names=("Building", "Grass"))
    with pytest.raises(SegmentationError, match="no such label map"):
        make_segmenter(
            SegmentationConfig(backend="model", label_map=str(tmp_path / "missing.toml"))
        )
    ok = tmp_path / "ok.toml"
    ok.write_text('[map]\n0 = "grass"\n1 = "ignore"\n')
    lm = load_label_map(ok, num_channels=2)
    m = lm.matrix()
    assert m.shape == (NUM_CLASSES, 2) and m[Cls.GRASS, 0] == 1.0
    np.testing.assert_allclose(m.sum(axis=0), 1.0, rtol=1e-6)
    assert lm.describe() == "0 -> grass, 1 -> ignore"
