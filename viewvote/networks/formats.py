"""Network file formats a model card may name, and what each file declares about itself.

:func:`file_format` tells the format from the path (a suffix, or the JSON files of a folder);
:func:`declared` reads what the file says about its input, outputs, labels and preprocessing
without running it, so that a card can leave those out and is refused when it contradicts them.
Each format's reader needs its own library (:data:`FORMAT_EXTRAS`): a missing one is a one-line
:class:`CardError` with the install line.
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import json
import zipfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from .._extras import hint, missing_modules
from .._files import cache_dir, write_json_atomic
from ..errors import SettingsError
from .keras_backend import import_keras
from .runtimes.openvino import openvino_core

CARD_SUFFIX = ".toml"

FORMATS = ("onnx", "torchscript", "openvino", "tflite", "keras", "huggingface", "timm", "open_clip")
"""The formats a card's ``file`` may have."""

FORMAT_NAMES = {
    "onnx": "ONNX",
    "torchscript": "TorchScript",
    "openvino": "OpenVINO IR",
    "tflite": "TFLite",
    "keras": "Keras",
    "huggingface": "Hugging Face",
    "timm": "timm",
    "open_clip": "open_clip",
}

FORMAT_EXTRAS: dict[str, str | None] = {
    "onnx": "onnx",
    "torchscript": None,
    "openvino": "openvino",
    "tflite": "tflite",
    "keras": "keras",
    "huggingface": "hf",
    "timm": None,
    "open_clip": "clip",
}
"""Format -> the pip extra whose library reads and runs it (None: the core install)."""

SUFFIX_FORMATS = {
    ".onnx": "onnx",
    ".pt": "torchscript",
    ".ts": "torchscript",
    ".xml": "openvino",
    ".tflite": "tflite",
    ".keras": "keras",
    ".h5": "keras",
}
MODEL_SUFFIXES = tuple(SUFFIX_FORMATS)

LABEL_METADATA_KEYS = ("labels", "names", "classes")
"""ONNX metadata keys that exporters use for the class names (JSON or Python literal, list or {index: name})."""


class CardError(SettingsError):
    """A model card (or the file it names) that cannot be used; the message names the file and the problem.

    The message is one line whatever the names in it hold: line breaks in a file name are shown escaped.
    """

    def __init__(self, message: str) -> None:
        super().__init__(message.replace("\r", "\\r").replace("\n", "\\n"))


@dataclass(frozen=True)
class Declared:
    """What a network file says about itself (None: it does not say).

    Attributes
    ----------
    input_shape : tuple of (int or None)
        The first input's shape, None for dynamic axes (for messages).
    input_size : int or None
        The side of its square input, pixels.
    layout : {'NCHW', 'NHWC'} or None
    num_outputs : int or None
        Classes of the first output.
    labels : tuple of str or None
    mean, std : tuple of 3 float or None
    crop_pct : float or None
    interpolation : str or None
    resize : {'crop', 'stretch'} or None
    channels : {'RGB', 'BGR'} or None
    output : {'logits', 'probabilities', 'sigmoid'} or None
    extra : dict
        Format-specific facts the builder needs (a timm architecture, an open_clip model config).
    """

    input_shape: tuple[int | None, ...] | None = None
    input_size: int | None = None
    layout: str | None = None
    num_outputs: int | None = None
    labels: tuple[str, ...] | None = None
    mean: tuple[float, float, float] | None = None
    std: tuple[float, float, float] | None = None
    crop_pct: float | None = None
    interpolation: str | None = None
    resize: str | None = None
    channels: str | None = None
    output: str | None = None
    extra: tuple[tuple[str, Any], ...] = ()

    def shape_text(self) -> str:
        """``'(1, 3, 224, 224)'``, with ``?`` for dynamic axes."""
        if self.input_shape is None:
            return "(unknown shape)"
        return "(" + ", ".join("?" if d is None else str(d) for d in self.input_shape) + ")"

    def get(self, key: str, default: Any = None) -> Any:
        """A format-specific fact of :attr:`extra`."""
        return dict(self.extra).get(key, default)


def file_format(path: Path) -> str | None:
    """The format of a model file or folder (one of :data:`FORMATS`), or None when it is none of them."""
    if path.is_dir():
        if (path / "open_clip_config.json").is_file():
            return "open_clip"
        config = _json(path / "config.json")
        if isinstance(config, dict):
            if "architecture" in config:
                return "timm"
            if "id2label" in config or "architectures" in config:
                return "huggingface"
        return None
    return SUFFIX_FORMATS.get(path.suffix.lower())


def model_files(model: Path) -> list[Path]:
    """The files whose bytes make the model: the file (and an IR's ``.bin``), or a folder's files but its card."""
    if model.is_dir():
        return sorted(p for p in model.iterdir() if p.is_file() and not p.name.startswith(".") and p.name != "card.toml")
    if model.suffix.lower() == ".xml":
        return [model, model.with_suffix(".bin")]
    return [model]


def require_format(fmt: str, path: Path) -> None:
    """Raise :class:`CardError` naming the file and the install line when ``fmt``'s library is missing."""
    extra = FORMAT_EXTRAS[fmt]
    missing = missing_modules(extra) if extra else []
    if missing:
        needs = ", ".join(missing)
        raise CardError(f"{path}: a {FORMAT_NAMES[fmt]} model needs {needs}, which is not installed: {hint(extra or '')}")


CACHED_FORMATS = ("onnx", "openvino", "tflite", "keras")
"""Formats whose facts are kept in the cache by the file's hash: reading them imports a large library (onnx's import
alone took 1.0 s here) or loads the whole model, and a card is read at every start."""

DECLARED_VERSION = 1


def declared(fmt: str, path: Path, sha256: str | None = None) -> Declared:
    """What the file at ``path`` (of format ``fmt``) declares; see :class:`Declared`.

    Parameters
    ----------
    fmt : str
        One of :data:`FORMATS`.
    path : Path
    sha256 : str, optional
        The hash of the model's files: the facts of a :data:`CACHED_FORMATS` file are then read
        from, or kept in, ``$VIEWVOTE_CACHE/cards/declared/``.

    Raises
    ------
    CardError
        The format's library is missing, or the file is not a model of that format.
    Exception
        Whatever the format's library raises on a corrupt file (the caller words it).
    """
    require_format(fmt, path)
    if sha256 is None or fmt not in CACHED_FORMATS:
        return _READERS[fmt](path)
    cached = cache_dir("cards", "declared") / f"{fmt}-{sha256[:40]}.json"
    with contextlib.suppress(OSError, ValueError, TypeError, KeyError):
        data = json.loads(cached.read_text(encoding="utf-8"))
        if data.pop("version") == DECLARED_VERSION:
            return _from_json(data)
    facts = _READERS[fmt](path)
    write_json_atomic(cached, {"version": DECLARED_VERSION, **dataclasses.asdict(facts)})
    return facts


def _from_json(data: dict[str, Any]) -> Declared:
    tuples = ("input_shape", "labels", "mean", "std")
    fields: dict[str, Any] = {k: (tuple(v) if k in tuples and v is not None else v) for k, v in data.items()}
    fields["extra"] = tuple((str(k), v) for k, v in data.get("extra") or ())
    return Declared(**fields)


def image_shape(shape: tuple[int | None, ...], path: Path) -> tuple[int | None, str | None]:
    """(input size, layout) of a 4-d image input shape; (None, None) when the axes do not say.

    Raises
    ------
    CardError
        Not 4-d, no axis of 3 channels, or not square.
    """
    text = "(" + ", ".join("?" if d is None else str(d) for d in shape) + ")"
    if len(shape) != 4:
        raise CardError(f"{path}: takes input {text}; viewvote gives images (batch, 3, H, W) or (batch, H, W, 3)")
    if shape[1] == 3 and shape[3] != 3:
        layout, sides = "NCHW", shape[2:]
    elif shape[3] == 3:
        layout, sides = "NHWC", shape[1:3]
    else:
        return None, None
    if sides[0] is not None and sides[1] is not None and sides[0] != sides[1]:
        raise CardError(f"{path}: takes non-square input {text}; viewvote renders square views")
    return sides[0] if sides[0] is not None else sides[1], layout


def _static(dims: Any) -> tuple[int | None, ...]:
    return tuple(int(d) if isinstance(d, int) and d > 0 else None for d in dims)


def _last_dim(shape: tuple[int | None, ...]) -> int | None:
    return shape[-1] if len(shape) == 2 else None


def _onnx(path: Path) -> Declared:
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    initialisers = {i.name for i in model.graph.initializer}
    inputs = [i for i in model.graph.input if i.name not in initialisers]
    if not inputs or not model.graph.output:
        raise CardError(f"{path}: the ONNX graph has no image input or no output")

    def dims(value: Any) -> tuple[int | None, ...]:
        return _static(d.dim_value if d.HasField("dim_value") else None for d in value.type.tensor_type.shape.dim)

    shape = dims(inputs[0])
    size, layout = image_shape(shape, path)
    metadata = {p.key: p.value for p in model.metadata_props}
    labels = next((names for key in LABEL_METADATA_KEYS if (names := literal_labels(metadata.get(key))) is not None), None)
    return Declared(shape, size, layout, _last_dim(dims(model.graph.output[0])), labels)


def _openvino(path: Path) -> Declared:
    if not path.with_suffix(".bin").is_file():
        raise CardError(f"{path}: the OpenVINO IR's weights {path.with_suffix('.bin').name} are not beside it")
    model = openvino_core().read_model(str(path), str(path.with_suffix(".bin")))
    shape = _static(d.get_length() if d.is_static else None for d in model.inputs[0].get_partial_shape())
    size, layout = image_shape(shape, path)
    out = model.outputs[0].get_partial_shape()
    out_shape = _static(d.get_length() if d.is_static else None for d in out)
    return Declared(shape, size, layout, _last_dim(out_shape))


def _tflite(path: Path) -> Declared:
    interpreter = tflite_interpreter(path)
    shape = _static(int(d) for d in interpreter.get_input_details()[0]["shape"])
    size, layout = image_shape(shape, path)
    out_shape = _static(int(d) for d in interpreter.get_output_details()[0]["shape"])
    return Declared(shape, size, layout, _last_dim(out_shape))


def tflite_interpreter(path: Path, threads: int | None = None) -> Any:
    """A LiteRT interpreter of the file, tensors allocated."""
    from ai_edge_litert.interpreter import Interpreter

    interpreter = Interpreter(model_path=str(path), num_threads=threads)
    interpreter.allocate_tensors()
    return interpreter


def _keras(path: Path) -> Declared:
    model = keras_model(path)
    shape = _static(model.input_shape)
    size, layout = image_shape(shape, path)
    return Declared(shape, size, layout, _last_dim(_static(model.output_shape)))


@cache
def _keras_model_at(path: str, mtime_ns: int) -> Any:
    return import_keras().saving.load_model(path, compile=False)


def keras_model(path: Path) -> Any:
    """The Keras model in the file (loaded once per file version: reading it declares its shapes, running it needs it again)."""
    return _keras_model_at(str(path), path.stat().st_mtime_ns)


def _torchscript(path: Path) -> Declared:
    if not zipfile.is_zipfile(path):
        raise CardError(f"{path}: not a TorchScript archive (save the model with torch.jit.save)")
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    if not any(n.endswith("constants.pkl") or "/code/" in n for n in names):
        raise CardError(
            f"{path}: a pickled state dict or module, not TorchScript: save it with torch.jit.save(torch.jit.trace(model, x)), "
            "or give the weights to a registered architecture with --weights"
        )
    return Declared()


_HF_RESAMPLE = {0: "nearest", 1: "lanczos", 2: "bilinear", 3: "bicubic"}  # PIL's numbering


def _huggingface(path: Path) -> Declared:
    config = _json(path / "config.json") or {}
    processor = _json(path / "preprocessor_config.json") or {}
    id2label = config.get("id2label")
    labels = label_list(id2label) if isinstance(id2label, dict) else None
    size: int | None = None
    resize: str | None = None
    crop_pct: float | None = None
    spec = processor.get("size")
    crop = processor.get("crop_size")
    if isinstance(spec, dict) and "height" in spec:
        size, resize = int(spec["height"]), "stretch"
    elif isinstance(spec, dict) and "shortest_edge" in spec:
        short = int(spec["shortest_edge"])
        side = int(crop["height"]) if isinstance(crop, dict) and "height" in crop else short
        size, resize = side, "crop"
        crop_pct = float(processor.get("crop_pct") or side / short)
    elif isinstance(spec, int):
        size, resize = spec, "stretch"
    if size is None and isinstance(config.get("image_size"), int):
        size = int(config["image_size"])
    mean, std = _triple(processor.get("image_mean")), _triple(processor.get("image_std"))
    if processor.get("do_normalize") is False:
        mean, std = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
    rescale = processor.get("rescale_factor", 1 / 255)
    if processor.get("do_rescale") is False or abs(float(rescale) * 255 - 1) > 1e-6:
        raise CardError(f"{path}: preprocessor_config.json rescales by {rescale}; viewvote feeds images scaled to 0..1")
    interpolation = _HF_RESAMPLE.get(processor.get("resample", -1))
    num = config.get("num_labels") or (len(labels) if labels else None)
    return _torch_folder(size, num, labels, mean, std, crop_pct, interpolation, resize)


def _timm(path: Path) -> Declared:
    config = _json(path / "config.json") or {}
    pretrained = config.get("pretrained_cfg") or {}
    shape = pretrained.get("input_size")
    size = int(shape[-1]) if isinstance(shape, list) and len(shape) == 3 else None
    labels = label_list(config.get("label_names"))
    num = config.get("num_classes") or (len(labels) if labels else None)
    architecture = config.get("architecture")
    if not isinstance(architecture, str):
        raise CardError(f"{path / 'config.json'}: 'architecture' must name a timm model")
    return _torch_folder(
        size,
        num,
        labels,
        _triple(pretrained.get("mean")),
        _triple(pretrained.get("std")),
        float(pretrained["crop_pct"]) if isinstance(pretrained.get("crop_pct"), (int, float)) else None,
        pretrained.get("interpolation") if pretrained.get("interpolation") in _HF_RESAMPLE.values() else None,
        "crop",
        (("architecture", architecture), ("model_args", tuple(sorted((config.get("model_args") or {}).items())))),
    )


def _open_clip(path: Path) -> Declared:
    config = _json(path / "open_clip_config.json") or {}
    model_cfg = config.get("model_cfg")
    if not isinstance(model_cfg, dict):
        raise CardError(f"{path / 'open_clip_config.json'}: no 'model_cfg' table")
    preprocess = config.get("preprocess_cfg") or {}
    size = (model_cfg.get("vision_cfg") or {}).get("image_size")
    return _torch_folder(
        size if isinstance(size, int) else None,
        None,
        None,
        _triple(preprocess.get("mean")),
        _triple(preprocess.get("std")),
        1.0,
        "bicubic",
        "crop",
        (("model_cfg", json.dumps(model_cfg, sort_keys=True)),),
    )


def _torch_folder(
    size: int | None,
    num: object,
    labels: tuple[str, ...] | None,
    mean: tuple[float, float, float] | None,
    std: tuple[float, float, float] | None,
    crop_pct: float | None,
    interpolation: str | None,
    resize: str | None,
    extra: tuple[tuple[str, Any], ...] = (),
) -> Declared:
    """What a folder of a torch library declares: its models take (B, 3, S, S) RGB and give logits."""
    return Declared(
        input_shape=None if size is None else (None, 3, size, size),
        input_size=size,
        layout="NCHW",
        num_outputs=int(num) if isinstance(num, (int, str)) and str(num).isdigit() and int(num) > 0 else None,
        labels=labels,
        mean=mean,
        std=std,
        crop_pct=crop_pct,
        interpolation=interpolation,
        resize=resize,
        channels="RGB",
        output="logits",
        extra=extra,
    )


_READERS = {
    "onnx": _onnx,
    "torchscript": _torchscript,
    "openvino": _openvino,
    "tflite": _tflite,
    "keras": _keras,
    "huggingface": _huggingface,
    "timm": _timm,
    "open_clip": _open_clip,
}


def _json(path: Path) -> Any:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CardError(f"{path}: not valid JSON ({exc})") from exc


def _triple(value: object) -> tuple[float, float, float] | None:
    if isinstance(value, (list, tuple)) and len(value) == 3 and all(isinstance(v, (int, float)) for v in value):
        return (float(value[0]), float(value[1]), float(value[2]))
    return None


def label_list(data: object) -> tuple[str, ...] | None:
    """Names in index order from a list or an ``{index: name}`` mapping with indices 0..C-1."""
    if isinstance(data, (list, tuple)):
        return tuple(str(v) for v in data) if data and all(isinstance(v, str) for v in data) else None
    if isinstance(data, dict) and data:
        try:
            by_index = {int(k): str(v) for k, v in data.items()}
        except (TypeError, ValueError):
            return None
        if sorted(by_index) != list(range(len(by_index))):
            return None
        return tuple(by_index[i] for i in range(len(by_index)))
    return None


def literal_labels(text: str | None) -> tuple[str, ...] | None:
    """Names from the text of a JSON (or Python literal) list or ``{index: name}`` mapping; None when it is neither."""
    if not text:
        return None
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        try:
            data = ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            return None
    return label_list(data)
