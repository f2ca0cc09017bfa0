"""Running a model card's file: one :class:`~viewvote.networks.runners.Runner` per format, and its registry entry.

Files of a torch library (TorchScript, Hugging Face and timm folders) are built as torch modules
that take (B, 3, S, S) RGB and return logits, so every runtime of the zoo applies to them
(``auto`` exports them to ONNX Runtime or OpenVINO once, validated against torch eager). The
other files run in their own runtime through :class:`FileRunner`: ONNX in ONNX Runtime or OpenVINO
(``auto`` validates OpenVINO against ONNX Runtime once, times both and remembers the faster),
OpenVINO IR in OpenVINO, TFLite in LiteRT, Keras in Keras. open_clip folders are zero-shot: their
labels are the prompts, as for the zoo's CLIP entries.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import time
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .._files import atomic_path, write_json_atomic
from ..errors import WeightsUnavailableError
from ..settings import DEFAULT_RUNTIME, REDUCED_PRECISION_RUNTIMES, RuntimeName
from .cards import CardError, ModelCard
from .formats import FORMAT_EXTRAS, FORMAT_NAMES, keras_model, tflite_interpreter
from .runners import FEATURE_LAYERS, OUTPUT_LAYER, TORCH_CPU_CHUNK, softmax
from .runtimes import (
    FP32_TOLERANCE,
    OnnxRunner,
    OpenVinoRunner,
    cache_root,
    compare,
    cpu_supports_bf16,
    machine_id,
    normalise_runtime,
    num_threads,
    onnx_session,
    runtime_installed,
    time_runner,
    validation_images,
)
from .runtimes.artifacts import read_json
from .runtimes.openvino import openvino_core
from .spec import NetworkSpec
from .weights import Weights
from .zoo.clip import DEFAULT_TEMPLATES, ClipRunner, check_templates, import_open_clip, normalise_labels

logger = logging.getLogger(__name__)

TORCH_FORMATS = ("torchscript", "huggingface", "timm")
"""Formats built as torch modules (every runtime of :data:`~viewvote.settings.RUNTIMES` applies)."""

FILE_RUNTIMES = {
    "onnx": ("onnx", "openvino", "openvino-bf16"),
    "openvino": ("openvino", "openvino-bf16"),
    "tflite": ("tflite",),
    "keras": ("keras",),
    "open_clip": ("torch",),
}
"""The runtimes that can run each format that is not built as a torch module (``auto`` picks among them)."""


class Engine(Protocol):
    """Runs a file on network input in its own layout: (B, ...) float32 -> (B, C) float32 raw output.

    :class:`~.runtimes.OnnxRunner` and :class:`~.runtimes.OpenVinoRunner` are engines (their ``logits``).
    """

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]: ...


def scores_of(raw: NDArray[np.float32], output: str) -> NDArray[np.float32]:
    """(B, C) scores from a file's raw first output: softmax of logits, probabilities as they are, or sigmoids.

    Parameters
    ----------
    raw : (B, C) float
    output : {'logits', 'probabilities', 'sigmoid'}
    """
    if output == "logits":
        return softmax(raw)
    if output == "sigmoid":
        return (1.0 / (1.0 + np.exp(-np.asarray(raw, np.float64)))).astype(np.float32)
    return np.clip(np.asarray(raw, np.float32), 0.0, None)


class FileRunner:
    """A card's file run by its own runtime: normalise, reorder channels and axes, run, turn the output into scores.

    Parameters
    ----------
    engine : Engine
        The file loaded in its runtime.
    card : ModelCard
    runtime : str
        The runtime's name (``'onnx'``, ``'openvino'``, ``'tflite'``, ``'keras'``, ``'torch'``).

    Attributes
    ----------
    validation : dict
        How it compared with the file's own runtime (``auto`` on an ONNX file), else empty.
    auto : dict or None
        The measurements, when ``auto`` chose it.
    """

    def __init__(self, engine: Engine, card: ModelCard, runtime: str) -> None:
        self.engine = engine
        self.card = card
        self.runtime = runtime
        self.preprocessing = card.preprocessing
        self.module = getattr(engine, "module", None)
        self.validation: dict[str, Any] = {}
        self.auto: dict[str, Any] | None = None
        self.keep_outputs = False
        self.layers: tuple[str, ...] = FEATURE_LAYERS if isinstance(engine, OnnxFeatureEngine) else (OUTPUT_LAYER,)
        self._outputs: list[NDArray[np.float32]] = []
        self._features: list[NDArray[np.float32]] = []

    def network_input(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> the file's input: normalised, in its channel order and layout."""
        x = self.preprocessing.normalise(images)  # (B, 3, S, S) RGB
        if self.card.channels == "BGR":
            x = x[:, ::-1]
        if self.card.layout == "NHWC":
            x = x.transpose(0, 2, 3, 1)
        return np.ascontiguousarray(x)

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> (B, C) float32 scores (see :func:`scores_of`)."""
        x = self.network_input(images)
        if self.keep_outputs and isinstance(self.engine, OnnxFeatureEngine):  # the layers it gives (:attr:`layers`)
            raw, features = self.engine.features(x)
            self._features.append(features)
        else:
            raw = np.asarray(self.engine.logits(x), np.float32)
        if raw.ndim != 2 or raw.shape[1] != self.card.classes_count:
            raise CardError(
                f"{self.card.source}: {self.card.path.name} gives output of shape {raw.shape}, "
                f"but the card has {self.card.classes_count} labels"
            )
        if self.keep_outputs:
            self._outputs.append(raw)
        return scores_of(raw, self.card.output)

    def keeping_outputs(self) -> FileRunner:
        """A runner that keeps every batch's raw output, and for an ONNX file the input of its classifier head, for :meth:`take`.

        An ONNX file whose head (the last ``Gemm`` or ``MatMul``) is found runs in ONNX Runtime
        with that input as a second output (:func:`feature_model`); the other files keep their
        output only (their runtimes do not expose inner layers): :attr:`layers` says which.
        """
        engine = self.engine
        if self.card.format == "onnx":
            with contextlib.suppress(CardError):  # no head found: the output layer only
                engine = OnnxFeatureEngine(feature_model(self.card))
        runner = FileRunner(engine, self.card, "onnx" if isinstance(engine, OnnxFeatureEngine) else self.runtime)
        runner.validation, runner.auto, runner.keep_outputs = self.validation, self.auto, True
        return runner

    def take(self) -> dict[str, NDArray[np.float32]]:
        """Layer -> (N, D) features since the last call (with ``keep_outputs``): ``'logits'`` (the raw outputs), and
        ``'penultimate'`` where :attr:`layers` has it; then they are forgotten."""
        out = {
            OUTPUT_LAYER: np.concatenate(self._outputs) if self._outputs else np.zeros((0, self.card.classes_count), np.float32)
        }
        if self.layers == FEATURE_LAYERS:
            out[FEATURE_LAYERS[0]] = np.concatenate(self._features) if self._features else np.zeros((0, 0), np.float32)
        self._outputs, self._features = [], []
        return out


class TorchEngine:
    """A torch module (TorchScript) as an :class:`Engine`: chunks of :data:`TORCH_CPU_CHUNK` on the CPU."""

    def __init__(self, module: Any, device: str = "cpu") -> None:
        self.module = module
        self.device = device

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        import torch

        chunk = TORCH_CPU_CHUNK if self.device == "cpu" else max(1, len(x))
        parts = []
        with torch.inference_mode():
            for start in range(0, len(x), chunk):
                out = self.module(torch.from_numpy(x[start : start + chunk]).to(self.device))
                parts.append(out.float().cpu().numpy())
        return np.concatenate(parts)


class TfliteEngine:
    """A TFLite file in LiteRT: the input resized to the batch, (de)quantised where the file is quantised."""

    def __init__(self, path: Path) -> None:
        self.interpreter = tflite_interpreter(path, num_threads())
        self._input = self.interpreter.get_input_details()[0]
        self._output = self.interpreter.get_output_details()[0]
        self._batch = int(self._input["shape"][0])

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        if len(x) != self._batch:
            self.interpreter.resize_tensor_input(self._input["index"], [len(x), *x.shape[1:]])
            self.interpreter.allocate_tensors()
            self._input = self.interpreter.get_input_details()[0]
            self._output = self.interpreter.get_output_details()[0]
            self._batch = len(x)
        dtype = self._input["dtype"]
        scale, zero = self._input.get("quantization", (0.0, 0))
        if np.issubdtype(dtype, np.integer) and scale:
            info = np.iinfo(dtype)
            x = np.clip(np.round(x / scale + zero), info.min, info.max)
        self.interpreter.set_tensor(self._input["index"], x.astype(dtype))
        self.interpreter.invoke()
        out = self.interpreter.get_tensor(self._output["index"])
        out_scale, out_zero = self._output.get("quantization", (0.0, 0))
        if np.issubdtype(out.dtype, np.integer) and out_scale:
            return ((out.astype(np.float32) - out_zero) * out_scale).astype(np.float32)
        return np.asarray(out, np.float32)


class KerasEngine:
    """A Keras model (torch backend) as an :class:`Engine`."""

    def __init__(self, model: Any) -> None:
        self.module = model

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        import torch

        with torch.no_grad():
            out = self.module(x, training=False)
        return np.asarray(out.float().cpu().numpy() if hasattr(out, "cpu") else out, np.float32)


HEAD_OPS = ("Gemm", "MatMul")
PASS_THROUGH_OPS = ("Add", "Identity", "Softmax", "Sigmoid", "Reshape", "Flatten", "Cast", "Squeeze", "LogSoftmax")
"""Nodes between a classifier head and the graph's output (its bias, a softmax, a reshape)."""


def head_input(graph: Any) -> str | None:
    """The name of the tensor a graph's classifier head takes: the input of the last Gemm / MatMul before its first output.

    Parameters
    ----------
    graph : onnx.GraphProto

    Returns
    -------
    str or None
        None when the output is not reached from such a node through :data:`PASS_THROUGH_OPS` only.
    """
    producers = {out: node for node in graph.node for out in node.output}
    constant = {i.name for i in graph.initializer} | {o for n in graph.node if n.op_type == "Constant" for o in n.output}
    name = graph.output[0].name
    for _ in range(8):
        node = producers.get(name)
        if node is None:
            return None
        data = [i for i in node.input if i and i not in constant]
        if node.op_type in HEAD_OPS:
            return data[0] if len(data) == 1 else None
        if node.op_type not in PASS_THROUGH_OPS or len(data) != 1:
            return None
        name = data[0]
    return None


def feature_model(card: ModelCard) -> Path:
    """A copy of the card's ONNX file with its head's input as a second output, kept in the cache by the file's hash.

    Raises
    ------
    CardError
        The graph's head is not found (see :func:`head_input`).
    """
    path = cache_root() / "cards" / "features" / f"{card.sha256[:40]}.onnx"
    if path.is_file():
        return path
    import onnx

    model = onnx.load(str(card.path))
    name = head_input(model.graph)
    if name is None:
        raise CardError(f"{card.path}: no classifier head (Gemm or MatMul) found before the output")
    model.graph.output.append(onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, None))
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        onnx.save(model, str(tmp))
    return path


class OnnxFeatureEngine:
    """An ONNX file with its head's input as a second output (:func:`feature_model`), in ONNX Runtime."""

    def __init__(self, path: Path) -> None:
        self.session = onnx_session(path)
        self._input = self.session.get_inputs()[0].name
        self._names = [o.name for o in self.session.get_outputs()[:2]]
        batch = self.session.get_inputs()[0].shape[0]
        self._batch = batch if isinstance(batch, int) and batch > 0 else None

    def logits(self, x: NDArray[np.float32]) -> NDArray[np.float32]:
        return self.features(x)[0]

    def features(self, x: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(B, C) raw outputs and (B, D) head inputs of a batch of network input."""
        step = self._batch or len(x)
        parts = [self.session.run(self._names, {self._input: x[i : i + step]}) for i in range(0, len(x), step)]
        raw = np.concatenate([np.asarray(p[0], np.float32) for p in parts])
        features = np.concatenate([np.asarray(p[1], np.float32).reshape(len(p[1]), -1) for p in parts])
        return raw, features


# ---------------------------------------------------------------- building


def build_card(
    card: ModelCard,
    weights_path: str | None = None,
    *,
    device: str = "cpu",
    runtime: str = DEFAULT_RUNTIME,
    labels: Any = None,
    templates: Any = None,
) -> Any:
    """``NetworkSpec.build`` of a card: a torch module (logits out) for :data:`TORCH_FORMATS`, else a ready runner.

    Raises
    ------
    CardError
        Weights given for a card, a runtime that cannot run the file, or an output of another
        class count than the card's labels.
    """
    if weights_path is not None:
        raise CardError(f"{card.source}: a card's network brings its weights in its file; drop --weights")
    runtime = normalise_runtime(runtime)
    if card.format in TORCH_FORMATS:
        module = _torch_module(card, device)
        if card.output == "sigmoid":  # not a softmax: the runtimes' softmax would be wrong
            return FileRunner(TorchEngine(module, device), card, "torch")
        return module
    allowed = FILE_RUNTIMES[card.format]
    if runtime != RuntimeName.AUTO and runtime not in allowed:
        raise CardError(
            f"{card.source}: {FORMAT_NAMES[card.format]} files run in {', '.join(allowed)}, not {runtime}; use --runtime auto"
        )
    if card.format == "open_clip":
        return _open_clip_runner(card, device, labels, templates)
    if card.format == "tflite":
        return FileRunner(TfliteEngine(card.path), card, "tflite")
    if card.format == "keras":
        return FileRunner(KerasEngine(keras_model(card.path)), card, "keras")
    if runtime == RuntimeName.AUTO:
        return _auto_file_runner(card, [r for r in allowed if r not in REDUCED_PRECISION_RUNTIMES and runtime_installed(r)])
    return _file_runner(card, runtime, device)


def _file_runner(card: ModelCard, runtime: str, device: str = "cpu") -> FileRunner:
    """An ONNX file in ONNX Runtime or OpenVINO, or an OpenVINO IR in OpenVINO."""
    if runtime == RuntimeName.ONNX:
        session = onnx_session(card.path, device)
        return FileRunner(OnnxRunner(session, card.preprocessing, card.path), card, "onnx")
    precision = "bf16" if runtime == RuntimeName.OPENVINO_BF16 and cpu_supports_bf16() else "fp32"
    weights = card.path.with_suffix(".bin") if card.format == "openvino" else None
    model = openvino_core().read_model(str(card.path), None if weights is None else str(weights))
    runner = OpenVinoRunner(model, card.preprocessing, precision, card.path, layout=card.layout)
    return FileRunner(runner, card, runner.runtime)


def _auto_file_runner(card: ModelCard, candidates: list[str]) -> FileRunner:
    """The fastest of ``candidates`` that agrees with the file's own runtime, measured once and remembered.

    The first candidate is the file's own runtime (ONNX Runtime for an ONNX file); the others are
    checked against it on :func:`~.runtimes.validation_images` (:data:`~.runtimes.FP32_TOLERANCE`).
    """
    if len(candidates) == 1:
        return _file_runner(card, candidates[0])
    path = _auto_path(card, candidates)
    record = read_json(path)
    if record and record.get("choice") in candidates:
        runner = _file_runner(card, record["choice"])
        runner.auto, runner.validation = record, record.get("validation", {}).get(record["choice"], {})
        return runner
    images = validation_images(card.preprocessing.input_size)
    runners = {name: _file_runner(card, name) for name in candidates}
    reference = runners[candidates[0]].predict(images)
    validation: dict[str, Any] = {}
    speeds: dict[str, float] = {}
    for name, runner in runners.items():
        if name != candidates[0]:
            validation[name] = compare(reference, runner.predict(images), FP32_TOLERANCE)
            if not validation[name]["passed"]:
                logger.warning(
                    "%s: %s disagrees with %s on the file (%s); not used", card.name, name, candidates[0], validation[name]
                )
                continue
        speeds[name] = round(time_runner(runner, card.preprocessing.input_size), 3)
    choice = max(speeds, key=lambda name: speeds[name])
    record = {
        "network": card.name,
        "weights_id": card.weights_id,
        "machine": machine_id(),
        "candidates": candidates,
        "choice": choice,
        "images_per_s": speeds,
        "validation": validation,
        "measured": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_json_atomic(path, record)
    logger.info("auto runtime for %s: %s (images/s: %s)", card.name, choice, speeds)
    chosen = runners[choice]
    chosen.auto, chosen.validation = record, validation.get(choice, {})
    return chosen


def _auto_path(card: ModelCard, candidates: list[str]) -> Path:
    ident = json.dumps([card.weights_id, machine_id(), candidates], sort_keys=True)
    return cache_root() / "cards" / f"{card.name}-{hashlib.sha256(ident.encode()).hexdigest()[:20]}.json"


def _torch_module(card: ModelCard, device: str) -> Any:
    """The card's torch module, taking (B, 3, S, S) normalised RGB and returning (B, C) logits."""
    import torch

    if card.format == "torchscript":
        try:
            inner = torch.jit.load(str(card.path), map_location=device)
        except Exception as exc:
            raise CardError(f"{card.path}: not a readable TorchScript model ({' '.join(str(exc).split())[:200]})") from exc
    elif card.format == "timm":
        import timm

        inner = timm.create_model(f"local-dir:{card.path}", pretrained=True)
    else:
        from transformers import AutoModelForImageClassification

        inner = AutoModelForImageClassification.from_pretrained(str(card.path), local_files_only=True)
    module = adapted_module(inner.eval(), card)
    size = card.preprocessing.input_size
    with torch.inference_mode():
        out = module(torch.zeros(1, 3, size, size, device=device))
    if out.ndim != 2 or out.shape[1] != card.classes_count:
        raise CardError(
            f"{card.source}: {card.path.name} gives output of shape {tuple(out.shape)} for a {size} px image, "
            f"but the card has {card.classes_count} labels"
        )
    return module.eval()


def adapted_module(inner: Any, card: ModelCard) -> Any:
    """``inner`` wrapped to take what every torch runner gives, (B, 3, S, S) RGB, and return logits.

    The wrapper reverses the channels for BGR files, moves them last for NHWC ones, takes a
    Hugging Face model's ``.logits`` and turns probabilities into log-probabilities (their softmax
    is the probabilities again). ``inner`` itself when none of that is needed.
    """
    import torch

    hf = card.format == "huggingface"
    if card.channels == "RGB" and card.layout == "NCHW" and card.output == "logits" and not hf:
        return inner

    class CardModule(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.inner = inner

        def forward(self, x: Any) -> Any:
            if card.channels == "BGR":
                x = x.flip(1)
            if card.layout == "NHWC":
                x = x.permute(0, 2, 3, 1)
            out = self.inner(pixel_values=x).logits if hf else self.inner(x)
            return torch.log(out.clamp_min(1e-12)) if card.output == "probabilities" else out

    return CardModule()


def _open_clip_runner(card: ModelCard, device: str, labels: Any, templates: Any) -> ClipRunner:
    """A zero-shot runner of an open_clip folder over the card's labels (or ``labels`` given at build time)."""
    open_clip = import_open_clip()
    files = [card.path / n for n in ("open_clip_model.safetensors", "open_clip_pytorch_model.bin")]
    if not any(f.is_file() for f in files):
        raise WeightsUnavailableError(f"{card.path}: no open_clip_model.safetensors or open_clip_pytorch_model.bin in the folder")
    model = open_clip.create_model(f"local-dir:{card.path}", device=device)  # open_clip reads the folder's weights itself
    names = normalise_labels(labels) if labels is not None else card.classes.labels
    chosen = check_templates(templates) if templates is not None else DEFAULT_TEMPLATES
    tokenizer = open_clip.get_tokenizer(f"local-dir:{card.path}")
    return ClipRunner(model, tokenizer, names, chosen, card.preprocessing, device)


def card_of(spec: NetworkSpec) -> ModelCard | None:
    """The model card behind ``spec`` (the one :func:`card_spec` built it from), None for a network of the zoo."""
    build = spec.build
    if isinstance(build, partial) and build.func is build_card:
        card = build.args[0]
        return card if isinstance(card, ModelCard) else None
    return None


def card_spec(card: ModelCard) -> NetworkSpec:
    """The registry entry of ``card``: its name, preprocessing, labels, a weights id with the files' hash."""
    return NetworkSpec(
        name=card.name,
        display_name=card.display_name,
        source=f"{FORMAT_NAMES[card.format]} {card.source}",
        preprocessing=card.preprocessing,
        classes=card.classes,
        num_params=0,
        dataset=card.dataset,
        weights=Weights(card.weights_id, digest=card.sha256),
        build=partial(build_card, card),
        kind=card.kind,
        extra=FORMAT_EXTRAS[card.format],
    )
