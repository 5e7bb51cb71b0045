"""`safeland train-segmenter` and `safeland eval-segmenter` (heavy imports inside the handlers)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the `train-segmenter` and `eval-segmenter` commands."""
    t = sub.add_parser(
        "train-segmenter",
        help="train the segmenter, a SegFormer or a CNN (resumes from OUT/checkpoint.pt)",
    )
    t.add_argument(
        "--minutes", type=float, default=15.0, help="training wall time budget, in total"
    )
    t.add_argument("--out", default="artifacts/segmenter", help="checkpoint and model folder")
    t.add_argument("--data", default="../shared/data/aerial", help="labelled aerial folder")
    t.add_argument(
        "--holdout",
        default="aeroscapes_seq7,graz_seq6",
        help="comma-separated sequences kept out of training (scored during training)",
    )
    t.add_argument("--sim-images", type=int, default=0, help="simulator renders to add (0 = none)")
    t.add_argument(
        "--sim-fraction", type=float, default=0.5, help="share of each batch from renders"
    )
    t.add_argument("--batch", type=int, default=8)
    t.add_argument("--crop", type=int, default=320, help="training crop side, pixels")
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument(
        "--person-boost", type=float, default=1.5, help="extra weight on the person class"
    )
    t.add_argument(
        "--person-crop-p", type=float, default=0.3, help="share of crops centred on a person"
    )
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2)
    from safeland.segmentation.model import arch_names

    t.add_argument(
        "--arch",
        default="safeland-tiny",
        choices=arch_names(),
        help="safeland-tiny (the shipped SegFormer) or cnn-tiny (a MobileNetV2-style CNN); "
        "the others are for tests and speed comparisons",
    )
    t.add_argument(
        "--rotate", action="store_true", help="random 90-degree rotations and vertical flips"
    )
    t.add_argument(
        "--color-aug", action="store_true", help="hue / saturation jitter and occasional blur"
    )
    t.add_argument(
        "--balance-sources",
        action="store_true",
        help="draw each real crop from a dataset chosen uniformly, then one of its images",
    )
    t.add_argument(
        "--until",
        metavar="HH:MM",
        help="stop at this UTC wall-clock time (next occurrence); the learning rate then decays "
        "over wall time from this run's start to it",
    )
    t.add_argument("--phase", default="", help="a label for this run's history entries")
    t.add_argument(
        "--device", default="cpu", help="cpu, cuda, cuda:N or auto (cuda when there is one)"
    )
    t.add_argument(
        "--amp", action="store_true", help="mixed precision on CUDA (bfloat16 where supported)"
    )
    t.add_argument(
        "--max-steps", type=int, default=0, help="stop after this many steps in all (0 = no cap)"
    )
    t.add_argument(
        "--eval-every",
        type=float,
        default=3.0,
        metavar="MIN",
        help="score the held-out sequences every MIN minutes of training",
    )
    t.add_argument(
        "--init",
        metavar="FOLDER",
        default="",
        help="start from this model folder's weights (same --arch) instead of random ones; "
        "ignored when OUT/checkpoint.pt is resumed",
    )
    t.set_defaults(func=run_train)

    e = sub.add_parser("eval-segmenter", help="score a segmenter on labelled aerial images")
    e.add_argument(
        "dirs",
        nargs="+",
        metavar="DIR",
        help="aerial folder (*/images/*.jpg, */labels/*.png) or a sequence folder; several allowed",
    )
    e.add_argument(
        "--model",
        metavar="PATH",
        help="an .onnx file or a model folder (default: the shipped model)",
    )
    e.add_argument(
        "--backend",
        choices=["auto", "onnx", "segformer"],
        default="auto",
        help="auto: onnx for an .onnx file or a folder with model.onnx, else segformer",
    )
    e.add_argument(
        "--label-map",
        metavar="TOML",
        help="model class -> SafeLand class or ignore, for a model trained on another label set "
        "(default: label_map.toml in the model folder)",
    )
    e.add_argument(
        "--config",
        metavar="FILE",
        help="TOML over the defaults: spots.r_safe_m, spots.safe_classes, map.cell_m, "
        "camera.hfov_deg for the spot figures; segmentation.* for the model when --model is "
        "not given",
    )
    e.add_argument(
        "--altitude-m",
        type=float,
        default=30.0,
        help="assumed height of the (nadir) frames for the spot figures, through camera.hfov_deg",
    )
    e.add_argument(
        "--m-per-px",
        type=float,
        default=0.0,
        help="fixed ground sampling distance for the spot figures instead of altitude and hfov",
    )
    e.add_argument("--threads", type=int, default=2)
    e.add_argument("--json", metavar="OUT", help="write the scores as JSON")
    e.set_defaults(func=run_eval)


def run_train(args: argparse.Namespace) -> int:
    """Train, print where the model went."""
    from safeland.core.errors import SegmentationError
    from safeland.training.train import TrainConfig, train

    if args.minutes <= 0:
        raise SegmentationError("--minutes must be positive")
    if args.max_steps < 0 or not args.eval_every > 0:
        raise SegmentationError("--max-steps must be >= 0 and --eval-every positive")
    cfg = TrainConfig(
        data=args.data,
        out=args.out,
        minutes=args.minutes,
        holdout=tuple(s.strip() for s in args.holdout.split(",") if s.strip()),
        arch=args.arch,
        sim_images=args.sim_images,
        sim_fraction=args.sim_fraction,
        batch=args.batch,
        crop_px=args.crop,
        lr=args.lr,
        person_boost=args.person_boost,
        person_crop_p=args.person_crop_p,
        seed=args.seed,
        threads=args.threads,
        rotate=args.rotate,
        color_aug=args.color_aug,
        balance_sources=args.balance_sources,
        deadline_unix=_deadline(args.until) if args.until else 0.0,
        extra={"phase": args.phase} if args.phase else {},
        device=args.device,
        amp=args.amp,
        max_steps=args.max_steps,
        eval_every_min=args.eval_every,
        init=args.init,
    )
    rec = train(cfg, log=lambda s: print(s, file=sys.stderr))
    h = rec.get("holdout") or {}
    if h:
        print(
            f"held-out mIoU {h['miou']:.2f}, person IoU {h['person_iou']}, "
            f"person recall {h['person_recall']}"
        )
    print(f"model: {rec['model']}")
    return 0


def _deadline(hhmm: str) -> float:
    """Unix time of the next HH:MM (UTC)."""
    import datetime as dt

    from safeland.core.errors import SegmentationError

    try:
        h, m = (int(v) for v in hhmm.split(":"))
        now = dt.datetime.now(dt.UTC)
        t = now.replace(hour=h, minute=m, second=0, microsecond=0)
    except ValueError as err:
        raise SegmentationError(f"--until {hhmm!r}: expected HH:MM (UTC)") from err
    if t <= now:
        t += dt.timedelta(days=1)
    return t.timestamp()


def _pick_model(
    path: str | None,
    backend: str,
    threads: int,
    label_map: str | None = None,
    seg_cfg: Any = None,
) -> Any:
    from safeland.core.config import SegmentationConfig
    from safeland.core.errors import SegmentationError
    from safeland.segmentation import make_segmenter
    from safeland.segmentation.model import ONNX_FILE

    lm = label_map or ""
    if path is None and seg_cfg is not None and seg_cfg.model_path:
        path, lm = seg_cfg.model_path, lm or seg_cfg.label_map
    if path is None:
        if backend == "segformer":
            from safeland.segmentation.backends import shipped_model_dir

            cfg = SegmentationConfig(
                backend="segformer",
                model_path=str(shipped_model_dir()),
                threads=threads,
                label_map=lm,
            )
        else:
            cfg = SegmentationConfig(backend="model", threads=threads, label_map=lm)
        return make_segmenter(cfg)
    p = Path(path)
    if not p.exists():
        raise SegmentationError(f"{p}: no such model file or folder")
    if backend == "auto":
        backend = "onnx" if p.suffix == ".onnx" or (p / ONNX_FILE).is_file() else "segformer"
    return make_segmenter(
        SegmentationConfig(backend=backend, model_path=str(p), threads=threads, label_map=lm)
    )


def _spot_settings(args: argparse.Namespace, cfg: Any) -> Any:
    from safeland.core.classes import class_id
    from safeland.core.errors import SegmentationError
    from safeland.segmentation.evaluate import SpotSettings

    try:
        return SpotSettings(
            altitude_m=args.altitude_m,
            hfov_deg=cfg.camera.hfov_deg,
            cell_m=cfg.map.cell_m,
            r_safe_m=cfg.spots.r_safe_m,
            safe_classes=tuple(class_id(n) for n in cfg.spots.safe_classes),
            m_per_px=args.m_per_px,
        )
    except ValueError as err:
        raise SegmentationError(f"eval-segmenter: {err}") from err


def run_eval(args: argparse.Namespace) -> int:
    """Score, print the table, optionally write JSON."""
    from itertools import chain

    from tqdm import tqdm

    from safeland.core.config import load_config
    from safeland.segmentation.data import find_pairs, find_sequences, iter_folder
    from safeland.segmentation.evaluate import evaluate_images

    cfg = load_config(args.config)
    spots = _spot_settings(args, cfg)
    n = sum(len(find_pairs(s)) for d in args.dirs for s in find_sequences(d))
    seg = _pick_model(
        args.model,
        args.backend,
        args.threads,
        label_map=args.label_map,
        seg_cfg=cfg.segmentation if args.config else None,
    )
    lm = getattr(seg, "label_map", None)
    if lm is not None:
        print(f"label map {lm.path}: {lm.describe()}")
    images = chain.from_iterable(iter_folder(d) for d in args.dirs)
    # the bar clears itself (leave=False), so an error on a bad file stays the only line
    with tqdm(
        total=n, desc="evaluating", unit="img", file=sys.stderr, leave=False, disable=None
    ) as bar:
        res = evaluate_images(seg.probs, images, progress=bar, spots=spots)
    res["model"] = str(getattr(seg, "path", ""))
    res["backend"] = seg.name
    res["label_map"] = str(lm.path) if lm is not None else None
    print(
        f"{res['images']} images, backend {seg.name}: mIoU {res['miou']:.2f}, "
        f"pixel accuracy {res['pixel_accuracy']:.2f}, person IoU {res['person_iou']}, "
        f"person recall {res['person_recall']}, precision {res['person_precision']}"
    )
    pi = res["person_instances"]
    print(
        f"  people found (any pixel of a labelled person predicted person): "
        f"{pi['found']}/{pi['people']} ({pi['recall']} %)"
    )
    print(
        f"  safe ground ({', '.join(spots.to_json()['safe_classes'])} as one class): "
        f"IoU {res['safe_ground_iou']}, recall {res['safe_ground_recall']}, "
        f"precision {res['safe_ground_precision']}"
    )
    print(
        f"  spots (r_safe {spots.r_safe_m:g} m, frames as seen from {spots.altitude_m:g} m"
        + (f", {spots.m_per_px:g} m/px" if spots.m_per_px else "")
        + f"): found in {res['spot_found']} of the {res['spot_frames']} frames whose labels "
        f"have one ({res['spot_recall']} %); selected spot clear in the labels in "
        f"{res['spot_selected_safe']} of {res['spot_selected']} ({res['spot_precision']} %)"
    )
    print(f"  {'class':<12} {'IoU %':>7} {'recall %':>9}")
    for name, iou in res["per_class"].items():
        print(f"  {name:<12} {iou:7.2f} {res['per_class_recall'][name]:9.2f}")
    for sname, s in res.get("sequences", {}).items():
        print(
            f"  {sname}: mIoU {s['miou']:.2f}, person IoU {s['person_iou']}, "
            f"safe-ground IoU {s['safe_ground_iou']}, spot recall {s['spot_recall']}, "
            f"{s['images']} images"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0
