"""`safeland bench segmentation`: latency of each backend per input size, on this machine."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from safeland.core.camera import PinholeCamera
from safeland.core.classes import NUM_CLASSES
from safeland.core.errors import SegmentationError

__all__ = ["bench_segmentation"]


def _frame(width_px: int, height_px: int, rng: np.random.Generator) -> Any:
    from safeland.core.pipeline import Frame

    cam = PinholeCamera.from_hfov(width_px, height_px, 60.0)
    image = rng.integers(0, 256, (height_px, width_px, 3), dtype=np.uint8)
    truth = rng.integers(0, NUM_CLASSES, (height_px, width_px), dtype=np.uint8)
    T = np.eye(4)
    T[2, 3] = 20.0
    return Frame(0, cam, T, 20.0, image=image, truth_classes=truth)


def _time(fn: Callable[[], Any], repeats: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    ts, cs = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
        cs.append((time.process_time() - c0) * 1e3)
    a = np.asarray(ts)
    return {
        "p50_ms": round(float(np.percentile(a, 50)), 2),
        "p90_ms": round(float(np.percentile(a, 90)), 2),
        # CPU time of this process per call, all threads together: on a loaded machine the
        # wall time above is mostly waiting; an idle machine's wall time is about cpu / threads
        "cpu_p50_ms": round(float(np.percentile(np.asarray(cs), 50)), 2),
        "runs": repeats,
    }


def _bench_backend(
    name: str,
    folder: str,
    sizes: Sequence[tuple[int, int]],
    repeats: int,
    warmup: int,
    threads: int,
) -> tuple[dict[str, Any], dict[str, list[int]]]:
    """Time one backend (run in a fresh process, so runtimes' thread pools do not meet)."""
    from safeland.core.config import SegmentationConfig
    from safeland.segmentation.factory import make_segmenter

    rng = np.random.default_rng(0)
    if name == "truth":
        cfg = SegmentationConfig(backend="truth", threads=threads)
    elif name in ("onnx", "segformer"):
        cfg = SegmentationConfig(backend=name, model_path=folder, threads=threads)
    else:
        raise SegmentationError(f"bench segmentation: unknown backend {name!r}")
    seg = make_segmenter(cfg)
    times: dict[str, Any] = {}
    input_px: dict[str, list[int]] = {}
    for w, h in sizes:
        key = f"{w}x{h}"
        frame = _frame(w, h, rng)

        def once(s: Any = seg, f: Any = frame) -> Any:
            return s.segment(f)

        times[key] = _time(once, repeats, warmup)
        prep: Any = getattr(seg, "prep", None)
        if prep is not None:
            input_px[key] = list(prep.input_size(w, h))
    return times, input_px


def bench_segmentation(
    *,
    sizes: Sequence[tuple[int, int]] = ((512, 512), (640, 480)),
    backends: Sequence[str] = ("onnx", "segformer", "truth"),
    model: str | Path | None = None,
    repeats: int = 30,
    warmup: int = 3,
    threads: int = 2,
) -> dict[str, Any]:
    """Time `segment(frame)` (preprocessing + network + softmax) per backend and input size.

    "onnx" and "segformer" run the shipped model (or the model folder `model`) through onnxruntime
    and torch; "truth" is the simulator's one-hot downsampling. Each backend runs in its own
    process: in one process, torch after onnxruntime (or the reverse) ran several times slower
    here. The 1-minute load average goes with the figures: this machine is shared, so timings
    are noisy.

    Returns:
        `{"segmentation": {backend: {"WxH": {"p50_ms", "p90_ms", "cpu_p50_ms", "runs"}}},
        "segmentation_context": {...}}`
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from safeland.segmentation.backends import shipped_model_dir

    folder = Path(model) if model else shipped_model_dir()
    for name in backends:
        if name not in ("onnx", "segformer", "truth"):
            raise SegmentationError(f"bench segmentation: unknown backend {name!r}")
    out: dict[str, dict[str, Any]] = {}
    input_px: dict[str, dict[str, list[int]]] = {}
    load_before = os.getloadavg()[0]
    for name in backends:
        with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
            times, px = pool.submit(
                _bench_backend, name, str(folder), list(sizes), repeats, warmup, threads
            ).result()
        out[name] = times
        if px:
            input_px[name] = px
    ctx = {
        "threads": threads,
        "cpu_count": os.cpu_count(),
        "load_avg_1m_before": round(load_before, 2),
        "load_avg_1m_after": round(os.getloadavg()[0], 2),
        "model": str(folder),
        "network_input_px": input_px,
    }
    return {"segmentation": out, "segmentation_context": ctx}
