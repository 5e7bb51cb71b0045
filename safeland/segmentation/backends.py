"""Model backends: SegFormer through torch/transformers, and ONNX Runtime.

Both read the model folder's `safeland_preprocessing.json`, return the softmax over the 20 classes
at the model's output resolution (1/4 of its input for SegFormer) and the camera resized to it.
A model trained on another label set comes with a label map (`label_map.py`): its K-class softmax
is mapped onto the 20 classes after each run.
"""

from __future__ import annotations

import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from safeland.core.errors import SegmentationError
from safeland.core.segmenter import Segmentation
from safeland.segmentation.label_map import LabelMap, find_label_map, load_label_map
from safeland.segmentation.model import ONNX_FILE, quiet_hf
from safeland.segmentation.preprocess import PREPROCESSING_FILE, Preprocessing, check_image

if TYPE_CHECKING:
    from safeland.core.pipeline import Frame

__all__ = ["OnnxSegmenter", "SegformerSegmenter", "shipped_model_dir"]

#: The model the package ships (trained by `safeland train-segmenter`; see its MODEL_CARD.md).
SHIPPED_MODEL = "safeland-tiny"


def shipped_model_dir() -> Path:
    """Folder of the shipped model inside the package."""
    return Path(__file__).resolve().parent.parent / "data" / "models" / SHIPPED_MODEL


class _ModelSegmenter:
    """Common frame handling: check the image, prepare it, run, wrap with the resized camera."""

    name = "model"
    prep: Preprocessing
    #: the model's classes onto the 20 (None: the model has the 20 classes itself)
    label_map: LabelMap | None = None

    def probs(self, image_bgr: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """Softmax (20, h, w) float32 of one BGR uint8 image (label-mapped when needed)."""
        img = check_image(image_bgr, who=self.name)
        out = np.ascontiguousarray(self._run(self.prep.prepare(img))[0], dtype=np.float32)
        if self.label_map is not None:
            out = self.label_map.apply(out)
        return out

    def _check_classes(
        self,
        num_labels: int,
        *,
        where: Path,
        label_map: str | Path | None,
        model_names: list[str] | None,
        who: str,
    ) -> None:
        """The 20 classes, or a label map that fits the model's `num_labels` outputs."""
        lm_path = find_label_map(where, label_map)
        if lm_path is None:
            self.prep.check_labels(num_labels, who=who)
            return
        self.label_map = load_label_map(lm_path, num_channels=num_labels, model_names=model_names)

    def _run(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:  # pragma: no cover
        raise NotImplementedError

    def segment(self, frame: Frame) -> Segmentation:
        """Segment `frame.image` (BGR uint8)."""
        if frame.image is None:
            raise SegmentationError(f"{self.name}: this frame carries no image")
        probs = self.probs(frame.image)
        return Segmentation(probs, frame.camera.resized(probs.shape[2], probs.shape[1]))


def _model_type(config: Path) -> str | None:
    """config.json's model_type; None where it does not say (from_pretrained then says why)."""
    import json

    try:
        kind = json.loads(config.read_text(encoding="utf-8")).get("model_type")
    except (OSError, ValueError, AttributeError):
        return None
    return kind if isinstance(kind, str) else None


class SegformerSegmenter(_ModelSegmenter):
    """SegformerForSemanticSegmentation from a local `save_pretrained` folder.

    fp16 on CUDA when a GPU is present, float32 on the CPU with `threads` torch threads.

    Raises:
        SegmentationError: no such folder, not a SegFormer checkpoint, not 20 labels and no
            label map that fits.
    """

    name = "segformer"

    def __init__(
        self,
        folder: str | Path,
        *,
        threads: int = 2,
        device: str = "auto",
        label_map: str | Path | None = None,
    ) -> None:
        import torch

        p = Path(folder)
        if not (p / "config.json").is_file():
            raise SegmentationError(
                f"segformer: no checkpoint at {p} "
                "(expected a save_pretrained folder with config.json)"
            )
        kind = _model_type(p / "config.json")
        if kind is not None and kind != "segformer":
            # from_pretrained would load it anyway and fail on the weights' shapes
            raise SegmentationError(
                f"segformer: {p} holds a {kind!r} model, not a SegFormer (config.json model_type)"
            )
        self.prep = Preprocessing.load(p)
        try:
            with quiet_hf():
                from transformers import SegformerForSemanticSegmentation

                model = SegformerForSemanticSegmentation.from_pretrained(str(p))
        except Exception as err:  # transformers raises many types for a bad folder
            msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise SegmentationError(f"segformer: cannot load {p}: {msg}") from err
        n = int(model.config.num_labels or 0)
        id2label = dict(getattr(model.config, "id2label", None) or {})
        names = [str(id2label[i]) for i in range(n)] if set(id2label) == set(range(n)) else None
        self._check_classes(
            n, where=p, label_map=label_map, model_names=names, who=f"segformer: {p}"
        )
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.dtype = torch.float16 if self.device.type == "cuda" else torch.float32
        if self.device.type == "cpu":
            torch.set_num_threads(threads)
        self.model: Any = typing.cast(Any, model).to(self.device, self.dtype).eval()
        self.path = p

    def _run(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        import torch

        with torch.inference_mode():
            t = torch.from_numpy(x).to(self.device, self.dtype)
            logits = self.model(pixel_values=t).logits.float()
            return torch.softmax(logits, dim=1).cpu().numpy()


def _providers(available: list[str]) -> list[str]:
    order = ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider")
    return [p for p in order if p in available] or available


class OnnxSegmenter(_ModelSegmenter):
    """An ONNX export (`pixel_values` -> `probs`, softmax in the graph) through onnxruntime.

    TensorRT and CUDA execution providers are used when present, else the CPU one with `threads`.

    A label-mapped model may output logits or probabilities: its output is taken as a softmax when
    it is one (non-negative, summing to 1 over the channels), else the softmax is applied.

    Raises:
        SegmentationError: no such file, not an ONNX model, not 20 output classes and no label
            map that fits.
    """

    name = "onnx"

    def __init__(
        self, path: str | Path, *, threads: int = 2, label_map: str | Path | None = None
    ) -> None:
        import onnxruntime as ort

        p = Path(path)
        if p.is_dir():
            p = p / ONNX_FILE
        if not p.is_file():
            raise SegmentationError(f"onnx: no model at {p}")
        self.prep = Preprocessing.load(p.parent)
        self._threads = threads
        try:
            self.session = ort.InferenceSession(
                str(p), self._options(), providers=_providers(ort.get_available_providers())
            )
        except Exception as err:  # onnxruntime raises its own exception types
            msg = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise SegmentationError(f"onnx: cannot load {p}: {msg}") from err
        inputs = self.session.get_inputs()
        outputs = self.session.get_outputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise SegmentationError(f"onnx: {p} must take one (N, 3, H, W) input")
        self.input_name = inputs[0].name
        channels: Any = outputs[0].shape[1] if len(outputs[0].shape) == 4 else None
        if not isinstance(channels, int):
            probe = np.zeros((1, 3, 64, 64), dtype=np.float32)
            channels = int(self.session.run(None, {self.input_name: probe})[0].shape[1])
        names = (
            list(self.prep.class_names)
            if (p.parent / PREPROCESSING_FILE).is_file() and self.prep.num_labels == channels
            else None
        )
        self._check_classes(
            channels, where=p, label_map=label_map, model_names=names, who=f"onnx: {p}"
        )
        self.path = p
        #: the input's symbolic dimensions (None where fixed), for the per-shape sessions
        self._dims: list[str | None] = [d if isinstance(d, str) else None for d in inputs[0].shape]
        self._by_shape: dict[tuple[int, ...], Any] = {}

    def _options(self, fixed: dict[str, int] | None = None) -> Any:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = self._threads
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.log_severity_level = 3
        # no busy-waiting between ops: on a shared CPU (the pipeline, the UI, other processes)
        # spinning threads cost more than they save (measured: 79 -> 64 ms at load 6, 2 cores)
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        for name, size in (fixed or {}).items():
            so.add_free_dimension_override_by_name(name, size)
        return so

    #: per-shape CPU sessions kept at most (a camera gives one shape; a bench a few)
    MAX_SHAPES = 4

    def _session_for(self, shape: tuple[int, ...]) -> Any:
        """A CPU session with the input's free dimensions fixed to `shape` (built on first use,
        about 70 ms): the shape arithmetic folds away at load, 10 % faster per run than the
        dynamic-shape session. GPU providers and odd models keep the one dynamic session."""
        s = self._by_shape.get(shape)
        if s is not None:
            return s
        fixed = {d: n for d, n in zip(self._dims, shape, strict=True) if d is not None}
        if (
            not fixed
            or len(self._by_shape) >= self.MAX_SHAPES
            or self.session.get_providers() != ["CPUExecutionProvider"]
        ):
            return self.session
        import onnxruntime as ort

        s = ort.InferenceSession(
            str(self.path), self._options(fixed), providers=["CPUExecutionProvider"]
        )
        self._by_shape[shape] = s
        return s

    def _run(self, x: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        out = np.asarray(
            self._session_for(tuple(x.shape)).run(None, {self.input_name: x})[0], dtype=np.float32
        )
        if self.label_map is not None and not _is_softmax(out):
            out = _softmax(out)
        return out


def _is_softmax(out: npt.NDArray[np.float32]) -> bool:
    """Non-negative and summing to 1 over axis 1 (checked on a sparse grid of pixels)."""
    sample = out[:, :, ::7, ::7]
    return bool(sample.min() >= 0.0 and np.abs(sample.sum(axis=1) - 1.0).max() < 1e-3)


def _softmax(logits: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    e = np.exp(logits - logits.max(axis=1, keepdims=True))
    return np.asarray(e / e.sum(axis=1, keepdims=True), dtype=np.float32)
