"""Live camera sources: an OpenCV file source (a video the test writes) and `sim:` options."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from safeland.camera.source import open_camera
from safeland.core.errors import InvalidInputError
from safeland.sim.camera import SimCameraSpec


def _video(path: Path, n: int = 8, size: tuple[int, int] = (160, 120)) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, size)
    assert w.isOpened()
    for i in range(n):
        img = np.full((size[1], size[0], 3), 20 * i, np.uint8)
        w.write(img)
    w.release()
    return path


def test_file_source_delivers_frames_with_intrinsics(tmp_path: Path) -> None:
    path = _video(tmp_path / "clip.avi")
    with open_camera(str(path)) as cam:
        seen = []
        seq = 0
        for _ in range(8):
            f = cam.wait_frame(seq, 2.0)
            if f is None:
                break
            seq = f.seq
            seen.append(f)
    assert len(seen) >= 4
    f = seen[0]
    assert f.image.shape == (120, 160, 3) and f.camera.width_px == 160
    assert f.T_world_body is None and f.truth_classes is None  # a real camera knows no pose
    assert [g.seq for g in seen] == sorted(g.seq for g in seen)
    assert not cam.has_truth


def test_bad_uris_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="no such file"):
        open_camera(str(tmp_path / "missing.mp4"))
    with pytest.raises(InvalidInputError, match="empty"):
        open_camera("  ")
    with pytest.raises(InvalidInputError, match="needs a link"):
        open_camera("sim:")
    (tmp_path / "junk.mp4").write_bytes(b"not a video")
    with pytest.raises(InvalidInputError, match="cannot open"):
        open_camera(str(tmp_path / "junk.mp4"))


def test_sim_options() -> None:
    spec = SimCameraSpec.parse("sim:seed=3,scene=urban,fps=5,width=320,height=240,hfov=70")
    assert (spec.seed, spec.scene, spec.fps, spec.width_px, spec.height_px, spec.hfov_deg) == (
        3,
        "urban",
        5.0,
        320,
        240,
        70.0,
    )
    assert SimCameraSpec.parse("sim:").seed is None
    with pytest.raises(InvalidInputError, match="unknown sim: option"):
        SimCameraSpec.parse("sim:colour=red")
    with pytest.raises(InvalidInputError, match="bad value"):
        SimCameraSpec.parse("sim:fps=fast")
    with pytest.raises(InvalidInputError, match="fps"):
        SimCameraSpec.parse("sim:fps=0")
