"""Model cards: a network file a user brings, described by a small TOML file.

A card names the file and says what the file itself does not: its labels, input size,
preprocessing, channel order, layout and what its output is::

    name = "my_products"              # default: the file's stem
    file = "products.onnx"            # relative to the card
    labels = "labels.txt"             # one per line, a JSON list or {index: name}; or "imagenet-1k"
    input_size = 224
    resize = "stretch"                # or "crop" (shorter side + centre crop, crop_pct)
    mean = [0.485, 0.456, 0.406]      # on RGB in 0..1
    std = [0.229, 0.224, 0.225]
    channels = "RGB"                  # or "BGR"
    layout = "NCHW"                   # or "NHWC"
    output = "logits"                 # or "probabilities" / "sigmoid"

What the file declares (:func:`~.formats.declared`: a Hugging Face folder's ``config.json`` and
``preprocessor_config.json``, timm's ``pretrained_cfg``, ONNX metadata and shapes, the
input shapes of OpenVINO IR, Keras and TFLite files) fills what the card leaves out; a card that
contradicts the file is refused with one line naming both. :func:`load_card` takes a card, a
model file with a card beside it (``model.onnx`` + ``model.toml``) or a model folder, and checks
everything before any work: a :class:`CardError` names the file and the problem.
"""

from __future__ import annotations

import hashlib
import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._files import file_sha256
from ..errors import closest_names
from .formats import (
    CARD_SUFFIX,
    MODEL_SUFFIXES,
    CardError,
    Declared,
    declared,
    file_format,
    literal_labels,
    model_files,
)
from .labels import IMAGENET_1K, LabelSet, unique_labels
from .preprocess import INTERPOLATIONS, RESIZE_MODES, Preprocessing
from .zoo.imagenet21k import IMAGENET_21K

CHANNELS = ("RGB", "BGR")
INPUT_LAYOUTS = ("NCHW", "NHWC")
"""Axis orders of a file's image input (not the view layouts of :data:`viewvote.settings.LAYOUTS`)."""
OUTPUTS = ("logits", "probabilities", "sigmoid")
"""What a card file's first output holds: scores for a softmax, probabilities already, or independent logits."""

KNOWN_LABEL_SETS = ("imagenet-1k", "imagenet-21k")
"""Label sets a card may name instead of listing its labels (they bring their WordNet targets)."""

CARD_KEYS = (
    "name",
    "file",
    "labels",
    "input_size",
    "resize",
    "crop_pct",
    "interpolation",
    "mean",
    "std",
    "channels",
    "layout",
    "output",
    "display_name",
    "dataset",
)
"""Every key a card may have."""

DEFAULT_MEAN = (0.485, 0.456, 0.406)
DEFAULT_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelCard:
    """A user's network file and everything needed to run it.

    Attributes
    ----------
    name : str
        Registry name (lower case, ``_`` for ``-``).
    path : Path
        The model file or folder, resolved.
    format : str
        One of :data:`~.formats.FORMATS`.
    classes : LabelSet
        Its labels (a known set, or the card's own list).
    preprocessing : Preprocessing
        Input size, resize, normalisation.
    channels, layout, output : str
        See :data:`CHANNELS`, :data:`INPUT_LAYOUTS`, :data:`OUTPUTS`.
    card_path : Path or None
        The card, when there is one (a folder that declares everything needs none).
    sha256 : str
        Of the model's files, in order (:func:`~.formats.model_files`).
    display_name, dataset : str
    declared : Declared
        What the file itself declares.
    """

    name: str
    path: Path
    format: str
    classes: LabelSet
    preprocessing: Preprocessing
    channels: str
    layout: str
    output: str
    card_path: Path | None
    sha256: str
    display_name: str
    dataset: str
    declared: Declared = field(repr=False, compare=False)

    @property
    def classes_count(self) -> int:
        """C, the number of its labels."""
        return len(self.classes.labels)

    @property
    def kind(self) -> str:
        """``'zero-shot'`` for open_clip folders (their labels are prompts), else ``'classifier'``."""
        return "zero-shot" if self.format == "open_clip" else "classifier"

    @property
    def source(self) -> str:
        """Where it comes from, for ``networks list``: the card, or the folder."""
        return str(self.card_path or self.path)

    @property
    def weights_id(self) -> str:
        """``'card:<name>:<hash>'``: the files' hash and every setting that changes the scores (cache and store keys)."""
        settings = {
            "preprocessing": self.preprocessing.to_dict(),
            "channels": self.channels,
            "layout": self.layout,
            "output": self.output,
            "labels": hashlib.sha256("\n".join(self.classes.labels).encode()).hexdigest(),
        }
        digest = hashlib.sha256((self.sha256 + json.dumps(settings, sort_keys=True)).encode()).hexdigest()
        return f"card:{self.name}:{digest[:16]}"


def network_key(name: str) -> str:
    """A card or registry name in the registry's spelling: lower case, ``_`` for ``-`` and spaces."""
    return name.strip().lower().replace("-", "_").replace(" ", "_")


def looks_like_path(name: str) -> bool:
    """Whether a ``--network`` value names a file or folder rather than a registry name.

    A path has a folder separator or a card or model suffix (``products.toml``, ``model.onnx``,
    ``./my_folder``); a bare word is always a name, even where a folder of that name exists.
    """
    return os.sep in name or "/" in name or Path(name).suffix.lower() in (CARD_SUFFIX, *MODEL_SUFFIXES)


def card_beside(model: Path) -> Path | None:
    """The card of a model file or folder: ``<stem>.toml`` beside a file, ``card.toml`` inside a folder."""
    candidates = [model / "card.toml"] if model.is_dir() else [model.with_suffix(CARD_SUFFIX)]
    return next((c for c in candidates if c.is_file()), None)


def load_card(path: str | os.PathLike[str]) -> ModelCard:
    """Read a model card, a model file with its card beside it, or a model folder, and check it against the file.

    Parameters
    ----------
    path : path
        A ``.toml`` card; or a model file (``.onnx``, ``.pt``/``.ts``, ``.xml``, ``.tflite``,
        ``.keras``/``.h5``) with ``<stem>.toml`` beside it; or a Hugging Face, timm or open_clip
        folder (its ``card.toml`` is read when present, and is optional where the folder
        declares labels and preprocessing).

    Raises
    ------
    CardError
        A missing or unreadable file, an unknown key, a wrong value, a file that contradicts
        the card, a format whose runtime is not installed: one line naming the file.
    """
    given = Path(path).expanduser()
    if not given.exists():
        raise CardError(f"{given}: no such file or folder")
    if given.suffix.lower() == CARD_SUFFIX and given.is_file():
        card_path: Path | None = given.resolve()
        table = read_card_table(given)
        if "file" not in table:
            raise CardError(f"{given}: 'file' is missing (the network file, relative to the card)")
        if not isinstance(table["file"], str):
            raise CardError(f"{given}: 'file' must be a path string, got {table['file']!r}")
        model = (given.parent / table["file"]).expanduser()
        if not model.exists():
            raise CardError(f"{given}: file {table['file']!r}: no such file or folder ({model})")
    else:
        model = given
        card_path = card_beside(given)
        table = read_card_table(card_path) if card_path is not None else {}
        if card_path is not None and "file" in table and (card_path.parent / str(table["file"])).resolve() != given.resolve():
            raise CardError(f"{card_path}: 'file' names {table['file']!r}, not {given.name}")
    where = card_path or model
    default_name = model.stem if model.is_file() else model.name  # as written: a link's own name, not its target's
    model = model.resolve()
    fmt = file_format(model)
    if fmt is None:
        raise CardError(
            f"{model}: not a network file viewvote reads (.onnx, .pt/.ts TorchScript, .xml+.bin OpenVINO IR, .tflite, "
            ".keras/.h5, or a Hugging Face / timm / open_clip folder)"
        )
    try:
        sha256 = _files_sha256(model)
        facts = declared(fmt, model, sha256)
    except CardError:
        raise
    except Exception as exc:  # a corrupt file: the library's own message, on one line
        detail = " ".join(str(exc).split())[:300] or type(exc).__name__
        raise CardError(f"{model}: not a readable {fmt} model ({detail})") from exc
    return _card(table, where, model, fmt, facts, card_path, default_name, sha256)


def read_card_table(path: Path) -> dict[str, Any]:
    """The TOML table of a card, with unknown keys refused (closest names suggested)."""
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CardError(f"{path}: cannot be read ({exc.__class__.__name__}: {exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise CardError(f"{path}: not valid TOML ({exc})") from exc
    for key in table:
        if key not in CARD_KEYS:
            close = closest_names(key, CARD_KEYS, 1)
            hint = f" (did you mean {close[0]!r}?)" if close else f"; known keys: {', '.join(CARD_KEYS)}"
            raise CardError(f"{path}: unknown key {key!r}{hint}")
    return table


def _card(
    table: dict[str, Any],
    where: Path,
    model: Path,
    fmt: str,
    facts: Declared,
    card_path: Path | None,
    default_name: str,
    sha256: str,
) -> ModelCard:
    """Merge the card's values with what the file declares, check them against it, and make the card."""

    def problem(text: str) -> CardError:
        return CardError(f"{where}: {text}")

    def choice(key: str, choices: tuple[str, ...], default: str, upper: bool = False) -> str:
        value = table.get(key, default)
        spelled = value.upper() if upper and isinstance(value, str) else value
        if spelled not in choices:
            raise problem(f"{key} must be one of {', '.join(choices)}, got {value!r}")
        return str(spelled)

    def triple(key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        value = table.get(key, default)
        if (
            not isinstance(value, (list, tuple))
            or len(value) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        ):
            raise problem(f"{key} must be 3 numbers (per RGB channel, on 0..1), got {value!r}")
        if key == "std" and any(v <= 0 for v in value):
            raise problem(f"std must be positive, got {list(value)}")
        return (float(value[0]), float(value[1]), float(value[2]))

    def text(key: str, default: str) -> str:
        value = table.get(key, default)
        if not isinstance(value, str) or not value.strip():
            raise problem(f"{key} must be a non-empty string, got {value!r}")
        return value.strip()

    name = network_key(text("name", default_name))
    if not name.replace("_", "").replace(".", "").isalnum():
        raise problem(f"name {name!r}: use letters, digits, '_' and '.' only")

    layout = choice("layout", INPUT_LAYOUTS, facts.layout or INPUT_LAYOUTS[0], upper=True)
    if facts.layout is not None and layout != facts.layout:
        raise problem(f"layout {layout} but {model.name} takes {facts.layout} input {facts.shape_text()}")
    size = table.get("input_size", facts.input_size)
    if size is None:
        raise problem(f"input_size is missing and {model.name} does not declare it")
    if not isinstance(size, int) or isinstance(size, bool) or not 8 <= size <= 4096:
        raise problem(f"input_size must be a whole number of pixels (8..4096), got {size!r}")
    if facts.input_size is not None and size != facts.input_size:
        raise problem(f"input_size {size} but {model.name} takes input {facts.shape_text()}")

    crop_pct = table.get("crop_pct", facts.crop_pct if facts.crop_pct is not None else 0.875)
    if not isinstance(crop_pct, (int, float)) or isinstance(crop_pct, bool) or not 0.1 <= crop_pct <= 1.0:
        raise problem(f"crop_pct must be in 0.1..1, got {crop_pct!r}")
    preprocessing = Preprocessing(
        size,
        crop_pct=float(crop_pct),
        interpolation=choice("interpolation", INTERPOLATIONS, facts.interpolation or "bilinear"),
        mean=triple("mean", facts.mean or DEFAULT_MEAN),
        std=triple("std", facts.std or DEFAULT_STD),
        resize=choice("resize", RESIZE_MODES, facts.resize or RESIZE_MODES[0]),
    )
    channels = choice("channels", CHANNELS, facts.channels or CHANNELS[0], upper=True)
    output = choice("output", OUTPUTS, facts.output or OUTPUTS[0])
    if fmt == "open_clip" and output != "logits":
        raise problem("an open_clip folder scores its labels itself; leave 'output' out")

    classes = _labels(table.get("labels"), where, model, name, facts, problem)
    if facts.num_outputs is not None and fmt != "open_clip" and len(classes.labels) != facts.num_outputs:
        raise problem(f"{len(classes.labels)} labels but {model.name} has {facts.num_outputs} outputs")
    return ModelCard(
        name=name,
        path=model,
        format=fmt,
        classes=classes,
        preprocessing=preprocessing,
        channels=channels,
        layout=layout,
        output=output,
        card_path=card_path,
        sha256=sha256,
        display_name=text("display_name", name),
        dataset=text("dataset", "the user's own"),
        declared=facts,
    )


def _labels(value: object, where: Path, model: Path, name: str, facts: Declared, problem: Any) -> LabelSet:
    """The card's ``labels`` (a known set, a file, an inline list) or those the file declares."""
    if value is None:
        if facts.labels is None:
            outputs = f" (its output has {facts.num_outputs} classes)" if facts.num_outputs else ""
            raise problem(f"labels are missing and {model.name} declares none{outputs}")
        names: tuple[str, ...] = facts.labels
    elif isinstance(value, str) and value in KNOWN_LABEL_SETS:
        return _known_label_set(value)
    elif isinstance(value, list):
        if not value or not all(isinstance(v, str) and v.strip() for v in value):
            raise problem("labels must be non-empty strings")
        names = tuple(v.strip() for v in value)
    elif isinstance(value, str):
        base = where.parent if where.is_file() else where
        names = read_labels(base / value, problem)
    else:
        raise problem(f"labels must be a file, a list of names or one of {', '.join(KNOWN_LABEL_SETS)}, got {value!r}")
    frozen = unique_labels(names)
    return LabelSet(f"card:{name}", lambda: frozen)


def _known_label_set(name: str) -> LabelSet:
    return IMAGENET_1K if name == "imagenet-1k" else IMAGENET_21K


def read_labels(path: Path, problem: Any) -> tuple[str, ...]:
    """Class names from a labels file: one per line, a JSON list, or a JSON / Python ``{index: name}`` mapping.

    Raises
    ------
    CardError
        (through ``problem``) The file is missing or unreadable, or the mapping's indices are not 0..C-1.
    """
    try:
        raw = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise problem(f"labels file {path}: no such file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise problem(f"labels file {path}: cannot be read ({exc.__class__.__name__})") from exc
    stripped = raw.strip()
    if stripped[:1] in "[{":
        names = literal_labels(stripped)
        if names is None:
            raise problem(f"labels file {path}: expected a list of names or {{index: name}} with indices 0..C-1")
        return names
    names = tuple(line.strip() for line in raw.splitlines() if line.strip())
    if not names:
        raise problem(f"labels file {path}: holds no names")
    return names


def _files_sha256(model: Path) -> str:
    """One hash over the model's files (a file, an IR's .xml and .bin, a folder's config and weights)."""
    digest = hashlib.sha256()
    for path in model_files(model):
        digest.update(path.name.encode())
        digest.update(file_sha256(path).encode())
    return digest.hexdigest()


__all__ = [
    "CARD_KEYS",
    "CHANNELS",
    "INPUT_LAYOUTS",
    "KNOWN_LABEL_SETS",
    "OUTPUTS",
    "CardError",
    "ModelCard",
    "card_beside",
    "load_card",
    "looks_like_path",
    "network_key",
    "read_labels",
]
