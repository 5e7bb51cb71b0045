"""The mapping benchmark: projection + registration + fusion + spot detection on the default map.

Measures this machine's memcpy bandwidth in the same run and reports the step's ratio to the
memory-bandwidth bound: bytes the step must read and write divided by that bandwidth.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from time import perf_counter
from typing import Any

import numpy as np

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES, Cls, class_id
from safeland.core.config import SafelandConfig
from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.core.mapping import GroundMap, Observation
from safeland.core.spots import find_candidates

__all__ = ["bench_mapping", "memcpy_bandwidth_gb_s", "synthetic_softmax"]


def memcpy_bandwidth_gb_s(size_mb: int = 128, repeats: int = 7) -> float:
    """Best-of memcpy bandwidth in GB/s, counting bytes read plus bytes written."""
    n = size_mb * 1024 * 1024 // 8
    src = np.ones(n, dtype=np.float64)
    dst = np.empty_like(src)
    best = math.inf
    for _ in range(repeats):
        t0 = perf_counter()
        np.copyto(dst, src)
        best = min(best, perf_counter() - t0)
    return 2 * src.nbytes / best / 1e9


def synthetic_softmax(h: int, w: int, seed: int) -> np.ndarray:
    """A plausible softmax (C, h, w): blobs of grass, road, trees, a person, with soft edges."""
    rng = np.random.default_rng(seed)
    logits = rng.normal(0.0, 0.5, size=(NUM_CLASSES, h, w)).astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w]
    logits[Cls.GRASS] += 3.0
    for c, n in ((Cls.ROAD, 2), (Cls.TREE, 4), (Cls.ROOF, 1), (Cls.PERSON, 2)):
        for _ in range(n):
            cy, cx = rng.uniform(0, h), rng.uniform(0, w)
            r = rng.uniform(2, 6) if c == Cls.PERSON else rng.uniform(8, 25)
            logits[c] += 6.0 * ((yy - cy) ** 2 + (xx - cx) ** 2 < r * r)
    e = np.exp(logits - logits.max(axis=0, keepdims=True))
    return (e / e.sum(axis=0, keepdims=True)).astype(np.float32)


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs)
    return {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90))}


def bench_mapping(
    *,
    frames: int = 200,
    warmup: int = 20,
    altitude_m: float = 30.0,
    config: SafelandConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Time the mapping step on a moving drone; returns the `{"mapping": ...}` JSON block."""
    cfg = config or SafelandConfig()
    cam_full = PinholeCamera.from_hfov(
        cfg.camera.width_px, cfg.camera.height_px, cfg.camera.hfov_deg
    )
    cam = cam_full.resized(cam_full.width_px // 4, cam_full.height_px // 4)
    softmaxes = [synthetic_softmax(cam.height_px, cam.width_px, s) for s in range(8)]
    gmap = GroundMap(cfg.map, cfg.fusion)
    safe = tuple(class_id(n) for n in cfg.spots.safe_classes)
    T_body_cam = T_body_cam_nadir()
    step_ms: list[float] = []
    stages: dict[str, list[float]] = {
        k: [] for k in ("register", "footprint", "fuse", "classify", "spots")
    }
    observed_cells: list[int] = []
    for i in range(warmup + frames):
        t = i * 0.1  # 10 Hz, 5 m/s along a gentle curve, small attitude changes
        x, y = 5.0 * t, 8.0 * math.sin(0.05 * t)
        R = rot_from_euler(0.03 * math.sin(t), 0.04 * math.cos(0.7 * t), 0.2 * math.sin(0.1 * t))
        T_world_body = make_T(R, [x, y, altitude_m])
        obs = Observation(
            probs=softmaxes[i % len(softmaxes)],
            camera=cam,
            T_world_cam=T_world_body @ T_body_cam,
            z_ground_m=0.0,
            agl_m=altitude_m,
        )
        t0 = perf_counter()
        timing = gmap.update(obs, (x, y), i)
        t1 = perf_counter()
        snap = gmap.snapshot()
        t2 = perf_counter()
        find_candidates(snap, safe_classes=safe, r_safe_m=cfg.spots.r_safe_m)
        t3 = perf_counter()
        if i >= warmup:
            step_ms.append((t3 - t0) * 1e3)
            for k in ("register", "footprint", "fuse"):
                stages[k].append(timing[k])
            stages["classify"].append((t2 - t1) * 1e3)
            stages["spots"].append((t3 - t2) * 1e3)
            observed_cells.append(int(snap.observed.sum()))
        if progress is not None:
            progress(i + 1, warmup + frames)
    bw = memcpy_bandwidth_gb_s()
    n2 = gmap.n * gmap.n
    k_cells = float(np.median(observed_cells))
    C = NUM_CLASSES
    # bytes the step must move: read the softmax and write + read its (h, w, C) likelihood;
    # read + write the observed cells' class values and write their summaries (best, class,
    # person, frame, observed: 14 B); classify reads the N x N summaries (14 B) and writes the
    # class map and observed mask (2 B); the spot search reads the class map once per safe class.
    bytes_step = (
        3 * softmaxes[0].nbytes + k_cells * (2 * C * 4 + 14) + n2 * (14 + 2) + n2 * len(safe)
    )
    bound_ms = bytes_step / (bw * 1e9) * 1e3
    step = _stats(step_ms)
    return {
        "mapping": {
            "step_ms": step,
            "stages_ms": {k_: float(np.median(v)) for k_, v in stages.items()},
            "stages_p90_ms": {k_: float(np.percentile(v, 90)) for k_, v in stages.items()},
            "bound_ms": bound_ms,
            "ratio_to_bound": step["p50"] / bound_ms,
            "bytes_per_step": int(bytes_step),
            "memcpy_gb_s": bw,
            "observed_cells": int(k_cells),
            "frames": frames,
            "map_cells": [gmap.n, gmap.n, C],
            "softmax_shape": list(softmaxes[0].shape),
            "altitude_m": altitude_m,
        }
    }
