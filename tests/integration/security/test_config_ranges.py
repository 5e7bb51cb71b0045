"""Config values get sane ranges; a bad config file is one line, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from safeland.core.config import SafelandConfig, config_from_dict, load_config
from safeland.core.errors import ConfigError

SAFELAND = [sys.executable, "-m", "safeland"]


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"map": {"cell_m": 1e-6}}, "map.cell_m"),  # the 711 PiB allocation
        ({"map": {"cell_m": 0.04}}, "map.cell_m"),
        ({"map": {"size_m": 1001.0}}, "map.size_m"),  # 4004 cells at 0.25 m
        ({"map": {"size_m": 1e300}}, "map.size_m"),
        ({"map": {"max_range_agl_factor": 1e9}}, "map.max_range_agl_factor"),
        ({"map": {"max_range_m": 0.0}}, "map.max_range_m"),
        ({"map": {"max_range_m": float("nan")}}, "map.max_range_m"),
        ({"sim": {"camera_hfov_deg": 180.0}}, "sim.camera_hfov_deg"),
        ({"sim": {"camera_hfov_deg": float("nan")}}, "sim.camera_hfov_deg"),
        ({"camera": {"width_px": 100_000}}, "camera.width_px"),
        ({"camera": {"distortion": [0.0, 0.0, 0.0, 0.0, float("nan")]}}, "camera.distortion"),
        ({"camera": {"mount_pitch_deg": 400.0}}, "camera.mount_pitch_deg"),
        ({"spots": {"r_safe_m": 1e6}}, "spots.r_safe_m"),
        ({"behavior": {"search_altitude_m": 1e7}}, "behavior.search_altitude_m"),
        ({"behavior": {"guard_m": 1e9}}, "behavior.guard_m"),
        ({"segmentation": {"threads": 100_000}}, "segmentation.threads"),
        ({"sim": {"physics_hz": 1e9, "telemetry_hz": 1e9}}, "sim.telemetry_hz"),
        ({"sim": {"perception_hz": 1e6}}, "sim.perception_hz"),
        ({"sim": {"max_time_s": 1e12}}, "sim.max_time_s"),
        ({"sim": {"world_res_m": 1e-5}}, "sim.world_res_m"),
        ({"sim": {"world_size_m": 5000.0}}, "sim.world_size_m"),  # 50,000 cells at 0.1 m
    ],
)
def test_out_of_range_values_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as err:
        config_from_dict(data)
    assert "\n" not in str(err.value)


def test_largest_allowed_map_and_defaults_still_load() -> None:
    cfg = config_from_dict({"map": {"size_m": 200.0, "cell_m": 0.05}})
    assert cfg.map.cells == 4000
    assert config_from_dict({}) == SafelandConfig()


def test_bad_config_files_are_one_line(tmp_path: Path) -> None:
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes("[map]\n# r\xe9glage\ncell_m = 0.25\n".encode("latin-1"))
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    cases = {
        latin1: "not UTF-8",
        tmp_path: "cannot read config",  # a folder
        tmp_path / "absent.toml": "cannot read config",
        deep: "invalid TOML",
    }
    for path, what in cases.items():
        with pytest.raises(ConfigError, match=what):
            load_config(path)
        proc = subprocess.run(
            [*SAFELAND, "config", "--config", str(path)], capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and what in lines[0], proc.stderr
