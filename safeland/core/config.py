"""One typed configuration, a section per stage, every default from the SafeLand paper.

Loaded once at the edge (`load_config`) from TOML; `to_toml` writes the effective configuration.
Validation happens in each section's `__post_init__` and raises `ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

from safeland.core.classes import CLASS_NAMES
from safeland.core.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "BehaviorConfig",
    "CameraConfig",
    "FusionConfig",
    "MapConfig",
    "SafelandConfig",
    "SegmentationConfig",
    "SIM_CAMERA_HFOV_DEG",
    "SimConfig",
    "SpotsConfig",
    "load_config",
    "config_from_dict",
    "to_toml",
]


def _positive(section: str, name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{section}.{name}: must be a positive number, got {value!r}")


def _fov_deg(section: str, name: str, value: float) -> None:
    """A pinhole field of view in degrees: open interval (0, 179)."""
    if not (isinstance(value, (int, float)) and 0.0 < value < 179.0):
        raise ConfigError(f"{section}.{name}: must be in (0, 179), got {value!r}")


def _at_most(section: str, name: str, value: float, limit: float, unit: str = "") -> None:
    """An upper bound that keeps allocations and loops sane (values are checked positive first)."""
    if value > limit:
        raise ConfigError(f"{section}.{name}: must be at most {limit:g}{unit}, got {value!r}")


#: the simulated camera's field of view across the width (`SimConfig.camera_hfov_deg`, and the
#: `sim:` camera's when its URI names none), degrees
SIM_CAMERA_HFOV_DEG = 90.0

#: the map's side in cells at most (the map holds side x side x classes float32 values)
MAX_MAP_CELLS = 4000
#: the finest map cell, metres
MIN_CELL_M = 0.05
#: the simulated world's side in raster cells at most (one byte each)
MAX_WORLD_CELLS = 10_000


def _fraction(section: str, name: str, value: float, *, open_low: bool = False) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= 1.0
    if ok and open_low and value == 0.0:
        ok = False
    if not ok:
        lo = "(0" if open_low else "[0"
        raise ConfigError(f"{section}.{name}: must be in {lo}, 1], got {value!r}")


def _class_names(section: str, name: str, values: tuple[str, ...]) -> None:
    for v in values:
        if v not in CLASS_NAMES:
            raise ConfigError(f"{section}.{name}: unknown class {v!r}")


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """Default camera when a source brings no CameraInfo (pixels, degrees, metres)."""

    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 60.0
    #: plumb_bob distortion k1, k2, p1, p2, k3
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    #: mount: camera pitch from nadir about body y, degrees (0 = straight down)
    mount_pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        for n in ("width_px", "height_px"):
            v = getattr(self, n)
            if not (isinstance(v, int) and v > 0):
                raise ConfigError(f"camera.{n}: must be a positive integer, got {v!r}")
            _at_most("camera", n, v, 8192, " px")
        _fov_deg("camera", "hfov_deg", self.hfov_deg)
        if len(self.distortion) != 5:
            raise ConfigError("camera.distortion: needs 5 plumb_bob coefficients k1 k2 p1 p2 k3")
        for k in self.distortion:
            if not math.isfinite(k):
                raise ConfigError(f"camera.distortion: coefficients must be finite, got {k!r}")
        if not (-90.0 <= self.mount_pitch_deg <= 90.0):
            raise ConfigError(
                f"camera.mount_pitch_deg: must be in [-90, 90], got {self.mount_pitch_deg!r}"
            )


@dataclass(frozen=True, slots=True)
class MapConfig:
    """The metric ground map: world-aligned, centred under the UAV."""

    size_m: float = 100.0
    cell_m: float = 0.25
    #: below this largest class value a cell is UNKNOWN
    evidence_threshold: float = 0.25
    #: rays meeting the ground farther than this multiple of AGL are not mapped (grazing rays)
    max_range_agl_factor: float = 4.0
    #: nor are ground points farther than this from below the camera, metres (inf: no limit).
    #: Fusing costs the footprint's area, which grows with the square of the height; 30 m
    #: reaches past the corners of a 90-degree view from the search altitude (15 m: 18.8 m), so
    #: it only trims the views from higher up, where no spot is landed on without descending
    max_range_m: float = 30.0

    def __post_init__(self) -> None:
        _positive("map", "size_m", self.size_m)
        _positive("map", "cell_m", self.cell_m)
        _fraction("map", "evidence_threshold", self.evidence_threshold, open_low=True)
        _positive("map", "max_range_agl_factor", self.max_range_agl_factor)
        _at_most("map", "max_range_agl_factor", self.max_range_agl_factor, 100.0)
        r = self.max_range_m
        if not (isinstance(r, (int, float)) and not math.isnan(r) and r >= 1.0):
            raise ConfigError(f"map.max_range_m: must be a number >= 1 (or inf), got {r!r}")
        if self.cell_m < MIN_CELL_M:
            raise ConfigError(f"map.cell_m: must be at least {MIN_CELL_M} m, got {self.cell_m!r}")
        if self.size_m / self.cell_m < 8:
            raise ConfigError("map.size_m: must span at least 8 cells")
        if self.size_m / self.cell_m > MAX_MAP_CELLS:
            raise ConfigError(
                f"map.size_m: at most {MAX_MAP_CELLS} cells a side (size_m / cell_m), got "
                f"{self.size_m!r} / {self.cell_m!r} = {self.size_m / self.cell_m:.0f}"
            )

    @property
    def cells(self) -> int:
        """Map side in cells."""
        return int(round(self.size_m / self.cell_m))


@dataclass(frozen=True, slots=True)
class FusionConfig:
    """Bayesian fusion with semantic decay (docs/method.md §4)."""

    #: the decay factor: EMA weight of the previous map and linear decay per unobserved frame
    alpha: float = 0.1
    #: the conservative person rule when a pixel's argmax is person: "certain" sets the person
    #: likelihood to 1 and the others to 0 (so a person on confidently mapped grass is seen at
    #: once); "literal" only sets L[person] = 1 (the prior can outvote it); "off" disables it
    person_rule: str = "certain"
    #: weight of a uniform distribution mixed into the prior, so no class is ever impossible
    prior_floor: float = 0.05

    def __post_init__(self) -> None:
        _fraction("fusion", "alpha", self.alpha, open_low=True)
        _fraction("fusion", "prior_floor", self.prior_floor)
        if self.person_rule not in ("certain", "literal", "off"):
            raise ConfigError(
                f"fusion.person_rule: must be certain, literal or off, got {self.person_rule!r}"
            )


@dataclass(frozen=True, slots=True)
class SpotsConfig:
    """Landing spots by distance transform (docs/method.md §5)."""

    r_safe_m: float = 3.0
    #: ranked safe set; earlier classes win clearance ties
    safe_classes: tuple[str, ...] = ("grass", "gravel")
    #: "clearance" (largest clearance) or "nearest" (nearest candidate to the UAV)
    policy: str = "clearance"

    def __post_init__(self) -> None:
        _positive("spots", "r_safe_m", self.r_safe_m)
        _at_most("spots", "r_safe_m", self.r_safe_m, 100.0, " m")
        if not self.safe_classes:
            raise ConfigError("spots.safe_classes: needs at least one class")
        _class_names("spots", "safe_classes", self.safe_classes)
        if self.policy not in ("clearance", "nearest"):
            raise ConfigError(
                f"spots.policy: must be 'clearance' or 'nearest', got {self.policy!r}"
            )


@dataclass(frozen=True, slots=True)
class BehaviorConfig:
    """The behaviour tree's altitudes (metres AGL), pause and watchdogs (seconds)."""

    search_altitude_m: float = 15.0
    min_radius_altitude_m: float = 5.0
    landing_altitude_m: float = 2.0
    pause_s: float = 5.0
    stale_perception_s: float = 1.0
    #: horizontal distance to the waypoint at which the descent may start
    waypoint_tolerance_m: float = 0.5
    #: horizontal speed while searching with no candidate
    search_speed_m_s: float = 3.0
    #: below this height a person within r_safe + guard_m of the spot pauses the descent (beyond
    #: the paper): a nadir camera stops seeing the whole zone at about 7 m, so someone walking in
    #: during the last seconds would be seen by nobody
    guard_altitude_m: float = 10.0
    #: width of that guard ring around the zone; 0 turns the guard off (the paper's rule)
    guard_m: float = 6.0
    #: the classes the guard ring watches (things that walk in on their own)
    guard_classes: tuple[str, ...] = ("person", "animal")
    #: someone the map has seen standing on the same spot for this long is left out of the
    #: guard ring (inside r_safe they still count): a person who stands still is not walking
    #: in, and people standing by the only field must not keep the drone in the air for good;
    #: inf watches everyone
    guard_still_s: float = 20.0
    #: how long a spot the drone aborted stays out of the choice (view and history); while the
    #: cause is still on the map the spot is ruled out anyway, so this only keeps the reroute
    #: from going straight back to it
    reject_s: float = 15.0

    def __post_init__(self) -> None:
        for n in (
            "search_altitude_m",
            "min_radius_altitude_m",
            "landing_altitude_m",
            "pause_s",
            "stale_perception_s",
            "waypoint_tolerance_m",
            "search_speed_m_s",
            "guard_altitude_m",
            "reject_s",
        ):
            _positive("behavior", n, getattr(self, n))
        for n in ("search_altitude_m", "guard_altitude_m"):
            _at_most("behavior", n, getattr(self, n), 1000.0, " m")
        if not (self.landing_altitude_m < self.min_radius_altitude_m < self.search_altitude_m):
            raise ConfigError(
                "behavior.min_radius_altitude_m: need landing < min_radius < search altitude"
            )
        g = self.guard_m
        if not (isinstance(g, (int, float)) and math.isfinite(g) and 0.0 <= g <= 100.0):
            raise ConfigError(f"behavior.guard_m: must be a number in [0, 100], got {g!r}")
        if not self.guard_altitude_m > self.landing_altitude_m:
            raise ConfigError(
                "behavior.guard_altitude_m: must be above the landing altitude, "
                f"got {self.guard_altitude_m!r}"
            )
        _class_names("behavior", "guard_classes", self.guard_classes)
        t = self.guard_still_s
        if not (isinstance(t, (int, float)) and not math.isnan(t) and t > 0.0):
            raise ConfigError(f"behavior.guard_still_s: must be a number > 0 (or inf), got {t!r}")


@dataclass(frozen=True, slots=True)
class SegmentationConfig:
    """Which segmenter runs and where its model lives."""

    #: truth | noisy | segformer | onnx | model (the shipped model)
    backend: str = "truth"
    model_path: str = ""
    #: TOML label map (model class -> SafeLand class or "ignore") for a model trained on another
    #: label set; "" = the model folder's label_map.toml when there is one
    label_map: str = ""
    threads: int = 2

    def __post_init__(self) -> None:
        if self.backend not in ("truth", "noisy", "segformer", "onnx", "model"):
            raise ConfigError(
                "segmentation.backend: must be one of truth, noisy, segformer, onnx, model; "
                f"got {self.backend!r}"
            )
        if not (isinstance(self.threads, int) and 0 < self.threads <= 256):
            raise ConfigError(
                f"segmentation.threads: must be an integer in 1-256, got {self.threads!r}"
            )


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The closed-loop simulator: rates, vehicle limits, people and the noisy segmenter."""

    #: perception rate in simulated time (the paper's Jetson ran 1.3 to 12 Hz)
    perception_hz: float = 10.0
    #: telemetry ticks of the behaviour tree between frames
    telemetry_hz: float = 20.0
    #: vehicle and people integration rate
    physics_hz: float = 50.0
    #: start altitude above the ground, metres
    altitude_m: float = 50.0
    #: the simulated camera's field of view across the image width, degrees ([camera] gives its
    #: size, distortion and mount). 90 keeps the whole 3 m zone in view down to 4 m and the
    #: guard ring (9 m) down to 12 m; at 60 someone can walk in unseen below 6.9 m
    camera_hfov_deg: float = SIM_CAMERA_HFOV_DEG
    #: a trial that has not touched down by then fails
    max_time_s: float = 300.0
    scene: str = "industrial"
    world_size_m: float = 300.0
    world_res_m: float = 0.1
    #: vehicle limits (horizontal / vertical speed, acceleration) and the LAND descent speed
    max_h_speed_m_s: float = 5.0
    max_v_speed_m_s: float = 2.0
    max_accel_m_s2: float = 2.0
    land_speed_m_s: float = 1.0
    #: telemetry noise (std): position metres, AGL metres, attitude radians
    pose_noise_m: float = 0.0
    agl_noise_m: float = 0.0
    attitude_noise_rad: float = 0.0
    #: people: share of intruders (the first person always is one) and of people standing still
    intruder_fraction: float = 0.35
    standing_fraction: float = 0.25
    #: probability that an intruder stays in the zone once there
    intruder_stay_prob: float = 0.4
    #: people spawn within this distance of the start point
    people_spread_m: float = 30.0
    #: noisy segmenter: probability a region is confused with a similar class per frame
    noise_confusion_rate: float = 0.05
    #: std of the Gaussian blur of the class boundaries, segmenter pixels
    noise_blur_px: float = 0.8
    #: expected false person blobs per frame
    noise_false_person_rate: float = 0.05
    #: probability that a given person is missed in a frame
    noise_missed_person_rate: float = 0.1
    #: confidence of the winning class (most of the rest goes to its confusion partner)
    noise_peak: float = 0.85
    #: softmax mass shared by all the other classes (a network is rarely unsure between
    #: grass and person: with too much mass there, a person's cell never clears)
    noise_floor: float = 0.01

    def __post_init__(self) -> None:
        for n in (
            "perception_hz",
            "telemetry_hz",
            "physics_hz",
            "altitude_m",
            "max_time_s",
            "world_size_m",
            "world_res_m",
            "max_h_speed_m_s",
            "max_v_speed_m_s",
            "max_accel_m_s2",
            "land_speed_m_s",
            "people_spread_m",
            "noise_peak",
        ):
            _positive("sim", n, getattr(self, n))
        for n in (
            "pose_noise_m",
            "agl_noise_m",
            "attitude_noise_rad",
            "noise_blur_px",
            "noise_false_person_rate",
        ):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"sim.{n}: must be a number >= 0, got {v!r}")
        for n in (
            "intruder_fraction",
            "standing_fraction",
            "intruder_stay_prob",
            "noise_confusion_rate",
            "noise_missed_person_rate",
            "noise_peak",
            "noise_floor",
        ):
            _fraction("sim", n, getattr(self, n))
        if self.noise_peak + self.noise_floor > 1.0:
            raise ConfigError("sim.noise_floor: noise_peak + noise_floor must not exceed 1")
        _fov_deg("sim", "camera_hfov_deg", self.camera_hfov_deg)
        if self.scene not in ("industrial", "urban", "rural"):
            raise ConfigError(f"sim.scene: must be industrial, urban or rural, got {self.scene!r}")
        if self.physics_hz < self.telemetry_hz:
            raise ConfigError("sim.physics_hz: must be >= sim.telemetry_hz")
        for n, limit, unit in (
            ("perception_hz", 100.0, " Hz"),
            ("telemetry_hz", 1000.0, " Hz"),
            ("physics_hz", 1000.0, " Hz"),
            ("altitude_m", 1000.0, " m"),
            ("max_time_s", 86_400.0, " s"),
            ("max_h_speed_m_s", 100.0, " m/s"),
            ("max_v_speed_m_s", 100.0, " m/s"),
            ("max_accel_m_s2", 100.0, " m/s^2"),
            ("land_speed_m_s", 100.0, " m/s"),
            ("people_spread_m", 10_000.0, " m"),
            ("noise_blur_px", 100.0, " px"),
            ("noise_false_person_rate", 1000.0, ""),
        ):
            _at_most("sim", n, getattr(self, n), limit, unit)
        if self.world_res_m < 0.01:
            raise ConfigError(f"sim.world_res_m: must be at least 0.01 m, got {self.world_res_m!r}")
        if self.world_size_m / self.world_res_m > MAX_WORLD_CELLS:
            raise ConfigError(
                f"sim.world_size_m: at most {MAX_WORLD_CELLS} raster cells a side "
                f"(world_size_m / world_res_m), got {self.world_size_m / self.world_res_m:.0f}"
            )


@dataclass(frozen=True, slots=True)
class SafelandConfig:
    """The whole configuration; a section per stage."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    map: MapConfig = field(default_factory=MapConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    spots: SpotsConfig = field(default_factory=SpotsConfig)
    behavior: BehaviorConfig = field(default_factory=BehaviorConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    def replace(self, **sections: Any) -> SafelandConfig:
        """Return a copy with whole sections replaced."""
        return dataclasses.replace(self, **sections)

    def with_overrides(self, overrides: dict[str, Any]) -> SafelandConfig:
        """Return a copy with dotted keys overridden, e.g. ``{"fusion.alpha": 0.2}``."""
        nested: dict[str, dict[str, Any]] = {}
        for key, value in overrides.items():
            section, _, name = key.partition(".")
            if not name:
                raise ConfigError(f"{key}: expected section.key")
            nested.setdefault(section, {})[name] = value
        return _merge(self, nested, prefix="")


def _coerce(prefix: str, tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{prefix}: must be a list, got {value!r}")
        (item_tp, *_rest) = typing.get_args(tp)
        return tuple(_coerce(prefix, item_tp, v) for v in value)
    if origin in (Union, types.UnionType):
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{prefix}: must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{prefix}: must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{prefix}: must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{prefix}: must be a string, got {value!r}")
        return value
    return value


def _merge(obj: Any, data: dict[str, Any], *, prefix: str) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix.rstrip('.')}: must be a table")
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in names:
            raise ConfigError(f"{prefix}{key}: unknown key")
        tp = hints[key]
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            changes[key] = _merge(current, value, prefix=f"{prefix}{key}.")
        else:
            changes[key] = _coerce(f"{prefix}{key}", tp, value)
    try:
        return dataclasses.replace(obj, **changes)
    except TypeError as err:  # pragma: no cover - guarded by the checks above
        raise ConfigError(f"{prefix.rstrip('.')}: {err}") from err


def config_from_dict(data: dict[str, Any]) -> SafelandConfig:
    """Build a config from a nested dict (as TOML parses it), over the defaults."""
    return _merge(SafelandConfig(), data, prefix="")


#: a config file larger than this is refused unread
_MAX_CONFIG_BYTES = 1 << 20


def load_config(path: str | Path | None) -> SafelandConfig:
    """Load a TOML file over the defaults; `None` gives the defaults.

    Raises:
        ConfigError: missing file, TOML syntax, unknown key or bad value (the message names it).
    """
    if path is None:
        return SafelandConfig()
    p = Path(path)
    try:
        if p.stat().st_size > _MAX_CONFIG_BYTES:
            raise ConfigError(f"{p}: not a config (over {_MAX_CONFIG_BYTES >> 20} MiB)")
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{p}: cannot read config ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte {err.start}); a config is a TOML file in UTF-8"
        ) from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{p}: invalid TOML ({err})") from err
    except RecursionError as err:  # deeply nested arrays or tables
        raise ConfigError(f"{p}: invalid TOML (nested too deeply)") from err
    return config_from_dict(data)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        escaped = v.replace("\\", "\\\\").replace('"', '\\"')
        return f'"{escaped}"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(cfg: SafelandConfig) -> str:
    """The effective configuration as TOML that `load_config` reads back to an equal config."""
    lines: list[str] = []
    for f in dataclasses.fields(cfg):
        section = getattr(cfg, f.name)
        lines.append(f"[{f.name}]")
        for sf in dataclasses.fields(section):
            lines.append(f"{sf.name} = {_toml_value(getattr(section, sf.name))}")
        lines.append("")
    return "\n".join(lines)
