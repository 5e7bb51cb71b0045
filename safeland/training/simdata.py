"""Training images from the simulator: RGB renders with their truth ids (needs `safeland.sim`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from safeland.core.camera import PinholeCamera
from safeland.core.classes import Cls
from safeland.core.geometry import T_body_cam_nadir, make_T, rot_from_euler
from safeland.segmentation.data import LabelledImage
from safeland.sim.render import render
from safeland.sim.world import World

__all__ = ["person_fraction", "render_training_images", "write_render_folder"]

SCENES = ("industrial", "urban", "rural")


def render_training_images(
    n: int,
    *,
    seed: int = 0,
    worlds_per_scene: int = 2,
    width_px: int = 640,
    height_px: int = 480,
    progress: Callable[[int], None] | None = None,
) -> list[LabelledImage]:
    """`n` renders from random poses over a few procedural worlds of each scene family.

    Altitude 6-50 m (log-uniform, so low passes with large people are common), any heading,
    roll / pitch up to 8 degrees, horizontal field of view 55-80 degrees, 0-12 people in view.
    The rendered truth is the label (unified ids, "safeland" dataset).
    """
    rng = np.random.default_rng(seed)
    worlds = [
        World.generate(seed * 100 + k, scene, size_m=200.0)
        for scene in SCENES
        for k in range(worlds_per_scene)
    ]
    items: list[LabelledImage] = []
    for i in range(n):
        world = worlds[i % len(worlds)]
        half = world.size_m / 2 - 30.0
        alt = float(np.exp(rng.uniform(math.log(6.0), math.log(50.0))))
        x, y = rng.uniform(-half, half, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        roll, pitch = np.deg2rad(rng.uniform(-8, 8, 2))
        cam = PinholeCamera.from_hfov(width_px, height_px, float(rng.uniform(55, 80)))
        T_world_body = make_T(rot_from_euler(float(roll), float(pitch), float(yaw)), [x, y, alt])
        T_world_cam = T_world_body @ T_body_cam_nadir()
        half_fp = alt * math.tan(math.radians(40))
        k = int(rng.integers(0, 13))
        people = np.stack(
            [rng.uniform(x - half_fp, x + half_fp, k), rng.uniform(y - half_fp, y + half_fp, k)],
            axis=1,
        )
        ids, bgr = render(world, cam, T_world_cam, people, rng=rng)
        items.append(LabelledImage(f"sim_{world.scene}/{i:05d}", bgr, ids))
        if progress is not None:
            progress(1)
    return items


def person_fraction(items: list[LabelledImage]) -> float:
    """Share of person pixels over the renders (a sanity figure for the data mix)."""
    tot = sum(it.labels.size for it in items)
    return float(sum(int((it.labels == Cls.PERSON).sum()) for it in items) / max(tot, 1))


def write_render_folder(out: str | Path, n: int, *, seed: int) -> Path:
    """Write `n` renders as an aerial folder `OUT/safeland_sim_seed<S>/{images,labels}/*.png`
    (unified ids), which `safeland eval-segmenter` scores like the real sequences."""
    import cv2

    root = Path(out) / f"safeland_sim_seed{seed}"
    (root / "images").mkdir(parents=True, exist_ok=True)
    (root / "labels").mkdir(parents=True, exist_ok=True)
    for k, item in enumerate(render_training_images(n, seed=seed)):
        cv2.imwrite(str(root / "images" / f"{k:03d}.png"), item.image)
        cv2.imwrite(str(root / "labels" / f"{k:03d}.png"), item.labels)
    return root


if __name__ == "__main__":  # python -m safeland.training.simdata OUT N SEED
    import sys

    print(write_render_folder(sys.argv[1], int(sys.argv[2]), seed=int(sys.argv[3])))
