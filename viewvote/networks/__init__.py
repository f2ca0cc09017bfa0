"""Pre-trained 2D networks: the registry, preprocessing, weights and label sets."""

from .labels import IMAGENET_1K, LabelSet, imagenet_1k_labels
from .preprocess import Preprocessing
from .registry import (
    Network,
    describe,
    display_name,
    fetch,
    get_labels,
    get_network,
    get_network_spec,
    list_networks,
    register_network,
    resolve_target,
)
from .runners import Runner, TorchRunner
from .spec import NetworkSpec
from .weights import Weights

__all__ = [
    "IMAGENET_1K",
    "LabelSet",
    "Network",
    "NetworkSpec",
    "Preprocessing",
    "Runner",
    "TorchRunner",
    "Weights",
    "describe",
    "display_name",
    "fetch",
    "get_labels",
    "get_network",
    "get_network_spec",
    "imagenet_1k_labels",
    "list_networks",
    "register_network",
    "resolve_target",
]
