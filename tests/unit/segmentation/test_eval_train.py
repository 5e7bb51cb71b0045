"""eval-segmenter on real pairs, the confusion matrix, and a short resumable training run."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from safeland.cli.main import main
from safeland.core.classes import Cls
from safeland.segmentation.data import iter_folder
from safeland.segmentation.evaluate import ConfusionMatrix, upsample_argmax
from safeland.segmentation.labels import IGNORE


def test_confusion_matrix_scores() -> None:
    t = np.array([[4, 4, 9, 9], [0, 0, IGNORE, 9]], np.uint8)
    p = np.array([[4, 4, 9, 4], [0, 9, 0, 9]], np.uint8)
    cm = ConfusionMatrix()
    cm.add(t, p)
    s = cm.summary()
    # grass: tp 2, fn 0, fp 1 -> 2/3; person: tp 2, fn 1, fp 1 -> 2/4; road: tp 1, fn 1 -> 1/2
    assert s["per_class"] == {"road": 50.0, "grass": 66.67, "person": 50.0}
    assert s["miou"] == pytest.approx((50 + 200 / 3 + 50) / 3, abs=0.01)
    assert s["pixel_accuracy"] == pytest.approx(5 / 7 * 100, abs=0.01)
    assert s["person_recall"] == pytest.approx(200 / 3, abs=0.01)
    assert s["scored_pixels"] == 7


def test_upsample_argmax_keeps_the_layout() -> None:
    probs = np.zeros((20, 2, 2), np.float32)
    probs[Cls.GRASS, 0, 0] = probs[Cls.ROAD, 0, 1] = probs[Cls.PERSON, 1, :] = 1.0
    ids = upsample_argmax(probs, 8, 8)
    assert ids.shape == (8, 8)
    assert ids[0, 0] == Cls.GRASS and ids[0, 7] == Cls.ROAD and ids[7, 3] == Cls.PERSON


def test_real_pairs_load_with_unified_labels(two_pairs: Path) -> None:
    items = list(iter_folder(two_pairs))
    assert [it.name.split("/")[0] for it in items] == ["aeroscapes_seq7", "graz_seq6"]
    for it in items:
        assert it.image.dtype == np.uint8 and it.image.shape[:2] == it.labels.shape
        vals = set(np.unique(it.labels).tolist())
        assert vals <= set(range(20)) | {IGNORE}
    aero, graz = (set(np.unique(it.labels).tolist()) for it in items)
    # Aeroscapes has no grass / tree labels (its vegetation is ignored); TU Graz has trees
    assert not aero & {Cls.GRASS, Cls.TREE} and Cls.TREE in graz
    assert Cls.PERSON in aero and Cls.PERSON in graz


def test_eval_segmenter_on_two_real_pairs(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "scores.json"
    rc = main(["eval-segmenter", str(two_pairs), "--model", str(tiny_folder), "--json", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["images"] == 2
    assert res["backend"] == "onnx"
    assert 0.0 <= res["miou"] <= 100.0 and 0.0 <= res["pixel_accuracy"] <= 100.0
    assert set(res["sequences"]) == {"aeroscapes_seq7", "graz_seq6"}
    assert "person" in res["per_class"]  # both frames show people
    assert all(0.0 <= v <= 100.0 for v in res["per_class"].values())
    # the torch backend scores the same folder the same way
    out2 = tmp_path / "scores2.json"
    assert (
        main(
            [
                "eval-segmenter",
                str(two_pairs),
                "--model",
                str(tiny_folder),
                "--backend",
                "segformer",
                "--json",
                str(out2),
            ]
        )
        == 0
    )
    res2 = json.loads(out2.read_text())
    assert res2["backend"] == "segformer"
    assert res2["pixel_accuracy"] == pytest.approx(res["pixel_accuracy"], abs=0.05)
    assert "mIoU" in capsys.readouterr().out


def test_eval_segmenter_bad_input_is_one_line(
    tmp_path: Path, tiny_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["eval-segmenter", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("safeland: error:") and "no such folder" in err and "\n" not in err
    (tmp_path / "empty").mkdir()
    assert main(["eval-segmenter", str(tmp_path / "empty"), "--model", str(tiny_folder)]) == 2
    assert "no labelled sequence" in capsys.readouterr().err
    assert main(["eval-segmenter", str(tmp_path / "empty"), "--model", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no labelled sequence" in err or "no checkpoint" in err


def test_train_segmenter_resumes(
    two_pairs: Path, aerial_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "data"
    shutil.copytree(two_pairs, data)
    out = tmp_path / "run"
    args = [
        "train-segmenter",
        "--data",
        str(data),
        "--out",
        str(out),
        "--arch",
        "test-micro",
        "--batch",
        "2",
        "--crop",
        "96",
        "--holdout",
        "graz_seq6",
    ]
    assert main([*args, "--minutes", "0.02"]) == 0
    rec = json.loads((out / "train_record.json").read_text())
    assert rec["train_images"] == {"real": 1, "sim": 0}
    assert rec["holdout"]["images"] == 1
    steps = rec["steps"]
    assert steps >= 1
    for f in ("config.json", "model.safetensors", "model.onnx", "safeland_preprocessing.json"):
        assert (out / "model" / f).is_file()
    capsys.readouterr()
    # a budget beyond the time already spent: at least one more step (however loaded the machine)
    assert main([*args, "--minutes", str(rec["minutes"] + 0.02)]) == 0
    assert "resumed" in capsys.readouterr().err
    rec2 = json.loads((out / "train_record.json").read_text())
    assert rec2["steps"] > steps
    assert main(["eval-segmenter", str(data), "--model", str(out / "model")]) == 0


def test_person_instances_count_blobs_found() -> None:
    from safeland.segmentation.evaluate import PersonInstances

    t = np.zeros((40, 40), np.uint8)
    t[2:8, 2:8] = Cls.PERSON  # found by one pixel
    t[20:26, 20:26] = Cls.PERSON  # missed
    t[35:37, 35:37] = Cls.PERSON  # 4 px: below min_px, not counted
    p = np.zeros_like(t)
    p[5, 5] = Cls.PERSON
    p[30, 30] = Cls.PERSON  # a false positive elsewhere does not find anyone
    pi = PersonInstances(min_px=16)
    pi.add(t, p)
    assert pi.summary() == {"people": 2, "found": 1, "recall": 50.0}


@pytest.mark.parametrize("rotate", [False, True])
def test_sampler_rotations_keep_image_and_labels_aligned(rotate: bool) -> None:
    from safeland.segmentation.data import LabelledImage
    from safeland.training.train import _Sampler

    lab = np.zeros((64, 64), np.uint8)
    lab[:32, :32] = 1  # one asymmetric corner
    img = np.zeros((64, 64, 3), np.uint8)
    img[..., 0] = np.where(lab == 1, 200, 50)
    img[..., 1] = np.where(lab == 1, 50, 200)
    s = _Sampler([LabelledImage("x/0", img, lab)], 64, 0.0, np.random.default_rng(1), rotate=rotate)
    corners = set()
    for _ in range(60):
        im, lb = s.sample()
        assert im.shape == (64, 64, 3) and lb.shape == (64, 64)
        # brightness / contrast jitter is monotonic: the channel order still tells the label
        # (away from the edge, where the bilinear image and the nearest-neighbour labels blend)
        d = im[..., 0].astype(int) - im[..., 1].astype(int)
        # (OpenCV's nearest-neighbour resize is up to a pixel off its bilinear one at the edge)
        agree = np.concatenate([lb[d > 60] == 1, lb[d < -60] == 0])
        assert agree.mean() > 0.97
        assert np.mean(np.abs(d) > 60) > 0.8
        ys, xs = np.nonzero(lb == 1)
        corners.add((bool(ys.mean() < 32), bool(xs.mean() < 32)))
    # flips alone reach two corners; rotations and flips reach all four
    assert len(corners) == (4 if rotate else 2)


def test_color_jitter_changes_colours_not_labels() -> None:
    from safeland.segmentation.data import LabelledImage
    from safeland.training.train import _Sampler

    rng = np.random.default_rng(2)
    img = rng.integers(0, 255, (48, 48, 3), dtype=np.uint8)
    lab = rng.integers(0, 5, (48, 48), dtype=np.uint8)
    plain = _Sampler([LabelledImage("x/0", img, lab)], 48, 0.0, np.random.default_rng(3))
    jit = _Sampler(
        [LabelledImage("x/0", img, lab)], 48, 0.0, np.random.default_rng(3), color_aug=True
    )
    # the first draw: the same geometry from the same random stream, other colours
    (a, la), (b, lb) = plain.sample(), jit.sample()
    np.testing.assert_array_equal(la, lb)
    assert a.dtype == b.dtype == np.uint8 and a.shape == b.shape
    assert np.mean(np.abs(a.astype(int) - b.astype(int))) > 1.0


def test_train_segmenter_step_cap_device_eval_every_and_init(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from transformers import SegformerForSemanticSegmentation

    out = tmp_path / "run"
    args = ["train-segmenter", "--data", str(two_pairs), "--out", str(out), "--arch", "test-micro"]
    args += ["--batch", "1", "--crop", "64", "--holdout", "graz_seq6", "--minutes", "5"]
    # a near-zero learning rate: after the capped steps the weights are still the --init ones
    run = [*args, "--device", "cpu", "--amp", "--max-steps", "2", "--eval-every", "0.0001"]
    assert main([*run, "--lr", "1e-12", "--init", str(tiny_folder)]) == 0
    err = capsys.readouterr().err
    assert "initialised from" in err and "step cap reached at step 2" in err
    assert "mixed precision is for CUDA only" in err
    rec = json.loads((out / "train_record.json").read_text())
    assert rec["steps"] == 2 and rec["device"] == "cpu" and rec["amp"] is None
    assert len(rec["history"]) == 3  # after each step (--eval-every) and the final score
    assert set(rec["weights_bytes"]) >= {"model.onnx", "model.safetensors"}
    a = SegformerForSemanticSegmentation.from_pretrained(str(tiny_folder)).state_dict()
    b = SegformerForSemanticSegmentation.from_pretrained(str(out / "model")).state_dict()
    w = "decode_head.classifier.weight"
    np.testing.assert_allclose(b[w].float().numpy(), a[w].numpy(), rtol=2e-3, atol=1e-3)

    bad = [
        (["--device", "tpu"], "--device"),
        (["--max-steps", "-1"], "--max-steps"),
        (["--eval-every", "0"], "--eval-every"),
        (["--init", str(tmp_path)], "not a test-micro model folder (no config.json)"),
        (["--holdout", "graz_seq9"], "--holdout graz_seq9: no such sequence"),
    ]
    import torch

    if not torch.cuda.is_available():
        bad.append((["--device", "cuda"], "no CUDA device"))
    for extra, words in bad:
        assert main([*args, "--out", str(tmp_path / "bad"), *extra]) == 2
        e = capsys.readouterr().err.strip()
        assert e.startswith("safeland: error:") and words in e and "\n" not in e, e


def test_holdout_split_is_by_sequence_and_refuses_unknown_names(
    aerial_root: Path, tmp_path: Path
) -> None:
    from safeland.core.errors import SegmentationError
    from safeland.training.train import load_real, unheld_sources

    # three real sequences of two sources, two frames each; graz_seq6b would catch a prefix match
    data = tmp_path / "aerial"
    for src, dst in (
        ("aeroscapes_seq7", "aeroscapes_seq7"),
        ("graz_seq6", "graz_seq6"),
        ("graz_extra", "graz_seq6b"),
    ):
        for img in sorted((aerial_root / src / "images").iterdir())[:2]:
            for sub, path in (
                ("images", img),
                ("labels", aerial_root / src / "labels" / (img.stem + ".png")),
            ):
                (data / dst / sub).mkdir(parents=True, exist_ok=True)
                shutil.copy(path, data / dst / sub / path.name)

    real, held = load_real(data, ("graz_seq6",))
    assert sorted(it.name.split("/")[0] for it in held) == ["graz_seq6"] * 2
    assert sorted({it.name.split("/")[0] for it in real}) == ["aeroscapes_seq7", "graz_seq6b"]
    assert not {it.name for it in real} & {it.name for it in held}
    assert unheld_sources(real, held) == ["aeroscapes"]
    real, held = load_real(data, ("aeroscapes_seq7", "graz_seq6"))
    assert len(real) == 2 and len(held) == 4 and unheld_sources(real, held) == []

    # a typo would hold nothing out and score the model on its own training frames
    with pytest.raises(SegmentationError, match=r"--holdout graz_seq7: no such sequence in .*"):
        load_real(data, ("aeroscapes_seq7", "graz_seq7"))


def test_balanced_sampler_draws_each_dataset_equally_often() -> None:
    from safeland.segmentation.data import LabelledImage
    from safeland.training.train import _Sampler

    img = np.zeros((8, 8, 3), np.uint8)
    lab = np.zeros((8, 8), np.uint8)
    # nine TU Graz frames in two folders, one Aeroscapes frame
    items = [LabelledImage(f"graz_extra/{i}", img, lab) for i in range(6)]
    items += [LabelledImage(f"graz_seq5/{i}", img, lab) for i in range(3)]
    items.append(LabelledImage("aeroscapes_seq2/0", img, lab))

    def aeroscapes_share(balance: bool) -> float:
        s = _Sampler(items, 8, 0.0, np.random.default_rng(4), balance_sources=balance)
        picks = [s.pick() for _ in range(4000)]
        return float(np.mean([items[k].name.startswith("aeroscapes") for k in picks]))

    assert abs(aeroscapes_share(False) - 0.1) < 0.02  # one image in ten
    assert abs(aeroscapes_share(True) - 0.5) < 0.03  # one dataset in two
    # within a dataset every image is still drawn (both graz folders)
    s = _Sampler(items, 8, 0.0, np.random.default_rng(5), balance_sources=True)
    assert {s.pick() for _ in range(2000)} == set(range(len(items)))
