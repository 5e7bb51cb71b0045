"""`safeland train-segmenter`: train the shipped SegFormer on CPU (or GPU) within a time budget.

Real labelled aerial images (minus the held-out sequences) plus, when available, the simulator's
RGB renders. Class-weighted cross-entropy with the person class boosted and person-centred crops,
because a person a few pixels wide is the class that matters most and the easiest to lose.
Checkpoints every minute to ``OUT/checkpoint.pt``; rerunning with the same ``--out`` resumes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.errors import SegmentationError
from safeland.segmentation.data import LabelledImage, find_sequences, iter_folder
from safeland.segmentation.evaluate import evaluate_images
from safeland.segmentation.labels import IGNORE, dataset_of
from safeland.segmentation.preprocess import Preprocessing
from safeland.training.simdata import render_training_images

__all__ = ["TrainConfig", "class_weights", "train"]

DEFAULT_DATA = "../shared/data/aerial"
DEFAULT_HOLDOUT = ("aeroscapes_seq7", "graz_seq6")


@dataclass(frozen=True, slots=True)
class TrainConfig:
    """Training settings (minutes of wall time, pixels, learning rate)."""

    data: str = DEFAULT_DATA
    out: str = "artifacts/segmenter"
    minutes: float = 15.0
    holdout: tuple[str, ...] = DEFAULT_HOLDOUT
    arch: str = "safeland-tiny"
    #: simulator renders to generate (0 = real images only; renders need safeland.sim)
    sim_images: int = 0
    #: fraction of each batch drawn from the renders when there are any
    sim_fraction: float = 0.5
    batch: int = 8
    crop_px: int = 320
    lr: float = 2e-3
    weight_decay: float = 0.01
    #: extra factor on the person class weight
    person_boost: float = 1.5
    #: probability that a crop is centred on a person pixel (when the image has one)
    person_crop_p: float = 0.3
    seed: int = 0
    threads: int = 2
    eval_every_min: float = 3.0
    #: random 90-degree rotations and vertical flips too (nadir views have no "up")
    rotate: bool = False
    #: hue / saturation jitter and an occasional blur on top of brightness / contrast
    color_aug: bool = False
    #: stop at this wall-clock time (Unix seconds; 0 = no deadline). With a deadline the learning
    #: rate follows wall time: warm-up then poly decay from this run's start to the deadline.
    deadline_unix: float = 0.0
    checkpoint_every_s: float = 60.0
    #: "cpu", "cuda" (or "cuda:N"), or "auto" (cuda when present)
    device: str = "cpu"
    #: mixed precision on CUDA (bfloat16 where supported, else float16 with loss scaling)
    amp: bool = False
    #: stop after this many steps in all (0 = no cap; for smoke tests)
    max_steps: int = 0
    #: a model folder (save_pretrained) of the same architecture to start from instead of a
    #: random initialisation; ignored when a checkpoint is resumed
    init: str = ""
    #: draw each real crop from a dataset chosen uniformly (Aeroscapes, TU Graz, ...), then an
    #: image of it, instead of an image chosen uniformly: 339 extra TU Graz frames would otherwise
    #: make three crops in four TU Graz ones and starve the other source
    balance_sources: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


def class_weights(
    labels: Sequence[npt.NDArray[np.uint8]], *, person_boost: float
) -> npt.NDArray[np.float32]:
    """Median-frequency weights, square-rooted and clipped to [0.2, 10]; absent classes get 0."""
    counts = np.zeros(NUM_CLASSES, dtype=np.float64)
    for lab in labels:
        counts += np.bincount(lab.ravel(), minlength=256)[:NUM_CLASSES]
    freq = counts / max(counts.sum(), 1.0)
    present = counts > 0
    w = np.zeros(NUM_CLASSES, dtype=np.float64)
    med = np.median(freq[present]) if present.any() else 1.0
    w[present] = np.clip(np.sqrt(med / freq[present]), 0.2, 10.0)
    w[Cls.PERSON] *= person_boost
    return w.astype(np.float32)


class _Sampler:
    """Random augmented crops (scale, flip, colour) from a list of images."""

    def __init__(
        self,
        items: Sequence[LabelledImage],
        crop_px: int,
        person_p: float,
        rng: np.random.Generator,
        *,
        rotate: bool = False,
        color_aug: bool = False,
        balance_sources: bool = False,
    ) -> None:
        self.items = list(items)
        self.crop = crop_px
        self.person_p = person_p
        self.rng = rng
        self.rotate = rotate
        self.color_aug = color_aug
        self.person_px = [np.argwhere(it.labels == Cls.PERSON) for it in self.items]
        #: the item indices of each dataset, when sources are balanced
        self.groups: list[npt.NDArray[np.int64]] = []
        if balance_sources:
            by_src: dict[str, list[int]] = {}
            for k, it in enumerate(self.items):
                by_src.setdefault(dataset_of(it.name.split("/")[0]), []).append(k)
            self.groups = [np.asarray(v, np.int64) for _, v in sorted(by_src.items())]

    def pick(self) -> int:
        """The index of the next image: uniform, or uniform within a uniformly chosen dataset."""
        rng = self.rng
        if self.groups:
            g = self.groups[int(rng.integers(len(self.groups)))]
            return int(g[int(rng.integers(len(g)))])
        return int(rng.integers(len(self.items)))

    def sample(self) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]:
        rng = self.rng
        i = self.pick()
        item = self.items[i]
        s = float(np.exp(rng.uniform(np.log(0.7), np.log(1.4))))
        img, lab = item.image, item.labels
        H, W = lab.shape
        h, w = max(self.crop, int(H * s)), max(self.crop, int(W * s))
        img = np.asarray(cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR), np.uint8)
        lab = np.asarray(cv2.resize(lab, (w, h), interpolation=cv2.INTER_NEAREST), np.uint8)
        c = self.crop
        pp = self.person_px[i]
        if len(pp) and rng.random() < self.person_p:
            y, x = pp[int(rng.integers(len(pp)))]
            cy, cx = int(y * h / H), int(x * w / W)
            y0 = int(np.clip(cy - rng.integers(c // 4, 3 * c // 4), 0, h - c))
            x0 = int(np.clip(cx - rng.integers(c // 4, 3 * c // 4), 0, w - c))
        else:
            y0 = int(rng.integers(h - c + 1))
            x0 = int(rng.integers(w - c + 1))
        img = img[y0 : y0 + c, x0 : x0 + c]
        lab = lab[y0 : y0 + c, x0 : x0 + c]
        if rng.random() < 0.5:
            img, lab = img[:, ::-1], lab[:, ::-1]
        if self.rotate:
            k = int(rng.integers(4))
            img, lab = np.rot90(img, k), np.rot90(lab, k)
        if self.color_aug:
            img = _color_jitter(np.ascontiguousarray(img), rng)
        # brightness / contrast jitter
        a = rng.uniform(0.75, 1.25)
        b = rng.uniform(-20, 20)
        img = np.clip(img.astype(np.float32) * a + b, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(img), np.ascontiguousarray(lab)


def _color_jitter(img: npt.NDArray[np.uint8], rng: np.random.Generator) -> npt.NDArray[np.uint8]:
    """Hue shift (+-8 of OpenCV's 180), saturation x0.6-1.4, and a Gaussian blur 30% of the time."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.int16)
    hsv[..., 0] = (hsv[..., 0] + int(rng.integers(-8, 9))) % 180
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(0.6, 1.4), 0, 255)
    out = np.asarray(cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR), np.uint8)
    if rng.random() < 0.3:
        sigma = float(rng.uniform(0.5, 1.5))
        out = np.asarray(cv2.GaussianBlur(out, (0, 0), sigma), np.uint8)
    return out


def load_real(
    data: str | Path, holdout: Sequence[str]
) -> tuple[list[LabelledImage], list[LabelledImage]]:
    """(training images, held-out images) from an aerial folder.

    The split is by sequence folder: every image of a held-out sequence is held out, none of the
    others is.

    Raises:
        SegmentationError: a held-out name that is no sequence of `data` (a typo would otherwise
            hold nothing out and score the model on its own training images), or no image left.
    """
    names = {s.name for s in find_sequences(data)}
    unknown = [h for h in holdout if h not in names]
    if unknown:
        raise SegmentationError(
            f"--holdout {','.join(unknown)}: no such sequence in {data} "
            f"(it has {', '.join(sorted(names))})"
        )
    train_items: list[LabelledImage] = []
    held: list[LabelledImage] = []
    for item in iter_folder(data):
        (held if item.name.split("/")[0] in holdout else train_items).append(item)
    if not train_items:
        raise SegmentationError(
            f"{data}: no training images left after holding out {', '.join(holdout)}"
        )
    return train_items, held


def unheld_sources(real: Sequence[LabelledImage], held: Sequence[LabelledImage]) -> list[str]:
    """The datasets (folder-name prefixes) with training images but no held-out sequence."""

    def src(item: LabelledImage) -> str:
        return dataset_of(item.name.split("/")[0])

    return sorted({src(it) for it in real} - {src(it) for it in held})


def sim_renders(
    n: int,
    *,
    seed: int,
    cache: Path | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[LabelledImage]:
    """`n` simulator renders (RGB + truth ids) from random near-nadir poses (needs safeland.sim).

    With `cache`, renders are read from / written to that .npz file (same n and seed only).
    """
    if n <= 0:
        return []
    if cache is not None and cache.is_file():
        with np.load(cache) as z:
            if int(z["seed"]) == seed and len(z["labels"]) == n:
                images, labels = z["images"], z["labels"]  # each z[...] reads the whole array
                return [LabelledImage(f"sim/{i:05d}", images[i], labels[i]) for i in range(n)]

    items = render_training_images(n, seed=seed, progress=progress)
    if cache is not None:
        tmp = cache.with_name(cache.stem + ".tmp.npz")
        np.savez(
            tmp,
            seed=seed,
            images=np.stack([it.image for it in items]),
            labels=np.stack([it.labels for it in items]),
        )
        tmp.replace(cache)
    return items


def _lr_wall(cfg: TrainConfig, now_unix: float, start_unix: float) -> float:
    """Learning rate on a wall-clock schedule from `start_unix` to the deadline."""
    total = max(cfg.deadline_unix - start_unix, 1.0)
    t = now_unix - start_unix
    warm = min(60.0, 0.05 * total)
    if t < warm:
        return cfg.lr * (0.1 + 0.9 * t / warm)
    frac = min(1.0, (t - warm) / max(total - warm, 1.0))
    return cfg.lr * max(0.02, (1.0 - frac) ** 0.9)


def _lr_at(cfg: TrainConfig, elapsed_s: float) -> float:
    total = cfg.minutes * 60.0
    warm = min(30.0, 0.05 * total)
    if elapsed_s < warm:
        return cfg.lr * (0.1 + 0.9 * elapsed_s / warm)
    frac = min(1.0, (elapsed_s - warm) / max(total - warm, 1.0))
    return cfg.lr * max(0.02, (1.0 - frac) ** 0.9)


def _device(name: str) -> Any:
    import torch

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(name)
    except RuntimeError as err:
        raise SegmentationError(f"--device {name!r}: {err}") from err
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise SegmentationError(f"--device {name}: this torch sees no CUDA device")
    if dev.type not in ("cpu", "cuda"):
        raise SegmentationError(f"--device {name}: expected cpu, cuda, cuda:N or auto")
    return dev


def _amp_dtype(device: Any) -> Any:
    """bfloat16 on a GPU that has it (no loss scaling needed), else float16; None on the CPU."""
    import torch

    if device.type != "cuda":
        return None
    return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16


def _autocast(device: Any, dtype: Any) -> Any:
    import contextlib

    import torch

    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)


def _read_checkpoint(path: Path, arch: str) -> dict[str, Any]:
    """The checkpoint to resume, checked to be of `arch`."""
    import torch

    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(ck, dict) or "model" not in ck:
            raise ValueError("not a training checkpoint")
    except Exception as err:  # a torn or foreign file
        raise SegmentationError(f"{path}: cannot resume ({err}); delete it to start over") from err
    if ck.get("arch") != arch:
        raise SegmentationError(
            f"{path}: cannot resume: the checkpoint is {ck.get('arch')}, not --arch {arch}"
        )
    return ck


def _load_init(model: Any, folder: str, arch: str) -> None:
    """Copy the weights of a model folder of the same architecture (`arch`) into `model`."""
    from safeland.segmentation.cnn import CNN_CONFIG_FILE
    from safeland.segmentation.model import is_cnn, quiet_hf

    init_file = CNN_CONFIG_FILE if is_cnn(model) else "config.json"
    if not (Path(folder) / init_file).is_file():
        raise SegmentationError(f"--init {folder}: not a {arch} model folder (no {init_file})")
    if is_cnn(model):
        from safeland.segmentation.cnn import load_cnn_folder

        try:
            src = load_cnn_folder(folder)
        except SegmentationError as err:
            raise SegmentationError(f"--init {folder}: {err}") from err
        if src.safeland_arch != model.safeland_arch or src.num_labels != model.num_labels:
            raise SegmentationError(
                f"--init {folder}: holds {src.safeland_arch} ({src.num_labels} classes), "
                f"not {model.safeland_arch} ({model.num_labels})"
            )
        model.load_state_dict(src.state_dict(), strict=True)
        return
    from transformers import SegformerForSemanticSegmentation

    try:
        with quiet_hf():  # from_pretrained also renames keys saved by other transformers versions
            src = SegformerForSemanticSegmentation.from_pretrained(folder)
        # fp16 files load into the fp32 parameters (copy_ converts)
        model.load_state_dict(src.state_dict(), strict=True)
    except (RuntimeError, OSError, ValueError) as err:
        first = str(err).strip().splitlines()[0]
        raise SegmentationError(
            f"--init {folder}: not this architecture's weights ({first})"
        ) from err


def _history_entry(
    r: dict[str, Any], *, elapsed_s: float, step: int, loss: float, phase: str
) -> dict[str, Any]:
    """One held-out score of a training history: when, mIoU, person, the landable classes."""
    pc = r.get("per_class", {})
    return {
        "minutes": round(elapsed_s / 60, 2),
        "step": step,
        "utc": time.strftime("%H:%M:%S", time.gmtime()),
        "phase": phase,
        "miou": r["miou"],
        "person_iou": r["person_iou"],
        "person_recall": r["person_recall"],
        "grass_iou": pc.get("grass"),
        "gravel_iou": pc.get("gravel"),
        "safe_ground_iou": r.get("safe_ground_iou"),
        "people_found_pct": r.get("person_instances", {}).get("recall"),
        "sequences": {k: v["miou"] for k, v in r["sequences"].items()},
        "loss": round(loss, 4),
    }


def train(cfg: TrainConfig, *, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train (or resume) and write ``OUT/model`` (a model folder); returns the training record."""
    import torch
    from tqdm import tqdm

    from safeland.segmentation.model import build_model, is_cnn, save_model_folder

    torch.set_num_threads(cfg.threads)
    cv2.setNumThreads(cfg.threads)  # the crop sampler's resizes: the same thread budget
    device = _device(cfg.device)
    amp_dtype = _amp_dtype(device) if cfg.amp else None
    if cfg.amp and amp_dtype is None:
        log("--amp: mixed precision is for CUDA only; training in float32 on the CPU")
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
    model = build_model(cfg.arch)  # an unknown --arch fails before the data loads
    channels_last = is_cnn(cfg.arch)  # depthwise convs train ~30 % faster so on the CPU
    out = Path(cfg.out)
    ckpt_path = out / "checkpoint.pt"
    # a checkpoint or --init folder of another architecture fails before the data loads
    ck = _read_checkpoint(ckpt_path, cfg.arch) if ckpt_path.is_file() else None
    if ck is None and cfg.init:
        _load_init(model, cfg.init, cfg.arch)
    out.mkdir(parents=True, exist_ok=True)
    prep = Preprocessing()
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)

    real, held = load_real(cfg.data, cfg.holdout)
    log(f"real: {len(real)} training images, {len(held)} held out ({', '.join(cfg.holdout)})")
    for src in unheld_sources(real, held):
        log(f"note: no {src} sequence held out: the held-out figures say nothing about {src}")
    sim: list[LabelledImage] = []
    if cfg.sim_images > 0:
        bar = tqdm(total=cfg.sim_images, desc="rendering", unit="img", leave=False)
        sim = sim_renders(
            cfg.sim_images, seed=cfg.seed + 1000, cache=out / "sim_renders.npz", progress=bar.update
        )
        bar.close()
        log(f"sim: {len(sim)} rendered training images")
    weights = class_weights([it.labels for it in real + sim], person_boost=cfg.person_boost)
    aug = {"rotate": cfg.rotate, "color_aug": cfg.color_aug}
    real_s = _Sampler(
        real, cfg.crop_px, cfg.person_crop_p, rng, balance_sources=cfg.balance_sources, **aug
    )
    sim_s = _Sampler(sim, cfg.crop_px, cfg.person_crop_p, rng, **aug) if sim else None

    model = model.to(device)
    if channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype is torch.float16)
    log(
        f"device {device}"
        + (f", mixed precision {str(amp_dtype).removeprefix('torch.')}" if amp_dtype else "")
        + f", {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters"
    )
    step, elapsed_s = 0, 0.0
    history: list[dict[str, Any]] = []
    if ck is not None:
        try:
            model.load_state_dict(ck["model"])
            opt.load_state_dict(ck["opt"])
        except Exception as err:  # a torn or foreign file
            raise SegmentationError(
                f"{ckpt_path}: cannot resume ({err}); delete it to start over"
            ) from err
        step, elapsed_s, history = ck["step"], ck["elapsed_s"], ck.get("history", [])
        rng.bit_generator.state = ck["rng"]
        log(f"resumed from {ckpt_path} at step {step}, {elapsed_s / 60:.1f} min")
    elif cfg.init:
        log(f"initialised from {cfg.init}")

    phase = str(cfg.extra.get("phase", ""))
    wt = torch.from_numpy(weights).to(device)
    budget_s = cfg.minutes * 60.0

    def holdout_eval() -> dict[str, Any]:
        model.eval()

        def probs_of(img: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
            with torch.no_grad(), _autocast(device, amp_dtype):
                x = torch.from_numpy(prep.prepare(img)).to(device)
                logits = model(pixel_values=x).logits.float()
                return torch.softmax(logits, 1)[0].cpu().numpy()

        r = evaluate_images(probs_of, held)
        model.train()
        return r

    def save_ckpt() -> None:
        tmp = ckpt_path.with_suffix(".tmp")
        torch.save(
            {
                "model": model.state_dict(),
                "opt": opt.state_dict(),
                "step": step,
                "elapsed_s": elapsed_s,
                "history": history,
                "rng": rng.bit_generator.state,
                "arch": cfg.arch,
                "config": asdict(cfg),
            },
            tmp,
        )
        tmp.replace(ckpt_path)

    model.train()
    bar = tqdm(
        total=round(budget_s),
        initial=min(round(elapsed_s), round(budget_s)),
        desc="training",
        unit="s",
        leave=True,
        mininterval=2.0,
    )
    last_ckpt = time.perf_counter()
    next_eval = (math.floor(elapsed_s / 60.0 / cfg.eval_every_min) + 1) * cfg.eval_every_min * 60.0
    loss_ema = None
    start_unix = time.time()
    if cfg.deadline_unix and cfg.deadline_unix <= start_unix:
        raise SegmentationError("the training deadline has already passed")
    while elapsed_s < budget_s:
        if cfg.max_steps and step >= cfg.max_steps:
            log(f"step cap reached at step {step}, {elapsed_s / 60:.2f} min of training")
            break
        if cfg.deadline_unix and time.time() >= cfg.deadline_unix:
            log(f"deadline reached at step {step}, {elapsed_s / 60:.1f} min of training")
            break
        t0 = time.perf_counter()
        xs, ys = [], []
        for _ in range(cfg.batch):
            s = sim_s if (sim_s is not None and rng.random() < cfg.sim_fraction) else real_s
            img, lab = s.sample()
            xs.append(prep.normalize(img))
            ys.append(lab)
        x = torch.from_numpy(np.stack(xs)).to(device, non_blocking=True)
        if channels_last:
            x = x.to(memory_format=torch.channels_last)
        y = torch.from_numpy(np.stack(ys).astype(np.int64)).to(device, non_blocking=True)
        for g in opt.param_groups:
            g["lr"] = (
                _lr_wall(cfg, time.time(), start_unix)
                if cfg.deadline_unix
                else _lr_at(cfg, elapsed_s)
            )
        with _autocast(device, amp_dtype):
            logits = model(pixel_values=x).logits
            up = torch.nn.functional.interpolate(
                logits.float(), size=y.shape[-2:], mode="bilinear", align_corners=False
            )
            loss = torch.nn.functional.cross_entropy(up, y, weight=wt, ignore_index=IGNORE)
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        scaler.step(opt)
        scaler.update()
        step += 1
        dt = time.perf_counter() - t0
        elapsed_s += dt
        lv = loss.item()
        loss_ema = lv if loss_ema is None else 0.95 * loss_ema + 0.05 * lv
        bar.update(min(round(elapsed_s), round(budget_s)) - bar.n)
        bar.set_postfix(step=step, loss=f"{loss_ema:.3f}", refresh=False)
        if elapsed_s >= next_eval and held:
            h = _history_entry(
                holdout_eval(), elapsed_s=elapsed_s, step=step, loss=loss_ema, phase=phase
            )
            history.append(h)
            bar.write(
                f"  {elapsed_s / 60:.1f} min step {step}: held-out mIoU {h['miou']:.1f}, "
                f"person IoU {h['person_iou']}, recall {h['person_recall']}, "
                f"grass IoU {h['grass_iou']}"
            )
            next_eval += cfg.eval_every_min * 60.0
        if time.perf_counter() - last_ckpt > cfg.checkpoint_every_s:
            save_ckpt()
            last_ckpt = time.perf_counter()
    bar.close()
    save_ckpt()
    final = holdout_eval() if held else {}
    if held:
        entry = _history_entry(
            final, elapsed_s=elapsed_s, step=step, loss=loss_ema or 0.0, phase=phase
        )
        history.append({**entry, "final": True})
    model.eval()
    folder = save_model_folder(model.cpu(), out / "model", prep)
    record = {
        "config": asdict(cfg),
        "steps": step,
        "minutes": round(elapsed_s / 60, 2),
        "train_images": {"real": len(real), "sim": len(sim)},
        "class_weights": [round(float(v), 3) for v in weights],
        "history": history,
        "holdout": final,
        "model": str(folder),
        "device": str(device),
        "amp": str(amp_dtype).removeprefix("torch.") if amp_dtype else None,
        "weights_bytes": {
            f.name: f.stat().st_size for f in sorted(folder.iterdir()) if f.is_file()
        },
    }
    (out / "train_record.json").write_text(json.dumps(record, indent=2) + "\n")
    log(f"wrote {folder} ({step} steps, {elapsed_s / 60:.1f} min)")
    return record
