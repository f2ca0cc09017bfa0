"""timm classifiers, among them ImageNet-21k networks, with weights from the Hugging Face hub.

The paper also votes with an Inception network trained on about 21,000 ImageNet classes; no such
Inception ships with a maintained library, so ``resnetv2_50x1_bit.goog_in21k`` (Google's BiT-M
ResNet-50x1, 21843 ImageNet-21k classes) stands in for it, beside ConvNeXt-T on ImageNet-22k
(21841 classes) and two modern ImageNet-1k networks.

Registry names are timm's full ``architecture.tag`` names (the tag picks the weights), so they
never clash with the torchvision names. Each entry's preprocessing is timm's evaluation transform
(``timm.data.resolve_data_config`` / ``create_transform``) of that tag; its weights are the
``model.safetensors`` of the hub repository ``timm/<name>``, found by
:func:`viewvote.networks.weights.resolve_weights` (explicit file, hub cache, download).
``get_network(name, random_weights=True)`` builds the network randomly initialised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any

from ...errors import ViewvoteError
from ..labels import IMAGENET_1K, LabelSet
from ..preprocess import Preprocessing
from ..registry import register_networks
from ..spec import NetworkSpec
from ..weights import HfHubWeights, Weights, check_weights_options, load_weights, resolve_weights
from .imagenet21k import IMAGENET_21K, IMAGENET_22K


@dataclass(frozen=True)
class TimmEntry:
    """What the registry needs beyond timm's pretrained config.

    Attributes
    ----------
    display_name : str
    classes : LabelSet
    dataset : str
        Training data of the weights.
    num_params : int
        Parameter count (timm has no metadata for it; a test checks it against the built model).
    """

    display_name: str
    classes: LabelSet
    dataset: str
    num_params: int


TIMM_MODELS: dict[str, TimmEntry] = {
    "resnetv2_50x1_bit.goog_in21k": TimmEntry("BiT-M R50x1 (ImageNet-21k)", IMAGENET_21K, "ImageNet-21k", 68_256_659),
    "convnext_tiny.fb_in22k": TimmEntry("ConvNeXt-T (ImageNet-22k)", IMAGENET_22K, "ImageNet-22k", 44_615_857),
    "convnext_tiny.fb_in22k_ft_in1k": TimmEntry(
        "ConvNeXt-T (22k, fine-tuned 1k)", IMAGENET_1K, "ImageNet-22k, fine-tuned on ImageNet-1k", 28_589_128
    ),
    "deit_small_patch16_224.fb_in1k": TimmEntry("DeiT-S", IMAGENET_1K, "ImageNet-1k", 22_050_664),
}


def pretrained_cfg(name: str) -> dict[str, Any]:
    """timm's pretrained config of ``name`` (``'architecture.tag'``) as a dict."""
    from timm.models import get_pretrained_cfg

    cfg = get_pretrained_cfg(name)
    if cfg is None:
        raise ViewvoteError(f"timm has no pretrained config {name!r}")
    return cfg.to_dict()


def preprocessing_of(cfg: dict[str, Any]) -> Preprocessing:
    """Our :class:`Preprocessing` equal to timm's ``create_transform(**resolve_data_config(pretrained_cfg=cfg))``.

    timm resizes the shorter side to ``floor(size / crop_pct)``; ``crop_pct`` here is set to
    ``size / that``, so that ``Preprocessing.resize_size`` (which rounds) gives the same size.

    Raises
    ------
    ViewvoteError
        A crop mode other than ``'center'`` or a non-square input.
    """
    from timm.data import resolve_data_config

    config = resolve_data_config(pretrained_cfg=cfg)
    _, height, width = config["input_size"]
    if config.get("crop_mode", "center") != "center" or height != width:
        raise ViewvoteError(f"{cfg.get('architecture')}: only square centre crops are supported, got {config}")
    resize = math.floor(height / config["crop_pct"])
    pre = Preprocessing(
        height,
        crop_pct=height / resize,
        interpolation=config["interpolation"],
        mean=tuple(config["mean"]),
        std=tuple(config["std"]),
    )
    if pre.resize_size != resize:
        raise ViewvoteError(f"{cfg.get('architecture')}: resize {resize} is not reproduced by crop_pct {pre.crop_pct}")
    return pre


def hub_source(name: str, cfg: dict[str, Any]) -> HfHubWeights:
    """Where timm's ``pretrained=True`` gets the weights of ``name``: its hub repository."""
    hub_id = cfg.get("hf_hub_id")
    if not hub_id:
        raise ViewvoteError(f"{name}: timm has no Hugging Face hub weights for it")
    repo_id, _, revision = hub_id.partition("@")
    file_names = (cfg["hf_hub_filename"],) if cfg.get("hf_hub_filename") else ("model.safetensors", "pytorch_model.bin")
    return HfHubWeights(network=name, repo_id=repo_id, file_names=file_names, revision=revision or None)


def _build(name: str, source: HfHubWeights, weights_path: str | None, *, random_weights: bool = False) -> Any:
    """``NetworkSpec.build`` of a timm entry: the module in eval mode, with its weights unless random.

    Returns
    -------
    torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits.
    """
    import timm

    check_weights_options(weights_path, random_weights, name)
    path = None if random_weights else resolve_weights(source, weights_path)  # fail before building
    model = timm.create_model(name, pretrained=False)
    if path is not None:
        load_weights(model, path, name)
    return model.eval()


def spec_of(name: str, entry: TimmEntry) -> NetworkSpec:
    """The registry entry of timm model ``name`` (``'architecture.tag'``), from its pretrained config."""
    cfg = pretrained_cfg(name)
    if cfg["num_classes"] != len(entry.classes.labels):
        raise ViewvoteError(f"{name}: {cfg['num_classes']} classes, but {entry.classes.name} has {len(entry.classes.labels)}")
    source = hub_source(name, cfg)
    return NetworkSpec(
        name=name,
        display_name=entry.display_name,
        source="timm",
        preprocessing=preprocessing_of(cfg),
        classes=entry.classes,
        num_params=entry.num_params,
        dataset=entry.dataset,
        weights=Weights(source.repo_id, source),
        build=partial(_build, name, source),
    )


register_networks(spec_of(name, entry) for name, entry in TIMM_MODELS.items())
