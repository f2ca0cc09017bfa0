"""Pre-trained 2D networks: the registry, preprocessing, weights and label sets."""

from .cards import CardError, ModelCard, load_card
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
from .user_networks import add_network, config_dir, registered_cards, remove_network
from .weights import Weights

__all__ = [
    "IMAGENET_1K",
    "CardError",
    "LabelSet",
    "ModelCard",
    "Network",
    "NetworkSpec",
    "Preprocessing",
    "Runner",
    "TorchRunner",
    "Weights",
    "add_network",
    "config_dir",
    "describe",
    "display_name",
    "fetch",
    "get_labels",
    "get_network",
    "get_network_spec",
    "imagenet_1k_labels",
    "list_networks",
    "load_card",
    "register_network",
    "registered_cards",
    "remove_network",
    "resolve_target",
]
