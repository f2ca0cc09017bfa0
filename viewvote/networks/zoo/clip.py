"""Open-vocabulary zero-shot classification with CLIP models through open_clip.

The classes are any text the user gives at build time::

    net = get_network("clip_vit_b32", labels=["apple", "artichoke", "teddy bear"])
    net.labels            # ('apple', 'artichoke', 'teddy bear')
    net.predict_proba(views)  # (N, 3) softmax over the three labels

Without ``labels`` the 1000 ImageNet-1k class names are used (repeats such as ``'crane [134]'``
are prompted without their ``[index]``). Each label is written into every prompt template
(:data:`DEFAULT_TEMPLATES`, or ``templates=[...]`` with one ``{}`` each); the normalised text
embeddings of its prompts are averaged and normalised again (the CLIP paper's prompt ensemble).
An image's scores are ``softmax(logit_scale * image_embedding @ text_embeddings.T)``
(``kind='zero-shot'``).

Preprocessing is open_clip's evaluation transform for these weights: resize the shorter side to
224 (bicubic), centre crop 224, OpenAI mean / std (``OPENAI_DATASET_MEAN`` / ``_STD``); a view
rendered at 224 px is used as it is.

Weights: open_clip's Hugging Face hub repositories (``open_clip_model.safetensors``, else
``open_clip_pytorch_model.bin``), resolved by :func:`viewvote.networks.weights.resolve_weights`
(explicit file, the hub cache ``$HF_HUB_CACHE``, a download; offline a one-line
:class:`~viewvote.errors.WeightsUnavailableError`). ``random_weights=True`` builds the
architecture with random weights (tests). The tokenizer is open_clip's ``SimpleTokenizer``, whose
BPE vocabulary ships inside the open_clip package (works offline). Extra ``'clip'``:
``pip install 'viewvote[clip]'``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._extras import require
from ...errors import SettingsError, WeightsUnavailableError
from ...settings import RuntimeName
from ..labels import IMAGENET_1K, base_label
from ..preprocess import Preprocessing
from ..registry import default_device, register_networks
from ..spec import NetworkSpec
from ..weights import HfHubWeights, Weights, check_weights_options, resolve_weights

#: open_clip's ``OPENAI_DATASET_MEAN`` / ``OPENAI_DATASET_STD`` (checked against open_clip in the tests).
OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)

#: Default prompt templates: photos (as CLIP was trained) and renderings (what viewvote shows it).
DEFAULT_TEMPLATES: tuple[str, ...] = (
    "a photo of a {}.",
    "a photo of the {}.",
    "a close-up photo of a {}.",
    "a bright photo of a {}.",
    "a photo of a small {}.",
    "a photo of a large {}.",
    "a rendering of a {}.",
    "a rendering of the {}.",
    "a 3D model of a {}.",
    "a 3D rendering of a {}.",
)


@dataclass(frozen=True)
class ClipEntry:
    """One open_clip model with pre-trained weights.

    Attributes
    ----------
    name : str
        Registry name.
    display_name : str
    architecture : str
        open_clip model name (``'ViT-B-32'``).
    tag : str
        open_clip pretrained tag (``'openai'``).
    repo_id : str
        Hugging Face hub repository of the weights (open_clip's ``hf_hub`` for the tag).
    num_params : int
    dataset : str
    quick_gelu : bool
        The weights were trained with QuickGELU (OpenAI's); the architecture is built with it.
    input_size : int
    """

    name: str
    display_name: str
    architecture: str
    tag: str
    repo_id: str
    num_params: int
    dataset: str
    quick_gelu: bool = False
    input_size: int = 224

    def preprocessing(self) -> Preprocessing:
        """open_clip's evaluation transform of these weights (shortest side, bicubic, OpenAI mean / std)."""
        return Preprocessing(self.input_size, crop_pct=1.0, interpolation="bicubic", mean=OPENAI_MEAN, std=OPENAI_STD)


CLIP_MODELS: tuple[ClipEntry, ...] = (
    ClipEntry(
        "clip_vit_b32",
        "CLIP ViT-B/32",
        "ViT-B-32",
        "openai",
        "timm/vit_base_patch32_clip_224.openai",
        151_277_313,
        "OpenAI WIT-400M",
        quick_gelu=True,
    ),
    ClipEntry(
        "clip_vit_b32_laion2b",
        "CLIP ViT-B/32 (LAION-2B)",
        "ViT-B-32",
        "laion2b_s34b_b79k",
        "laion/CLIP-ViT-B-32-laion2B-s34B-b79K",
        151_277_313,
        "LAION-2B",
    ),
    ClipEntry(
        "clip_vit_b16",
        "CLIP ViT-B/16",
        "ViT-B-16",
        "openai",
        "timm/vit_base_patch16_clip_224.openai",
        149_620_737,
        "OpenAI WIT-400M",
        quick_gelu=True,
    ),
    ClipEntry(
        "clip_vit_l14",
        "CLIP ViT-L/14",
        "ViT-L-14",
        "openai",
        "timm/vit_large_patch14_clip_224.openai",
        427_616_513,
        "OpenAI WIT-400M",
        quick_gelu=True,
    ),
)


# ---------------------------------------------------------------- labels and prompts


def normalise_labels(labels: str | Sequence[str] | None) -> tuple[str, ...]:
    """The class names of a zero-shot model.

    Parameters
    ----------
    labels : str, sequence of str or None
        Names; a string holds several separated by commas; None gives the ImageNet-1k names.

    Raises
    ------
    SettingsError
        No labels, an empty label or a repeated label.
    """
    if labels is None:
        return IMAGENET_1K.labels
    names = labels.split(",") if isinstance(labels, str) else list(labels)
    names = [str(n).strip() for n in names]
    if not names or not all(names):
        raise SettingsError(f"zero-shot labels must be non-empty names, got {labels!r}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise SettingsError(f"zero-shot labels repeat {', '.join(map(repr, repeated))}")
    return tuple(names)


def check_templates(templates: Sequence[str]) -> tuple[str, ...]:
    """Prompt templates, each with exactly one ``{}`` for the label.

    Raises
    ------
    SettingsError
        No template, or one without exactly one ``{}``.
    """
    templates = (templates,) if isinstance(templates, str) else tuple(templates)
    if not templates:
        raise SettingsError("at least one prompt template is needed, e.g. 'a photo of a {}.'")
    for template in templates:
        if template.count("{}") != 1 or template.replace("{}", "").count("{") or template.replace("{}", "").count("}"):
            raise SettingsError(f"prompt template {template!r} must hold exactly one '{{}}' for the label")
    return templates


def prompts_for(label: str, templates: Sequence[str]) -> list[str]:
    """The prompts of one label: each template with the label's name (an ``' [index]'`` suffix removed)."""
    return [template.format(base_label(label)) for template in templates]


# ---------------------------------------------------------------- runner


class ClipRunner:
    """Zero-shot classifier: image embedding against the prompt-ensembled text embedding of each label.

    Parameters
    ----------
    model : open_clip.CLIP
        In eval mode, on ``device``.
    tokenizer : callable
        open_clip tokenizer: list of str -> (N, L) int64 tensor.
    labels : sequence of str
    templates : sequence of str
    preprocessing : Preprocessing
        Its mean / std normalise the images.
    device : str
    batch_size : int
        Prompts encoded at a time.

    Attributes
    ----------
    labels : tuple of str
    templates : tuple of str
    text_features : torch.Tensor
        (C, D) float32, unit rows: the classifier weights.
    logit_scale : float
    module : open_clip.CLIP
    """

    runtime = RuntimeName.TORCH

    def __init__(
        self,
        model: Any,
        tokenizer: Any,
        labels: Sequence[str],
        templates: Sequence[str],
        preprocessing: Preprocessing,
        device: str = "cpu",
        batch_size: int = 256,
    ) -> None:
        self.module = model.eval().to(device)
        self.tokenizer = tokenizer
        self.labels = tuple(labels)
        self.templates = tuple(templates)
        self.preprocessing = preprocessing
        self.device = device
        self.logit_scale = float(model.logit_scale.detach().exp())
        self.text_features = self.encode_labels(self.labels, batch_size)

    def prompts(self, label: str) -> list[str]:
        """The prompts of ``label`` (one per template)."""
        return prompts_for(label, self.templates)

    def encode_text(self, texts: Sequence[str], batch_size: int = 256) -> Any:
        """(N,) texts -> (N, D) float32 unit-norm text embeddings."""
        import torch

        chunks = []
        with torch.inference_mode():
            for start in range(0, len(texts), batch_size):
                tokens = self.tokenizer(list(texts[start : start + batch_size])).to(self.device)
                chunks.append(torch.nn.functional.normalize(self.module.encode_text(tokens).float(), dim=-1))
        return torch.cat(chunks)

    def encode_labels(self, labels: Sequence[str], batch_size: int = 256) -> Any:
        """(C,) labels -> (C, D) float32: the mean of each label's prompt embeddings, normalised."""
        import torch

        texts = [prompt for label in labels for prompt in self.prompts(label)]
        features = self.encode_text(texts, batch_size).reshape(len(labels), len(self.templates), -1).mean(dim=1)
        return torch.nn.functional.normalize(features, dim=-1)

    def encode_images(self, images: NDArray[np.uint8]) -> Any:
        """(B, S, S, 3) uint8 -> (B, D) float32 unit-norm image embeddings."""
        import torch

        x = torch.from_numpy(self.preprocessing.normalise(images)).to(self.device)
        with torch.inference_mode():
            return torch.nn.functional.normalize(self.module.encode_image(x).float(), dim=-1)

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> (B, C) float32 softmax over the labels."""
        import torch

        logits = self.logit_scale * self.encode_images(images) @ self.text_features.T
        return torch.softmax(logits, dim=1).cpu().numpy()


# ---------------------------------------------------------------- building


def import_open_clip() -> Any:
    """``open_clip``, or a :class:`~viewvote._extras.MissingExtraError` naming the extra ``'clip'``."""
    return require("open_clip", "clip", "CLIP networks")


def weights_source(entry: ClipEntry) -> HfHubWeights:
    """Where open_clip gets the weights of ``entry``: its hub repository (safetensors preferred)."""
    return HfHubWeights(
        network=entry.name,
        repo_id=entry.repo_id,
        file_names=("open_clip_model.safetensors", "open_clip_pytorch_model.bin"),
        library="open_clip",
    )


def build_clip_model(entry: ClipEntry, weights_path: str | None = None, device: str = "cpu") -> Any:
    """The open_clip model of ``entry``: with the weights file ``weights_path``, random weights when None.

    Returns
    -------
    open_clip.CLIP
        In eval mode, on ``device``.
    """
    open_clip = import_open_clip()
    try:
        model = open_clip.create_model(
            entry.architecture,
            pretrained=weights_path,
            force_quick_gelu=entry.quick_gelu,
            device=device,
            require_pretrained=weights_path is not None,
        )
    except Exception as exc:  # unreadable file, or a state dict of another architecture
        if weights_path is None:
            raise
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        raise WeightsUnavailableError(f"{weights_path}: not open_clip weights of {entry.architecture} ({detail})") from exc
    return model.eval()


def _build(
    entry: ClipEntry,
    source: HfHubWeights,
    weights_path: str | None,
    *,
    labels: str | Sequence[str] | None = None,
    templates: Sequence[str] = DEFAULT_TEMPLATES,
    random_weights: bool = False,
    device: str | None = None,
    batch_size: int = 256,
) -> ClipRunner:
    """``NetworkSpec.build`` of a CLIP entry: a :class:`ClipRunner` over ``labels``."""
    check_weights_options(weights_path, random_weights, entry.name)
    names, templates = normalise_labels(labels), check_templates(templates)
    open_clip = import_open_clip()
    path = None if random_weights else resolve_weights(source, weights_path)
    device = device or default_device()
    model = build_clip_model(entry, None if path is None else str(path), device)
    return ClipRunner(
        model, open_clip.get_tokenizer(entry.architecture), names, templates, entry.preprocessing(), device, batch_size
    )


def spec_of(entry: ClipEntry) -> NetworkSpec:
    """The registry entry of ``entry`` (extra ``'clip'``; ImageNet-1k names unless labels are given)."""
    source = weights_source(entry)
    return NetworkSpec(
        name=entry.name,
        display_name=entry.display_name,
        source=f"open_clip {entry.architecture} ({entry.tag})",
        preprocessing=entry.preprocessing(),
        classes=IMAGENET_1K,
        num_params=entry.num_params,
        dataset=entry.dataset,
        weights=Weights(f"{entry.repo_id}:{entry.architecture}:{entry.tag}", source),
        build=partial(_build, entry, source),
        kind="zero-shot",
        extra="clip",
    )


register_networks(spec_of(entry) for entry in CLIP_MODELS)
