"""The models SafeLand builds, saves and exports: SegFormers, and the small CNNs of `cnn.py`
(torch, transformers imported lazily)."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path
from typing import Any

from safeland.core.classes import CLASS_NAMES, NUM_CLASSES
from safeland.core.errors import SegmentationError
from safeland.segmentation.preprocess import Preprocessing

__all__ = [
    "ARCHITECTURES",
    "FoldedHeadModel",
    "ONNX_FILE",
    "SoftmaxModel",
    "arch_names",
    "build_model",
    "build_segformer",
    "is_cnn",
    "export_onnx",
    "quiet_hf",
    "save_model_folder",
]

#: File name of the ONNX export inside a model folder.
ONNX_FILE = "model.onnx"

#: SegformerConfig keyword sets by name. "safeland-tiny" is the shipped model: a MiT with
#: hidden sizes 16/32/80/128, one block in the 1/4 stage and a 1/16 key reduction there (the
#: 1/4-resolution attention dominated the latency), decoder width 32: about 1.0 M parameters.
ARCHITECTURES: dict[str, dict[str, Any]] = {
    "safeland-tiny": {
        "hidden_sizes": [16, 32, 80, 128],
        "depths": [1, 2, 2, 2],
        "num_attention_heads": [1, 2, 5, 8],
        "sr_ratios": [16, 8, 2, 1],
        "decoder_hidden_size": 32,
    },
    # a minimal one for the tests (about 20 k parameters)
    "test-micro": {
        "hidden_sizes": [8, 8, 16, 16],
        "depths": [1, 1, 1, 1],
        "num_attention_heads": [1, 1, 1, 1],
        "sr_ratios": [8, 4, 2, 1],
        "decoder_hidden_size": 8,
    },
    # MiT-B0 / MiT-B3 sizes, for speed comparisons only
    "mit-b0": {
        "hidden_sizes": [32, 64, 160, 256],
        "depths": [2, 2, 2, 2],
        "num_attention_heads": [1, 2, 5, 8],
        "decoder_hidden_size": 256,
    },
    "mit-b3": {
        "hidden_sizes": [64, 128, 320, 512],
        "depths": [3, 4, 18, 3],
        "num_attention_heads": [1, 2, 5, 8],
        "decoder_hidden_size": 768,
    },
}


@contextlib.contextmanager
def quiet_hf() -> Any:
    """Silence transformers' progress bars and log chatter on stderr (save/from_pretrained)."""
    os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
    os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from transformers.utils import logging as hf_logging

    level = hf_logging.get_verbosity()
    hf_logging.set_verbosity_error()
    hf_logging.disable_progress_bar()
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        hf_logging.set_verbosity(level)


def is_cnn(arch_or_model: Any) -> bool:
    """Whether an architecture name, or a built model, is one of the CNNs (not a SegFormer)."""
    from safeland.segmentation.cnn import CNN_ARCHITECTURES

    if isinstance(arch_or_model, str):
        return arch_or_model in CNN_ARCHITECTURES
    return hasattr(arch_or_model, "safeland_arch")


def arch_names() -> tuple[str, ...]:
    """Every architecture `build_model` knows: the SegFormers, then the CNNs."""
    from safeland.segmentation.cnn import CNN_ARCHITECTURES

    return (*ARCHITECTURES, *CNN_ARCHITECTURES)


def build_model(arch: str = "safeland-tiny", *, num_labels: int = NUM_CLASSES) -> Any:
    """A randomly initialised model of any named architecture: its call takes `pixel_values`
    and returns an object with `.logits` at 1/4 of the input.

    Raises:
        SegmentationError: an unknown name.
    """
    from safeland.segmentation.cnn import build_cnn

    if is_cnn(arch):
        return build_cnn(arch, num_labels=num_labels)
    return build_segformer(arch, num_labels=num_labels)


def build_segformer(arch: str = "safeland-tiny", *, num_labels: int = NUM_CLASSES) -> Any:
    """A randomly initialised SegformerForSemanticSegmentation of a named architecture."""
    from transformers import SegformerConfig, SegformerForSemanticSegmentation

    if arch not in ARCHITECTURES:
        raise SegmentationError(f"unknown architecture {arch!r}; one of {', '.join(arch_names())}")
    names = CLASS_NAMES if num_labels == NUM_CLASSES else tuple(f"c{i}" for i in range(num_labels))
    cfg = SegformerConfig(  # type: ignore[call-arg]
        num_labels=num_labels,
        id2label=dict(enumerate(names)),
        label2id={n: i for i, n in enumerate(names)},
        semantic_loss_ignore_index=255,
        **ARCHITECTURES[arch],
    )
    return SegformerForSemanticSegmentation(cfg)


def _softmax_module() -> Any:
    import torch

    class _SoftmaxModel(torch.nn.Module):
        """pixel_values (N, 3, H, W) -> probs (N, C, H/4, W/4): the softmax, inside the graph."""

        def __init__(self, model: Any) -> None:
            super().__init__()
            self.model = model

        def forward(self, pixel_values: torch.Tensor) -> torch.Tensor:
            logits = self.model(pixel_values=pixel_values).logits
            return _channel_softmax(logits)

    return _SoftmaxModel


def _channel_softmax(logits: Any) -> Any:
    # explicit softmax over channels: onnxruntime's axis-1 Softmax on NCHW transposes
    e = (logits - logits.amax(dim=1, keepdim=True)).exp()
    return e / e.sum(dim=1, keepdim=True)


def SoftmaxModel(model: Any) -> Any:  # noqa: N802 - a class factory (torch imported lazily)
    """Wrap a SegFormer so it returns the softmax over classes at 1/4 resolution."""
    return _softmax_module()(model)


def _folded_head_module() -> Any:
    import torch
    import torch.nn.functional as F  # noqa: N812 - torch's own convention

    class _FoldedHeadModel(torch.nn.Module):
        """The same function as `SoftmaxModel` in eval mode, with the decode head folded for speed.

        SegFormer's head projects each stage to D channels (a Linear on tokens), upsamples to 1/4,
        concatenates the four and mixes them with a 1x1 conv and batch norm. All of that is linear
        and bilinear upsampling keeps constants, so each stage's Linear, its D columns of the fuse
        conv and the batch-norm scale fold into one 1x1 conv applied at the stage's own resolution
        (no token transposes, no 4D-channel concat, no identity resize of stage 1); the biases
        and the batch-norm shift become one bias. Then ReLU, the classifier and the softmax.
        """

        def __init__(self, model: Any) -> None:
            super().__init__()
            self.encoder = model.segformer
            head = model.decode_head
            # `linear_c` before transformers 5, `linear_projections` since
            mlps = getattr(head, "linear_projections", None) or head.linear_c
            n = len(mlps)
            d = head.linear_fuse.weight.shape[0]
            bn = head.batch_norm
            with torch.no_grad():
                scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
                bias = bn.bias - bn.running_mean * scale
                fuse = head.linear_fuse.weight[:, :, 0, 0]  # (D, n*D), stages in reverse order
                self.stage = torch.nn.ModuleList()
                for i, mlp in enumerate(mlps):
                    j = n - 1 - i
                    w = scale[:, None] * (fuse[:, j * d : (j + 1) * d] @ mlp.proj.weight)
                    conv = torch.nn.Conv2d(w.shape[1], d, 1, bias=False)
                    conv.weight.copy_(w[:, :, None, None])
                    self.stage.append(conv)
                    bias = bias + scale * (fuse[:, j * d : (j + 1) * d] @ mlp.proj.bias)
                self.register_buffer("bias", bias[None, :, None, None].clone())
            self.classifier = head.classifier

        def forward(self, pixel_values: torch.Tensor) -> torch.Tensor:
            hidden = self.encoder(pixel_values, output_hidden_states=True).hidden_states
            size = hidden[0].shape[2:]
            z = self.stage[0](hidden[0]) + self.bias
            for conv, h in zip(self.stage[1:], hidden[1:], strict=True):
                z = z + F.interpolate(conv(h), size=size, mode="bilinear", align_corners=False)
            return _channel_softmax(self.classifier(torch.relu(z)))

    return _FoldedHeadModel


def FoldedHeadModel(model: Any) -> Any:  # noqa: N802 - a class factory (torch imported lazily)
    """`SoftmaxModel` with the decode head folded into per-stage 1x1 convs (eval mode only)."""
    return _folded_head_module()(model)


def export_onnx(model: Any, path: str | Path, *, height_px: int = 352, width_px: int = 640) -> Path:
    """Export `model` (a SegFormer or a CNN) as ONNX with the softmax in the graph and dynamic
    H, W. A SegFormer's decode head is folded (`FoldedHeadModel`: the same function, about 10 %
    faster on CPU); a CNN is exported as it is (the exporter folds its batch norms).

    Uses the legacy TorchScript exporter (no onnxscript here). That exporter restores the module's
    previous train/eval mode afterwards, so the model is put back in eval mode explicitly.
    """
    import torch

    p = Path(path)
    was_training = model.training
    model.eval()
    wrapped = (SoftmaxModel(model) if is_cnn(model) else FoldedHeadModel(model)).eval()
    x = torch.zeros(1, 3, height_px, width_px)
    with torch.no_grad(), contextlib.redirect_stderr(io.StringIO()):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                wrapped,
                (x,),
                str(p),
                input_names=["pixel_values"],
                output_names=["probs"],
                dynamic_axes={"pixel_values": {0: "n", 2: "h", 3: "w"}, "probs": {0: "n"}},
                opset_version=17,
                dynamo=False,
            )
    # the exporter puts the module back in its previous mode; say which one explicitly
    model.train(was_training)
    return p


def save_model_folder(
    model: Any,
    folder: str | Path,
    prep: Preprocessing,
    *,
    fp16: bool = True,
    onnx: bool = True,
) -> Path:
    """Write a model folder: save_pretrained (config.json + model.safetensors; for a CNN
    cnn_config.json + model.safetensors), the preprocessing JSON and, with `onnx`, model.onnx
    (fp32). `fp16` halves the safetensors file."""
    import copy

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    m = copy.deepcopy(model).eval()
    if onnx:
        export_onnx(m, out / ONNX_FILE)
    if is_cnn(m):
        from safeland.segmentation.cnn import save_cnn_weights

        save_cnn_weights(m, out, fp16=fp16)
    else:
        if fp16:
            m = m.half()
        with quiet_hf():
            m.save_pretrained(str(out), safe_serialization=True)
    prep.save(out)
    return out
