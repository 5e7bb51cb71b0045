"""The simulator's plug-ins into the layers below it (registered on `import safeland.sim`)."""

from __future__ import annotations

from safeland.core.config import SegmentationConfig, SimConfig
from safeland.core.segmenter import Segmenter

__all__ = ["register"]


def _noisy(
    cfg: SegmentationConfig, *, seed: int = 0, sim: SimConfig | None = None, downsample: int = 4
) -> Segmenter:
    from safeland.sim.segmenters import NoisySegmenter

    return NoisySegmenter(sim, seed=seed, downsample=downsample)


def register() -> None:
    """Register the `noisy` segmenter and the `sim:` camera scheme (idempotent)."""
    from safeland.camera.source import register_scheme
    from safeland.segmentation.factory import register_backend
    from safeland.sim.camera import open_sim_camera

    register_backend("noisy", _noisy)
    register_scheme("sim:", open_sim_camera)
