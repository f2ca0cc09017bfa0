"""The paper's Keras ImageNet networks, through Keras 3 ``keras.applications`` on the torch backend.

The paper classified its renders with ``keras.applications``; building the same models with the
same ``.h5`` files gives exact weight parity. Keras 3 runs them on PyTorch
(``KERAS_BACKEND=torch``), so no TensorFlow is needed: the Keras model *is* a ``torch.nn.Module``.
Install with ``pip install 'viewvote[keras]'``.

Registry names are ``keras_`` + the lower-case Keras name (``keras_resnet50``, ``keras_nasnetlarge``);
the display names are the paper's (Table 1). The torchvision ports of some of these architectures
are registered under plain names by ``zoo.torchvision``.

Preprocessing
-------------
Each family has its own ``keras.applications.<module>.preprocess_input`` mode, re-implemented
in numpy by :func:`keras_preprocess` (the tests check it equals Keras's):

- ``'caffe'`` (VGG16/19, ResNet50/101/152): RGB -> BGR, then subtract the ImageNet BGR mean
  ``(103.939, 116.779, 123.68)``, no scaling;
- ``'tf'`` (Xception, Inception*, MobileNet*, ResNet*V2, NASNet*): ``x / 127.5 - 1``;
- ``'torch'`` (DenseNet*): ``x / 255``, then ImageNet mean / std.

Resize policy: the paper's tool loaded images with ``keras.utils.load_img(path, target_size=(S, S))``,
which resizes with **nearest** neighbour (its default) and no crop. The specs here use
``Preprocessing(S, crop_pct=1.0, interpolation='nearest')``: views rendered at the input size (the
normal case) reach the network untouched, and a square image of another size is resized exactly as
``load_img`` resizes it (tested). A non-square photo is resized on its shorter side and centre
cropped, where ``load_img`` would squash it.

Output: the models are built with ``classifier_activation=None`` (logits; the ImageNet weights
load the same way) and the runner applies a float32 softmax, which equals Keras's softmax head.

Weights
-------
:func:`viewvote.networks.weights.resolve_weights` with a :class:`KerasWeights` source: an explicit
file (``get_network(name, weights=PATH)``: a Keras ``.h5`` as Keras caches them, or a
``.weights.h5``), else the file in Keras's own cache ``$KERAS_HOME/models/`` (default
``~/.keras/models/``, e.g. ``resnet50_weights_tf_dim_ordering_tf_kernels.h5``), else a download
with ``keras.utils.get_file`` (MD5-checked where Keras has a hash). Offline (``VIEWVOTE_OFFLINE=1``,
or the host does not answer) a one-line :class:`~viewvote.errors.WeightsUnavailableError` names the
file and the folder. ``viewvote networks fetch keras_resnet50`` downloads it on a connected machine.
``get_network(name, random_weights=True)`` builds with random weights (``weights=None``; tests).

Labels: ``'imagenet-1k'``. Keras's ``imagenet_class_index.json`` (downloaded at run time, not
shipped in the keras package) lists the 1000 WordNet synsets in sorted-wnid order, the order of
torchvision's names too; both repeat "crane" at 134 / 517 and "maillot" at 638 / 639 (checked in
the tests against torchvision's list).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import SettingsError, WeightsUnavailableError
from ..keras_backend import import_keras
from ..labels import IMAGENET_1K
from ..preprocess import Preprocessing
from ..registry import register_networks
from ..spec import NetworkSpec
from ..weights import Weights, WeightsSource, check_weights_options, resolve_weights

#: ``keras.applications.imagenet_utils`` constants, per mode.
CAFFE_MEAN_BGR = (103.939, 116.779, 123.68)
TORCH_MEAN = (0.485, 0.456, 0.406)
TORCH_STD = (0.229, 0.224, 0.225)


# ---------------------------------------------------------------- weights


def keras_models_dir() -> Path:
    """Keras's weights cache: ``$KERAS_HOME/models`` (default ``~/.keras/models``), read from the environment now."""
    return Path(os.environ.get("KERAS_HOME") or os.path.join("~", ".keras")).expanduser() / "models"


@dataclass(frozen=True)
class KerasWeights(WeightsSource):
    """Weights that ``keras.applications`` downloads with ``keras.utils.get_file`` into its cache.

    Parameters
    ----------
    network : str
        Registry name, for messages.
    url : str
        Download URL.
    weights_file : str
        Name of the file in the cache (not always the URL's: ``NASNet-large.h5`` -> ``nasnet_large.h5``).
    file_hash : str or None
        MD5 that Keras checks after a download.
    """

    network: str
    url: str
    weights_file: str
    file_hash: str | None = None

    @property
    def file_name(self) -> str:
        return self.weights_file

    def cache_dir(self) -> Path:
        return keras_models_dir()

    def cached_file(self) -> Path | None:
        """The file in ``$KERAS_HOME/models``, or in ``/tmp/.keras/models`` where Keras falls back
        when ``$KERAS_HOME`` is not writable."""
        for folder in (self.cache_dir(), Path("/tmp/.keras/models")):
            path = folder / self.file_name
            if path.is_file():
                return path
        return None

    def download(self) -> Path:
        keras = import_keras()
        try:
            path = keras.utils.get_file(
                self.file_name,
                self.url,
                cache_subdir="models",
                cache_dir=os.fspath(self.cache_dir().parent),
                file_hash=self.file_hash,
            )
        except Exception as exc:  # URL fetch failure, hash mismatch, file system
            raise self.unavailable(f"download failed: {type(exc).__name__}: {exc}") from exc
        return Path(path)

    def where_to_copy(self) -> str:
        return "copy it there (keras.applications puts it there itself)"


@dataclass(frozen=True)
class KerasEntry:
    """One ``keras.applications`` network.

    Attributes
    ----------
    application : str
        Constructor in ``keras.applications`` (``'ResNet50'``); also the display name.
    module : str
        Its module in ``keras.applications`` (``'resnet'``), whose ``preprocess_input`` it uses.
    mode : {'caffe', 'tf', 'torch'}
        The module's ``preprocess_input`` mode.
    input_size : int
    num_params : int
    weights : KerasWeights
        Its ImageNet weights: the file Keras caches in ``$KERAS_HOME/models/``, where Keras
        downloads it from and Keras's MD5 of it (checked on download), where Keras has one.
    """

    application: str
    module: str
    mode: str
    input_size: int
    num_params: int
    weights: KerasWeights

    @property
    def name(self) -> str:
        return registry_name(self.application)


def registry_name(application: str) -> str:
    """The registry name of a ``keras.applications`` constructor: ``'ResNet50'`` -> ``'keras_resnet50'``."""
    return "keras_" + application.lower()


_BASE = "https://storage.googleapis.com/tensorflow/keras-applications/"
_T = "_weights_tf_dim_ordering_tf_kernels.h5"


def _entry(
    application: str,
    module: str,
    mode: str,
    size: int,
    params: int,
    file: str,
    folder: str,
    file_hash: str | None = None,
    remote: str | None = None,
) -> KerasEntry:
    weights = KerasWeights(registry_name(application), f"{_BASE}{folder}/{remote or file}", file, file_hash)
    return KerasEntry(application, module, mode, size, params, weights)


KERAS_NETWORKS: tuple[KerasEntry, ...] = (
    _entry("Xception", "xception", "tf", 299, 22_910_480, "xception" + _T, "xception", "0a58e3b7378bc2990ea3b43d5981f1f6"),
    _entry("VGG16", "vgg16", "caffe", 224, 138_357_544, "vgg16" + _T, "vgg16", "64373286793e3c8b2b4e3219cbf3544b"),
    _entry("VGG19", "vgg19", "caffe", 224, 143_667_240, "vgg19" + _T, "vgg19", "cbe5617147190e668d6c5d5026f83318"),
    _entry("ResNet50", "resnet", "caffe", 224, 25_636_712, "resnet50" + _T, "resnet", "2cb95161c43110f7111970584f804107"),
    _entry("ResNet101", "resnet", "caffe", 224, 44_707_176, "resnet101" + _T, "resnet", "f1aeb4b969a6efcfb50fad2f0c20cfc5"),
    _entry("ResNet152", "resnet", "caffe", 224, 60_419_944, "resnet152" + _T, "resnet", "100835be76be38e30d865e96f2aaae62"),
    _entry("ResNet50V2", "resnet_v2", "tf", 224, 25_613_800, "resnet50v2" + _T, "resnet", "3ef43a0b657b3be2300d5770ece849e0"),
    _entry("ResNet101V2", "resnet_v2", "tf", 224, 44_675_560, "resnet101v2" + _T, "resnet", "6343647c601c52e1368623803854d971"),
    _entry("ResNet152V2", "resnet_v2", "tf", 224, 60_380_648, "resnet152v2" + _T, "resnet", "a49b44d1979771252814e80f8ec446f9"),
    _entry(
        "InceptionV3",
        "inception_v3",
        "tf",
        299,
        23_851_784,
        "inception_v3" + _T,
        "inception_v3",
        "9a0d58056eeedaa3f26cb7ebd46da564",
    ),
    _entry(
        "InceptionResNetV2",
        "inception_resnet_v2",
        "tf",
        299,
        55_873_736,
        "inception_resnet_v2" + _T,
        "inception_resnet_v2",
        "e693bd0210a403b3192acc6073ad2e96",
    ),
    _entry("MobileNet", "mobilenet", "tf", 224, 4_253_864, "mobilenet_1_0_224_tf.h5", "mobilenet"),
    _entry("MobileNetV2", "mobilenet_v2", "tf", 224, 3_538_984, "mobilenet_v2" + _T[:-3] + "_1.0_224.h5", "mobilenet_v2"),
    _entry(
        "DenseNet121", "densenet", "torch", 224, 8_062_504, "densenet121" + _T, "densenet", "9d60b8095a5708f2dcce2bca79d332c7"
    ),
    _entry(
        "DenseNet169", "densenet", "torch", 224, 14_307_880, "densenet169" + _T, "densenet", "d699b8f76981ab1b30698df4c175e90b"
    ),
    _entry(
        "DenseNet201", "densenet", "torch", 224, 20_242_984, "densenet201" + _T, "densenet", "1ceb130c1ea1b78c3bf6114dbdfd8807"
    ),
    _entry(
        "NASNetMobile",
        "nasnet",
        "tf",
        224,
        5_326_716,
        "nasnet_mobile.h5",
        "nasnet",
        "020fb642bf7360b370c678b08e0adf61",
        remote="NASNet-mobile.h5",
    ),
    _entry(
        "NASNetLarge",
        "nasnet",
        "tf",
        331,
        88_949_818,
        "nasnet_large.h5",
        "nasnet",
        "11577c9a518f0070763c2b964a382f17",
        remote="NASNet-large.h5",
    ),
)


def keras_preprocess(images: NDArray[np.uint8], mode: str) -> NDArray[np.float32]:
    """``keras.applications.imagenet_utils.preprocess_input`` in numpy, channels last.

    Parameters
    ----------
    images : (B, S, S, 3) uint8
        RGB images.
    mode : {'caffe', 'tf', 'torch'}

    Returns
    -------
    (B, S, S, 3) float32
        BGR for ``'caffe'``, RGB otherwise.
    """
    x = images.astype(np.float32)
    if mode == "tf":
        x /= np.float32(127.5)
        x -= np.float32(1.0)
        return x
    if mode == "torch":
        x /= np.float32(255.0)
        x -= np.asarray(TORCH_MEAN, np.float32)
        x /= np.asarray(TORCH_STD, np.float32)
        return x
    if mode == "caffe":
        x = np.ascontiguousarray(x[..., ::-1])
        x -= np.asarray(CAFFE_MEAN_BGR, np.float32)
        return x
    raise SettingsError(f"unknown Keras preprocessing mode {mode!r}; use 'caffe', 'tf' or 'torch'")


def spec_preprocessing(entry: KerasEntry) -> Preprocessing:
    """The resize policy and the per-mode normalisation written as [0, 1] RGB mean / std.

    The runner normalises with :func:`keras_preprocess`; the mean / std here describe the same
    values per RGB channel (``'caffe'``: ``x - mean`` in 0-255 units, i.e. mean / 255 and
    std 1 / 255; its BGR order is not expressible and is applied by the runner).
    """
    if entry.mode == "tf":
        mean, std = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)
    elif entry.mode == "torch":
        mean, std = TORCH_MEAN, TORCH_STD
    else:
        bgr = CAFFE_MEAN_BGR
        mean, std = (bgr[2] / 255, bgr[1] / 255, bgr[0] / 255), (1 / 255,) * 3
    return Preprocessing(entry.input_size, crop_pct=1.0, interpolation="nearest", mean=mean, std=std)


def load_keras_weights(model: Any, path: str | os.PathLike[str], entry: KerasEntry) -> Any:
    """``model.load_weights(path)``, with a one-line error for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise WeightsUnavailableError(f"{path}: weights file not found")
    try:
        model.load_weights(os.fspath(path))
    except Exception as exc:  # keras raises ValueError, OSError, KeyError... for foreign files
        detail = " ".join(f"{type(exc).__name__}: {exc}".split())[:300]
        raise WeightsUnavailableError(f"{path}: not Keras weights of {entry.application} ({detail})") from exc
    return model


def build_keras_model(entry: KerasEntry, weights_path: str | None = None, random_weights: bool = False) -> Any:
    """The Keras model of ``entry`` with logits out, and its weights unless ``random_weights``.

    Parameters
    ----------
    entry : KerasEntry
    weights_path : str, optional
        A Keras weights file (``.h5`` as Keras caches them, or ``.weights.h5``) to use instead.
    random_weights : bool
        Build with ``weights=None``: nothing is read or downloaded.

    Returns
    -------
    keras.Model
        Maps (B, S, S, 3) float32 (preprocessed) to (B, 1000) logits; a ``torch.nn.Module``.

    Raises
    ------
    WeightsUnavailableError
        The weights are neither given, cached nor downloadable (one line naming the file and folder).
    """
    check_weights_options(weights_path, random_weights, entry.name)
    keras = import_keras()
    path = None if random_weights else resolve_weights(entry.weights, weights_path)
    model = getattr(keras.applications, entry.application)(weights=None, classifier_activation=None)
    if path is not None:
        load_keras_weights(model, path, entry)
    return model


# ---------------------------------------------------------------- runner


class KerasRunner:
    """Runs a Keras 3 (torch backend) ImageNet model: Keras preprocessing, logits, softmax.

    Parameters
    ----------
    model : keras.Model
        Built with ``classifier_activation=None``; maps (B, S, S, 3) float32 to (B, C) logits.
    mode : {'caffe', 'tf', 'torch'}
        Its family's ``preprocess_input`` mode.

    Attributes
    ----------
    module : keras.Model
        The model (a ``torch.nn.Module`` on this backend).
    runtime : str
        ``'keras'``.
    """

    runtime = "keras"

    def __init__(self, model: Any, mode: str) -> None:
        self.module = model
        self.mode = mode

    def preprocess(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> (B, S, S, 3) float32 as the family's ``preprocess_input``."""
        return keras_preprocess(images, self.mode)

    def predict(self, images: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(B, S, S, 3) uint8 RGB -> (B, 1000) float32 softmax probabilities."""
        import keras
        import torch

        x = keras.ops.convert_to_tensor(self.preprocess(images))
        with torch.no_grad():
            logits = self.module(x, training=False)
        return torch.softmax(logits.float(), dim=1).cpu().numpy()


def _build(entry: KerasEntry, weights_path: str | None, *, random_weights: bool = False) -> KerasRunner:
    """``NetworkSpec.build`` of a Keras entry: a :class:`KerasRunner`; ``random_weights=True`` skips the weights."""
    return KerasRunner(build_keras_model(entry, weights_path, random_weights), entry.mode)


def spec_of(entry: KerasEntry) -> NetworkSpec:
    """The registry entry of ``entry`` (extra ``'keras'``)."""
    return NetworkSpec(
        name=entry.name,
        display_name=entry.application,
        source=f"keras.applications.{entry.module}",
        preprocessing=spec_preprocessing(entry),
        classes=IMAGENET_1K,
        num_params=entry.num_params,
        dataset="ImageNet-1k",
        weights=Weights(source=entry.weights),
        build=partial(_build, entry),
        extra="keras",
    )


register_networks(spec_of(entry) for entry in KERAS_NETWORKS)
