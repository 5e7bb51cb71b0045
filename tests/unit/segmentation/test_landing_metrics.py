"""What a landing needs from eval-segmenter: safe-ground IoU and spot agreement with the labels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safeland.cli.main import main
from safeland.core.classes import Cls
from safeland.segmentation.evaluate import ConfusionMatrix, SpotAgreement, SpotSettings
from safeland.segmentation.labels import IGNORE

#: 0.1 m per pixel, 0.25 m cells, r_safe 3 m: a 200 x 200 px frame is a 20 m square
SETTINGS = SpotSettings(m_per_px=0.1)


def test_safe_ground_iou_merges_grass_and_gravel() -> None:
    t = np.array([[Cls.GRASS, Cls.GRAVEL, Cls.ROAD, Cls.ROAD, IGNORE]], np.uint8)
    # gravel called grass is still safe ground; road called gravel is a false safe pixel
    p = np.array([[Cls.GRAVEL, Cls.GRASS, Cls.GRAVEL, Cls.ROAD, Cls.GRASS]], np.uint8)
    cm = ConfusionMatrix()
    cm.add(t, p)
    sg = cm.safe_ground()
    # tp 2, truth 2, predicted 3 (the ignored pixel is not scored) -> 2 / 3
    assert sg["safe_ground_iou"] == pytest.approx(66.67, abs=0.01)
    assert sg["safe_ground_recall"] == 100.0
    assert sg["safe_ground_precision"] == pytest.approx(66.67, abs=0.01)
    # per class both are 0: the merged figure is what a landing needs
    assert cm.summary()["per_class"]["grass"] == 0.0
    assert cm.safe_ground((Cls.GRASS,))["safe_ground_iou"] == 0.0
    empty = ConfusionMatrix()
    empty.add(np.full((2, 2), Cls.ROAD, np.uint8), np.full((2, 2), Cls.ROAD, np.uint8))
    assert empty.safe_ground()["safe_ground_iou"] is None


def _field(size: int = 300) -> np.ndarray:
    """Road everywhere (a 30 m square frame), a 10 x 10 m lawn (100 px) in one corner."""
    t = np.full((size, size), Cls.ROAD, np.uint8)
    t[20:120, 20:120] = Cls.GRASS
    return t


def test_spot_agreement_counts_found_missed_and_unsafe_choices() -> None:
    sa = SpotAgreement(SETTINGS)
    truth = _field()
    sa.add(truth, truth)  # found, selected inside the lawn
    sa.add(truth, np.full_like(truth, Cls.ROAD))  # missed: no spot predicted
    # a lawn painted on the road in the other corner: a spot, but where the labels have none
    wrong = np.full_like(truth, Cls.ROAD)
    wrong[160:290, 160:290] = Cls.GRASS
    sa.add(truth, wrong)
    # labels without room (a 4 m lawn): not counted in spot_frames; a predicted spot is unsafe
    small = np.full_like(truth, Cls.ROAD)
    small[130:170, 130:170] = Cls.GRASS
    sa.add(small, np.full_like(truth, Cls.GRASS))
    s = sa.summary()
    assert s["spot_frames"] == 3 and s["spot_found"] == 2
    assert s["spot_recall"] == pytest.approx(66.67, abs=0.01)
    assert s["spot_selected"] == 3 and s["spot_selected_safe"] == 1
    assert s["spot_precision"] == pytest.approx(33.33, abs=0.01)


def test_unlabelled_pixels_are_no_room_and_not_unsafe() -> None:
    truth = _field()
    truth[65:75, 65:75] = IGNORE  # unlabelled in the middle of the lawn: UNKNOWN in the grid
    sa = SpotAgreement(SETTINGS)
    sa.add(truth, _field())
    s = sa.summary()
    # the 1 m hole splits the lawn's room below 3 m in the labels, so no truth spot; the predicted
    # spot's zone holds the unknown cells, which do not make it unsafe (the pipeline's own rule)
    assert s["spot_frames"] == 0 and s["spot_selected"] == 1 and s["spot_selected_safe"] == 1


def test_spot_scale_from_altitude_and_fov() -> None:
    st = SpotSettings(altitude_m=30.0, hfov_deg=60.0)
    assert st.gsd_m(640) == pytest.approx(2 * 30 * np.tan(np.radians(30)) / 640)
    assert SpotSettings(m_per_px=0.07).gsd_m(640) == 0.07
    with pytest.raises(ValueError, match="r_safe_m"):
        SpotSettings(r_safe_m=0.0)


def test_eval_segmenter_json_has_the_landing_keys(
    two_pairs: Path, tiny_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.json"
    cfg = tmp_path / "c.toml"
    cfg.write_text("[spots]\nr_safe_m = 2.0\n")
    args = ["eval-segmenter", str(two_pairs), "--model", str(tiny_folder), "--json", str(out)]
    assert main([*args, "--config", str(cfg), "--altitude-m", "25"]) == 0
    res = json.loads(out.read_text())
    keys = (
        "safe_ground_iou",
        "safe_ground_recall",
        "safe_ground_precision",
        "spot_frames",
        "spot_found",
        "spot_recall",
        "spot_selected",
        "spot_selected_safe",
        "spot_precision",
    )
    for k in keys:
        assert k in res and all(k in s for s in res["sequences"].values())
    assert res["spot_settings"]["r_safe_m"] == 2.0 and res["spot_settings"]["altitude_m"] == 25.0
    assert res["spot_settings"]["safe_classes"] == ["grass", "gravel"]
    # the TU Graz frame has grass; Aeroscapes labels none (its vegetation is ignored)
    assert res["sequences"]["graz_seq6"]["safe_ground_iou"] is not None
    assert res["sequences"]["aeroscapes_seq7"]["safe_ground_iou"] is None
    assert res["spot_found"] <= res["spot_frames"] <= res["images"]
    text = capsys.readouterr().out
    assert "safe ground (grass, gravel as one class)" in text and "spots (r_safe 2 m" in text
