"""A camera video made of simulator renders, for trying `safeland live --camera VIDEO.mp4`.

    .venv/bin/python -m tools.live_video OUT.mp4 [--seconds 120] [--fps 10] [--size 640x480]
        [--seed 0] [--scene rural]

The nadir camera flies a slow lawnmower sweep at 16 m over the world `safeland sim-vehicle
--seed N` flies in (people not drawn: the video knows nothing of the vehicle's pose). The video
is a camera stream only: `live` pairs its frames with the MAVLink pose of their arrival.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from safeland.core.camera import PinholeCamera
from safeland.core.config import CameraConfig
from safeland.core.geometry import T_body_cam_nadir, make_T
from safeland.sim.render import render
from safeland.sim.world import SCENES, World


def main(argv: list[str] | None = None) -> int:
    """Write the video; exit 2 on bad options."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--size", default="640x480", metavar="WxH")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", choices=SCENES, default="rural")
    args = ap.parse_args(argv)
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"live_video: --size {args.size!r}: expected WxH, e.g. 640x480", file=sys.stderr)
        return 2
    if not (args.seconds > 0 and args.fps > 0 and w > 0 and h > 0):
        print("live_video: --seconds, --fps and --size must be positive", file=sys.stderr)
        return 2
    world = World.generate(args.seed, args.scene)
    cam = PinholeCamera.from_hfov(w, h, CameraConfig().hfov_deg)
    T_body_cam = T_body_cam_nadir(0.0)
    out = cv2.VideoWriter(str(args.out), cv2.VideoWriter.fourcc(*"mp4v"), args.fps, (w, h))
    if not out.isOpened():
        print(f"live_video: {args.out}: OpenCV cannot write an mp4 here", file=sys.stderr)
        return 2
    rng = np.random.default_rng(args.seed)
    n = int(round(args.seconds * args.fps))
    speed_m_s, leg_m = 2.0, 40.0
    for i in range(n):
        s = speed_m_s * i / args.fps  # distance along a lawnmower path of 40 m legs, 8 m apart
        leg, along = divmod(s, leg_m + 8.0)
        x = along if along <= leg_m else leg_m
        y = 8.0 * leg + max(0.0, along - leg_m)
        if int(leg) % 2:
            x = leg_m - x
        T_world_body = make_T(np.eye(3), [x - leg_m / 2, y - 20.0, 16.0])
        _, bgr = render(world, cam, T_world_body @ T_body_cam, None, rng=rng)
        out.write(np.ascontiguousarray(bgr))
    out.release()
    print(f"{args.out}: {n} frames, {w}x{h}, {args.fps:g} fps, {args.scene} seed {args.seed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
