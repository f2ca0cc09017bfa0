"""The paper's Keras networks (Keras 3 on torch): every entry builds, Keras's preprocessing, weights resolution.

No Keras ImageNet weights can be had offline, so the networks are built with random weights
(``random_weights=True``, Keras ``weights=None``); the loading path is tested with weight files
the tests write in Keras's own formats.
"""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

from viewvote import SettingsError, ViewvoteError, WeightsUnavailableError, get_network, list_networks
from viewvote._extras import available
from viewvote.networks import get_network_spec, imagenet_1k_labels
from viewvote.networks.zoo import keras as keras_zoo
from viewvote.networks.zoo.keras import KERAS_NETWORKS, keras_preprocess

if not available("keras"):
    pytest.skip("the keras extra is not installed: pip install 'viewvote[keras]'", allow_module_level=True)

# keras's torch backend converts tensors with np.array(x) (numpy 2 copy-keyword notice)
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept a copy keyword:DeprecationWarning")

PAPER_NAMES = {
    "Xception",
    "VGG16",
    "VGG19",
    "ResNet50",
    "ResNet101",
    "ResNet152",
    "ResNet50V2",
    "ResNet101V2",
    "ResNet152V2",
    "InceptionV3",
    "InceptionResNetV2",
    "MobileNet",
    "MobileNetV2",
    "DenseNet121",
    "DenseNet169",
    "DenseNet201",
    "NASNetMobile",
    "NASNetLarge",
}
SLOW = {"VGG16", "VGG19", "NASNetLarge", "InceptionResNetV2", "ResNet152", "ResNet152V2", "DenseNet201"}
ENTRIES = {e.application: e for e in KERAS_NETWORKS}


@pytest.fixture(scope="module")
def keras():
    return keras_zoo.import_keras()


@pytest.fixture(scope="module")
def mobilenet(keras):
    """keras_mobilenet with random weights (the smallest 'tf'-mode network)."""
    return get_network("keras_mobilenet", random_weights=True)


def _square(image: np.ndarray) -> np.ndarray:
    side = min(image.shape[:2])
    return np.ascontiguousarray(image[:side, :side])


def test_registry_lists_every_paper_network_with_keras_metadata():
    names = {n for n in list_networks() if n.startswith("keras_")}
    assert names == {"keras_" + a.lower() for a in PAPER_NAMES}
    for entry in KERAS_NETWORKS:
        spec = get_network_spec(entry.name)
        assert spec.display_name in PAPER_NAMES and spec.display_name == entry.application
        assert spec.extra == "keras" and spec.kind == "classifier" and spec.label_set == "imagenet-1k"
        assert spec.input_size == (
            299
            if entry.application in {"Xception", "InceptionV3", "InceptionResNetV2"}
            else 331
            if entry.application == "NASNetLarge"
            else 224
        )
        assert spec.weights_id == entry.weights.weights_file and entry.weights.weights_file.endswith(".h5")
        assert spec.preprocessing.crop_pct == 1.0 and spec.preprocessing.interpolation == "nearest"
        assert spec.num_classes == len(spec.labels) == 1000
    assert get_network_spec("keras_resnet50").weights_id == "resnet50_weights_tf_dim_ordering_tf_kernels.h5"


def _string_constants(module: str) -> set[str]:
    import ast
    import inspect

    source = inspect.getsource(importlib.import_module(f"keras.src.applications.{module}"))
    return {n.value for n in ast.walk(ast.parse(source)) if isinstance(n, ast.Constant) and isinstance(n.value, str)}


def test_weights_table_matches_keras_sources(keras):
    for entry in KERAS_NETWORKS:
        strings = _string_constants(entry.module) | (_string_constants("resnet") if entry.module == "resnet_v2" else set())
        folder = entry.weights.url.rsplit("/", 1)[0] + "/"
        assert entry.weights.url in strings or folder in strings, entry.weights.url
        assert entry.weights.file_hash is None or entry.weights.file_hash in strings, entry.application
    assert {e.application for e in KERAS_NETWORKS if e.weights.file_hash is None} == {"MobileNet", "MobileNetV2"}


@pytest.mark.parametrize("application", ["MobileNet", "ResNet50V2", "NASNetMobile"])
def test_keras_itself_fetches_the_file_the_table_names(keras, monkeypatch, application):
    """keras.applications(weights='imagenet') asks get_file for our cache name, URL and hash."""
    from keras.src.utils import file_utils

    asked = {}

    def get_file(fname, origin, **kwargs):
        asked.update(fname=fname, origin=origin, file_hash=kwargs.get("file_hash"), subdir=kwargs.get("cache_subdir"))
        raise InterruptedError

    monkeypatch.setattr(file_utils, "get_file", get_file)
    entry = ENTRIES[application]
    with pytest.raises(InterruptedError):
        getattr(keras.applications, application)(weights="imagenet", classifier_activation=None)
    weights = entry.weights
    assert asked == {"fname": weights.weights_file, "origin": weights.url, "file_hash": weights.file_hash, "subdir": "models"}


def test_keras_labels_are_torchvisions_imagenet_order():
    # Keras's imagenet_class_index.json is sorted by WordNet id, as torchvision's list. Keras names
    # 134 and 517 both "crane" (bird, machine) and 638 and 639 both "maillot"; torchvision
    # disambiguates exactly those indices.
    from torchvision.models._meta import _IMAGENET_CATEGORIES as names

    assert get_network_spec("keras_resnet50").labels == imagenet_1k_labels()
    assert names[0] == "tench" and names[999] == "toilet tissue"
    assert (names[134], names[517]) == ("crane bird", "crane")
    assert names[638].startswith("maillot") and names[639].startswith("maillot")


@pytest.mark.parametrize(
    "application", [pytest.param(a, marks=pytest.mark.slow) if a in SLOW else a for a in sorted(PAPER_NAMES)]
)
def test_every_entry_builds_and_maps_an_image_to_1000_classes(keras, photos, application):
    entry = ENTRIES[application]
    net = get_network(entry.name, random_weights=True)
    assert net.runtime == "keras" and net.module.input_shape == (None, entry.input_size, entry.input_size, 3)
    assert net.module.count_params() == entry.num_params == net.spec.num_params
    p = net.predict_proba([photos["chelsea"]], batch_size=1)
    assert p.shape == (1, 1000) and p.dtype == np.float32 and np.isfinite(p).all()
    np.testing.assert_allclose(p.sum(axis=1), 1, atol=1e-4)


@pytest.mark.parametrize("module", sorted({e.module for e in KERAS_NETWORKS}))
def test_preprocessing_equals_keras_preprocess_input_on_a_photo(keras, photos, module):
    entry = next(e for e in KERAS_NETWORKS if e.module == module)
    images = get_network_spec(entry.name).preprocessing.crop_batch([photos["chelsea"], photos["coffee"]])
    theirs = importlib.import_module(f"keras.applications.{module}").preprocess_input(images.astype(np.float32))
    ours = keras_zoo.KerasRunner(None, entry.mode).preprocess(images)
    assert ours.shape == (2, entry.input_size, entry.input_size, 3) and ours.dtype == np.float32
    np.testing.assert_array_equal(ours, np.asarray(theirs))


def test_the_three_modes_differ_as_documented(photos):
    image = photos["coffee"][None, :8, :8]
    x = image.astype(np.float32)
    np.testing.assert_allclose(keras_preprocess(image, "tf"), x / 127.5 - 1, atol=1e-6)
    np.testing.assert_allclose(keras_preprocess(image, "caffe"), x[..., ::-1] - [103.939, 116.779, 123.68], atol=1e-4)
    np.testing.assert_allclose(
        keras_preprocess(image, "torch"), (x / 255 - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225], atol=1e-5
    )
    with pytest.raises(ValueError, match="mode"):
        keras_preprocess(image, "bgr")


def test_spec_mean_std_describe_the_runner_normalisation(photos):
    """Preprocessing.normalise (RGB, NCHW) gives the runner's values for every mode, up to caffe's BGR order."""
    for mode, module in (("tf", "keras_xception"), ("torch", "keras_densenet121"), ("caffe", "keras_vgg16")):
        pre = get_network_spec(module).preprocessing
        image = pre.crop_batch([photos["chelsea"]])
        ours = keras_preprocess(image, mode)
        if mode == "caffe":
            ours = ours[..., ::-1]
        np.testing.assert_allclose(pre.normalise(image).transpose(0, 2, 3, 1), ours, atol=2e-4)


def test_resize_equals_keras_load_img_on_a_square_photo(keras, photos, tmp_path):
    from PIL import Image

    square = _square(photos["chelsea"])  # 300 x 300
    path = tmp_path / "square.png"
    Image.fromarray(square).save(path)
    for name in ("keras_resnet50", "keras_inceptionv3", "keras_nasnetlarge"):
        pre = get_network_spec(name).preprocessing
        size = pre.input_size
        theirs = np.asarray(keras.utils.load_img(path, target_size=(size, size)))
        np.testing.assert_array_equal(pre.crop_batch([square])[0], theirs)


def test_softmax_of_logits_equals_keras_softmax_head(keras, mobilenet, photos):
    head = keras.applications.MobileNet(weights=None)  # classifier_activation='softmax'
    head.set_weights(mobilenet.module.get_weights())
    image = get_network_spec("keras_mobilenet").preprocessing.crop_batch([photos["coffee"]])
    theirs = np.asarray(head.predict(keras_preprocess(image, "tf"), verbose=0))
    np.testing.assert_allclose(mobilenet.runner.predict(image), theirs, atol=1e-6)


def test_batching_does_not_change_probabilities(mobilenet, photos):
    images = [photos["chelsea"], photos["coffee"]] * 2
    np.testing.assert_allclose(
        mobilenet.predict_proba(images, batch_size=1), mobilenet.predict_proba(images, batch_size=3), atol=1e-5
    )


def _write_keras_cache_file(model, path) -> None:
    """Write ``model``'s weights as the legacy .h5 that keras.applications downloads."""
    import h5py
    from keras.src.legacy.saving import legacy_h5_format

    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        legacy_h5_format.save_weights_to_hdf5_group(f, model)


def test_weights_from_keras_cache_offline(mobilenet, photos, tmp_path, monkeypatch):
    monkeypatch.setenv("KERAS_HOME", str(tmp_path))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    spec = get_network_spec("keras_mobilenet")
    assert spec.availability() == "missing (offline): mobilenet_1_0_224_tf.h5"
    _write_keras_cache_file(mobilenet.module, tmp_path / "models" / "mobilenet_1_0_224_tf.h5")
    assert spec.availability() == "present"
    cached = get_network("keras_mobilenet")
    np.testing.assert_allclose(cached.predict_proba([photos["coffee"]]), mobilenet.predict_proba([photos["coffee"]]), atol=1e-6)


def test_explicit_weights_file(mobilenet, photos, tmp_path):
    path = tmp_path / "copy.weights.h5"
    mobilenet.module.save_weights(path)
    copy = get_network("keras_mobilenet", weights=path)
    np.testing.assert_allclose(copy.predict_proba([photos["chelsea"]]), mobilenet.predict_proba([photos["chelsea"]]), atol=1e-6)
    with pytest.raises(SettingsError, match="not both"):
        get_network("keras_mobilenet", weights=path, random_weights=True)


def test_foreign_and_missing_weight_files_fail_in_one_line(keras, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(WeightsUnavailableError, match=r"bad\.h5: not Keras weights of MobileNet") as info:
        get_network("keras_mobilenet", weights=bad)
    assert "\n" not in str(info.value)
    with pytest.raises(WeightsUnavailableError, match="weights file not found"):
        get_network("keras_mobilenet", weights=tmp_path / "absent.h5")


def test_offline_missing_weights_error_names_file_and_folder(keras, tmp_path, monkeypatch):
    monkeypatch.setenv("KERAS_HOME", str(tmp_path / "keras_home"))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    with pytest.raises(WeightsUnavailableError) as info:
        get_network("keras_resnet50")
    message = str(info.value)
    assert "\n" not in message
    assert "resnet50_weights_tf_dim_ordering_tf_kernels.h5" in message
    assert str(tmp_path / "keras_home" / "models") in message and "VIEWVOTE_OFFLINE=1" in message


def test_keras_with_another_backend_is_refused(keras, monkeypatch):
    monkeypatch.setattr(keras.backend, "backend", lambda: "jax")
    with pytest.raises(ViewvoteError, match="already imported with the 'jax' backend"):
        keras_zoo.import_keras()


def test_keras_backend_variable_for_another_backend_is_refused(monkeypatch):
    monkeypatch.delitem(sys.modules, "keras", raising=False)  # as if keras were not imported yet
    monkeypatch.setenv("KERAS_BACKEND", "tensorflow")
    with pytest.raises(ViewvoteError, match="KERAS_BACKEND='tensorflow'"):
        keras_zoo.import_keras()


def test_missing_extra_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "keras", None)  # importlib.util.find_spec -> None: not installed
    assert get_network_spec("keras_vgg16").availability() == "needs extra: pip install 'viewvote[keras]'"
    with pytest.raises(ViewvoteError, match=r"pip install 'viewvote\[keras\]'"):
        get_network("keras_vgg16", random_weights=True)
