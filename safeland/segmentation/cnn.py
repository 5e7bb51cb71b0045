"""A small convolutional segmenter, the CNN beside the shipped SegFormer (torch imported lazily).

`cnn-tiny` is a MobileNetV2-style encoder (inverted residual blocks: 1x1 expand, 3x3 depthwise,
1x1 project, batch norm, ReLU) down to 1/32 with a global-context term, and a SegFormer-like
decoder: each stage projected to one width by a 1x1 conv, upsampled to 1/4 and summed, then a
3x3 depthwise + 1x1 refinement and the classifier. Its output matches the SegFormer's: logits at
1/4 of the input, so the same preprocessing, training loop, ONNX export and backends serve both.

A model folder of a CNN holds ``cnn_config.json`` (architecture name and class count) and
``model.safetensors`` (the state dict), beside ``model.onnx`` and the preprocessing JSON; there is
no ``config.json``, so the ``segformer`` backend refuses it and ``onnx`` / ``model`` run it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safeland.core.errors import SegmentationError

__all__ = [
    "CNN_ARCHITECTURES",
    "CNN_CONFIG_FILE",
    "CnnSpec",
    "build_cnn",
    "load_cnn_folder",
    "save_cnn_weights",
]

#: The file naming a CNN model folder's architecture (a SegFormer folder has config.json).
CNN_CONFIG_FILE = "cnn_config.json"


@dataclass(frozen=True, slots=True)
class CnnSpec:
    """Channels and blocks per stage (strides 4, 8, 16, 32), expansion and decoder width."""

    stem: int
    widths: tuple[int, int, int, int]
    blocks: tuple[int, int, int, int]
    expand: int
    decoder: int


#: Named CNN architectures. `cnn-tiny` (0.68 M parameters) costs about what `safeland-tiny` costs
#: on this CPU: 27.5 against 33.8 ms a 512 x 512 frame (onnxruntime, 2 threads) and 0.71 against
#: 0.72 s a training step of 8 x 320 px crops (channels-last; 1.02 s without), measured 25 Dec.
CNN_ARCHITECTURES: dict[str, CnnSpec] = {
    "cnn-tiny": CnnSpec(
        stem=16, widths=(24, 48, 96, 160), blocks=(2, 3, 4, 2), expand=4, decoder=64
    ),
    # a minimal one for the tests
    "cnn-micro": CnnSpec(stem=8, widths=(8, 8, 16, 16), blocks=(1, 1, 1, 1), expand=2, decoder=8),
}


class _Output:
    """What the training loop reads from a model call: `.logits` (N, C, H/4, W/4)."""

    __slots__ = ("logits",)

    def __init__(self, logits: Any) -> None:
        self.logits = logits


def _modules() -> Any:
    import torch
    from torch import nn
    from torch.nn import functional as F  # noqa: N812 - torch's own convention

    def conv_bn(c_in: int, c_out: int, k: int, stride: int = 1, groups: int = 1) -> nn.Sequential:
        return nn.Sequential(
            nn.Conv2d(c_in, c_out, k, stride, k // 2, groups=groups, bias=False),
            nn.BatchNorm2d(c_out),
        )

    class InvertedResidual(nn.Module):
        def __init__(self, c_in: int, c_out: int, stride: int, expand: int) -> None:
            super().__init__()
            mid = c_in * expand
            self.body = nn.Sequential(
                conv_bn(c_in, mid, 1),
                nn.ReLU(inplace=True),
                conv_bn(mid, mid, 3, stride, groups=mid),
                nn.ReLU(inplace=True),
                conv_bn(mid, c_out, 1),
            )
            self.residual = stride == 1 and c_in == c_out

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            y = self.body(x)
            return x + y if self.residual else y

    class TinyCnn(nn.Module):
        def __init__(self, spec: CnnSpec, num_labels: int) -> None:
            super().__init__()
            self.stem = nn.Sequential(conv_bn(3, spec.stem, 3, 2), nn.ReLU(inplace=True))
            stages = []
            c = spec.stem
            for width, n in zip(spec.widths, spec.blocks, strict=True):
                blocks = [InvertedResidual(c, width, 2, spec.expand)]
                blocks += [InvertedResidual(width, width, 1, spec.expand) for _ in range(n - 1)]
                stages.append(nn.Sequential(*blocks))
                c = width
            self.stages = nn.ModuleList(stages)
            d = spec.decoder
            self.context = nn.Conv2d(spec.widths[-1], d, 1)
            self.project = nn.ModuleList(nn.Conv2d(w, d, 1, bias=False) for w in spec.widths)
            self.fuse = nn.Sequential(
                nn.BatchNorm2d(d),
                nn.ReLU(inplace=True),
                conv_bn(d, d, 3, groups=d),
                nn.ReLU(inplace=True),
                conv_bn(d, d, 1),
                nn.ReLU(inplace=True),
            )
            self.classifier = nn.Conv2d(d, num_labels, 1)

        def forward(self, pixel_values: torch.Tensor) -> _Output:
            x = self.stem(pixel_values)
            feats = []
            for stage in self.stages:
                x = stage(x)
                feats.append(x)
            size = feats[0].shape[2:]
            z = self.project[0](feats[0])
            for proj, f in zip(self.project[1:], feats[1:], strict=True):
                z = z + F.interpolate(proj(f), size=size, mode="bilinear", align_corners=False)
            z = z + self.context(feats[-1].mean(dim=(2, 3), keepdim=True))
            return _Output(self.classifier(self.fuse(z)))

    return TinyCnn


def build_cnn(arch: str, *, num_labels: int) -> Any:
    """A randomly initialised CNN of a named architecture (a torch module, `.logits` output)."""
    if arch not in CNN_ARCHITECTURES:
        raise SegmentationError(
            f"unknown CNN architecture {arch!r}; one of {', '.join(CNN_ARCHITECTURES)}"
        )
    model = _modules()(CNN_ARCHITECTURES[arch], num_labels)
    model.safeland_arch = arch
    model.num_labels = num_labels
    return model


def save_cnn_weights(model: Any, folder: Path, *, fp16: bool) -> None:
    """Write ``cnn_config.json`` and ``model.safetensors`` (the state dict) into `folder`."""
    from safetensors.torch import save_file

    state = {
        k: (v.half() if fp16 and v.is_floating_point() else v)
        for k, v in model.state_dict().items()
    }
    save_file({k: v.contiguous() for k, v in state.items()}, str(folder / "model.safetensors"))
    cfg = {"arch": model.safeland_arch, "num_labels": model.num_labels}
    (folder / CNN_CONFIG_FILE).write_text(json.dumps(cfg, indent=2) + "\n")


def load_cnn_folder(folder: str | Path) -> Any:
    """The CNN a model folder holds (fp16 weights load into float32), in eval mode.

    Raises:
        SegmentationError: no ``cnn_config.json``, an unknown architecture, or weights that do
            not fit it.
    """
    from safetensors.torch import load_file

    p = Path(folder)
    cfg_path = p / CNN_CONFIG_FILE
    try:
        cfg = json.loads(cfg_path.read_text())
        arch, num_labels = str(cfg["arch"]), int(cfg["num_labels"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SegmentationError(f"{cfg_path}: not a CNN model config ({err})") from err
    model = build_cnn(arch, num_labels=num_labels)
    try:
        state = load_file(str(p / "model.safetensors"))
        model.load_state_dict(
            {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
        )
    except (OSError, RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0]
        raise SegmentationError(f"{p}: the weights do not fit {arch} ({first})") from err
    return model.eval()
