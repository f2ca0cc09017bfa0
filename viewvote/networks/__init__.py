"""Pre-trained 2D networks: the registry, preprocessing and label sets."""

from .labels import get_labels, imagenet_1k_labels, resolve_target
from .preprocess import Preprocessing
from .registry import Network, NetworkSpec, describe, get_network, get_network_spec, list_networks, register_network
from .runners import Runner, TorchRunner

__all__ = ["Network", "NetworkSpec", "Preprocessing", "Runner", "TorchRunner", "describe", "get_labels", "get_network", "get_network_spec",
           "imagenet_1k_labels", "list_networks", "register_network", "resolve_target"]
