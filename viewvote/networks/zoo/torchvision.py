"""ImageNet-1k classifiers from torchvision, with torchvision's default (``DEFAULT``) weights.

Registry names are torchvision's own model names (``resnet50``, ``inception_v3``); the Keras
versions of the same architectures are meant to carry a ``keras_`` prefix. Each entry takes from
its weights enum (``torchvision.models.get_model_weights(name).DEFAULT``)

- the evaluation transform (``weights.transforms()``: resize, crop, interpolation, mean, std),
- the parameter count (``weights.meta['num_params']``) and class list (``meta['categories']``),
- the weights URL, whose file name is the ``weights_id`` and the name torchvision caches it under
  (``$TORCH_HOME/hub/checkpoints``).

Building constructs the architecture exactly as torchvision's builder does for pre-trained
weights (e.g. Inception-v3 with ``transform_input=True``), then loads the file found by
:func:`viewvote.networks.weights.resolve_weights`. ``get_network(name, random_weights=True)``
skips the weights (randomly initialised network, for tests and timing).
"""

from __future__ import annotations

import re
from functools import partial
from typing import Any

from ...errors import ViewvoteError
from ..labels import IMAGENET_1K, unique_labels
from ..preprocess import Preprocessing
from ..registry import register_networks
from ..spec import NetworkSpec
from ..weights import TorchHubWeights, Weights, check_weights_options, load_weights, resolve_weights

TORCHVISION_MODELS: dict[str, str] = {  # torchvision model name: display name (the paper's Table 1 spelling where it has one)
    "resnet50": "ResNet50",
    "resnet101": "ResNet101",
    "resnet152": "ResNet152",
    "vgg16": "VGG16",
    "vgg19": "VGG19",
    "mobilenet_v2": "MobileNetV2",
    "mobilenet_v3_large": "MobileNetV3-Large",
    "densenet121": "DenseNet121",
    "densenet169": "DenseNet169",
    "densenet201": "DenseNet201",
    "inception_v3": "InceptionV3",
    "efficientnet_b0": "EfficientNet-B0",
    "efficientnet_v2_s": "EfficientNetV2-S",
    "convnext_tiny": "ConvNeXt-Tiny",
    "vit_b_16": "ViT-B/16",
}

# Keyword arguments torchvision's builders set when they load pre-trained weights.
_PRETRAINED_KWARGS: dict[str, dict[str, Any]] = {
    # Google's weights expect inputs scaled to [-1, 1]; transform_input converts ImageNet-normalised input
    "inception_v3": {"transform_input": True, "aux_logits": True, "init_weights": False},
}

# Old DenseNet checkpoints name layers 'norm.1', 'conv.2'...; torchvision renames them on load.
_DENSENET_OLD_KEY = re.compile(r"^(.*denselayer\d+\.(?:norm|relu|conv))\.((?:[12])\.(?:weight|bias|running_mean|running_var))$")


def default_weights(name: str) -> Any:
    """torchvision's default weights enum member of model ``name`` (e.g. ``ResNet50_Weights.IMAGENET1K_V2``)."""
    from torchvision.models import get_model_weights

    return get_model_weights(name).DEFAULT


def preprocessing_of(weights: Any) -> Preprocessing:
    """Our :class:`Preprocessing` equal to ``weights.transforms()`` (torchvision's ``ImageClassification``).

    ``crop_pct`` is ``crop_size / resize_size``, so ``Preprocessing.resize_size`` gives back
    torchvision's resize size exactly (checked here).

    Raises
    ------
    ViewvoteError
        The transform cannot be expressed (non-square crop, unknown interpolation).
    """
    transform = weights.transforms()
    (resize,), (crop,) = transform.resize_size, transform.crop_size
    interpolation = transform.interpolation.value
    pre = Preprocessing(
        crop, crop_pct=crop / resize, interpolation=interpolation, mean=tuple(transform.mean), std=tuple(transform.std)
    )
    if pre.resize_size != resize:
        raise ViewvoteError(f"{weights}: resize {resize} is not reproduced by crop_pct {pre.crop_pct}")
    return pre


def rename_old_densenet_keys(state: dict[str, Any]) -> dict[str, Any]:
    """``...denselayer1.norm.1.weight`` -> ``...denselayer1.norm1.weight`` (as ``torchvision.models.densenet``)."""
    renamed = {}
    for key, value in state.items():
        match = _DENSENET_OLD_KEY.match(key)
        renamed[match.group(1) + match.group(2) if match else key] = value
    return renamed


def build_architecture(name: str, weights: Any) -> Any:
    """The torchvision architecture, configured as its builder does for ``weights``, randomly initialised.

    Returns
    -------
    torch.nn.Module
        Maps (B, 3, S, S) float32 to (B, C) logits in eval mode.
    """
    from torchvision.models import get_model

    kwargs: dict[str, Any] = {"num_classes": len(weights.meta["categories"]), **_PRETRAINED_KWARGS.get(name, {})}
    if name.startswith("vit_"):
        kwargs["image_size"] = weights.meta["min_size"][0]
    return get_model(name, weights=None, **kwargs)


def _build(name: str, weights: Any, source: TorchHubWeights, weights_path: str | None, *, random_weights: bool = False) -> Any:
    """``NetworkSpec.build`` of a torchvision entry: the module in eval mode, with its weights unless random."""
    check_weights_options(weights_path, random_weights, name)
    path = None if random_weights else resolve_weights(source, weights_path)  # fail before building
    model = build_architecture(name, weights)
    if path is not None:
        rename = rename_old_densenet_keys if name.startswith("densenet") else None
        load_weights(model, path, name, rename)
    return model.eval()


def spec_of(name: str, display_name: str) -> NetworkSpec:
    """The registry entry of torchvision model ``name``, from its default weights' metadata."""
    weights = default_weights(name)
    if unique_labels(weights.meta["categories"]) != IMAGENET_1K.labels:
        raise ViewvoteError(f"{weights}: its categories are not the imagenet-1k label set")
    source = TorchHubWeights(network=name, url=weights.url)
    return NetworkSpec(
        name=name,
        display_name=display_name,
        source="torchvision",
        preprocessing=preprocessing_of(weights),
        classes=IMAGENET_1K,
        num_params=int(weights.meta["num_params"]),
        dataset="ImageNet-1k",
        weights=Weights(source=source),
        build=partial(_build, name, weights, source),
    )


register_networks(spec_of(name, display_name) for name, display_name in TORCHVISION_MODELS.items())
