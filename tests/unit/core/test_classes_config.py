"""classes and config: the paper's order, palette, sets, TOML, errors naming the key."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import tomllib

from safeland.core.classes import (
    CLASS_NAMES,
    DEFAULT_SAFE_CLASSES,
    DYNAMIC_CLASSES,
    PALETTE_RGB,
    UNKNOWN,
    Cls,
    class_id,
    colorize,
)
from safeland.core.config import SafelandConfig, config_from_dict, load_config, to_toml
from safeland.core.errors import ConfigError


def test_twenty_classes_in_paper_order():
    assert CLASS_NAMES[:5] == ("road", "dirt", "gravel", "rock", "grass")
    assert len(CLASS_NAMES) == 20
    assert CLASS_NAMES[Cls.PERSON] == "person" and int(Cls.PERSON) == 9
    assert CLASS_NAMES[-1] == "background" and CLASS_NAMES[18] == "train_track"
    assert [c.name.lower() for c in Cls] == list(CLASS_NAMES)


def test_palette_distinct_and_sets():
    assert PALETTE_RGB.shape == (20, 3)
    assert len({tuple(c) for c in PALETTE_RGB.tolist()}) == 20
    assert [CLASS_NAMES[c] for c in DEFAULT_SAFE_CLASSES] == ["grass", "gravel"]
    assert {CLASS_NAMES[c] for c in DYNAMIC_CLASSES} == {
        "person",
        "animal",
        "bicycle",
        "vehicle",
        "drone",
    }
    rgba = colorize(np.array([[Cls.GRASS, UNKNOWN]], dtype=np.uint8), alpha=200)
    assert rgba[0, 0].tolist() == [*PALETTE_RGB[Cls.GRASS].tolist(), 200]
    assert rgba[0, 1, 3] == 0
    with pytest.raises(ValueError, match="unknown class"):
        class_id("lava")


def test_defaults_are_the_papers():
    c = SafelandConfig()
    assert c.fusion.alpha == 0.1
    assert c.spots.r_safe_m == 3.0
    assert c.behavior.search_altitude_m == 15.0
    assert c.behavior.min_radius_altitude_m == 5.0
    assert c.behavior.landing_altitude_m == 2.0
    assert c.behavior.pause_s == 5.0
    assert c.map.size_m == 100.0 and c.map.cell_m == 0.25 and c.map.cells == 400


def test_toml_round_trip_and_override(tmp_path):
    c = SafelandConfig()
    assert config_from_dict(tomllib.loads(to_toml(c))) == c
    p = tmp_path / "c.toml"
    p.write_text("[fusion]\nalpha = 0.2\n[spots]\nsafe_classes = ['gravel']\n")
    loaded = load_config(p)
    assert loaded.fusion.alpha == 0.2 and loaded.spots.safe_classes == ("gravel",)
    assert loaded.map == c.map
    assert c.with_overrides({"spots.r_safe_m": 4}).spots.r_safe_m == 4.0


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"fusion": {"alfa": 0.1}}, "fusion.alfa"),
        ({"fusion": {"alpha": 1.5}}, "fusion.alpha"),
        ({"spots": {"safe_classes": ["lava"]}}, "spots.safe_classes"),
        ({"map": {"cell_m": "big"}}, "map.cell_m"),
        ({"mapp": {}}, "mapp"),
        ({"behavior": {"landing_altitude_m": 9.0}}, "behavior.min_radius_altitude_m"),
        ({"behavior": {"guard_m": -1.0}}, "behavior.guard_m"),
        ({"behavior": {"guard_m": "wide"}}, "behavior.guard_m"),
        ({"behavior": {"guard_altitude_m": 1.5}}, "behavior.guard_altitude_m"),
        ({"behavior": {"guard_classes": ["ghost"]}}, "behavior.guard_classes"),
        ({"behavior": {"guard_still_s": 0.0}}, "behavior.guard_still_s"),
        ({"behavior": {"guard_still_s": float("nan")}}, "behavior.guard_still_s"),
        ({"behavior": {"reject_s": 0.0}}, "behavior.reject_s"),
        ({"behavior": {"reject_s": -5.0}}, "behavior.reject_s"),
    ],
)
def test_bad_config_names_the_key(data, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        config_from_dict(data)


def test_cli_config_prints_toml_and_errors_in_one_line(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "safeland", "config"], capture_output=True, text=True, check=True
    )
    assert tomllib.loads(out.stdout)["fusion"]["alpha"] == 0.1
    bad = tmp_path / "bad.toml"
    bad.write_text("[fusion]\nalpha = -1\n")
    r = subprocess.run(
        [sys.executable, "-m", "safeland", "config", "--config", str(bad)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "fusion.alpha" in r.stderr
    assert "Traceback" not in r.stderr
