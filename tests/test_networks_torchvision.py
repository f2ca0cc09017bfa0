"""The torchvision zoo: metadata from the weights enums, exact preprocessing, builds, and loading as torchvision does."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from torchvision.models import get_model, get_model_weights

from viewvote import get_network
from viewvote.networks import get_network_spec, imagenet_1k_labels, list_networks
from viewvote.networks.zoo.torchvision import TORCHVISION_MODELS

NAMES = list(TORCHVISION_MODELS)
REQUIRED = {
    "resnet50",
    "resnet101",
    "resnet152",
    "vgg16",
    "vgg19",
    "mobilenet_v2",
    "mobilenet_v3_large",
    "densenet121",
    "densenet169",
    "densenet201",
    "inception_v3",
    "efficientnet_b0",
    "efficientnet_v2_s",
    "convnext_tiny",
    "vit_b_16",
}


@pytest.fixture(autouse=True)
def isolated_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")


def test_registers_the_zoo_with_its_weights_metadata():
    assert REQUIRED <= set(NAMES) <= set(list_networks())
    for name in NAMES:
        spec, weights = get_network_spec(name), get_model_weights(name).DEFAULT
        assert spec.source == "torchvision" and spec.label_set == "imagenet-1k" and spec.dataset == "ImageNet-1k"
        assert spec.num_classes == len(spec.labels) == 1000 and spec.labels == imagenet_1k_labels()
        assert spec.num_params == weights.meta["num_params"]
        assert spec.weights_id == weights.url.rsplit("/", 1)[1] and re.fullmatch(r"[\w.]+-[0-9a-f]{8}\.pth", spec.weights_id)
        assert f"viewvote networks fetch {name}" in spec.weights_hint
    displays = {n: get_network_spec(n).display_name for n in ("resnet50", "vgg16", "densenet121", "inception_v3", "mobilenet_v2")}
    assert displays == {
        "resnet50": "ResNet50",
        "vgg16": "VGG16",
        "densenet121": "DenseNet121",
        "inception_v3": "InceptionV3",
        "mobilenet_v2": "MobileNetV2",
    }
    assert get_network_spec("resnet50").weights_id == "resnet50-11ad3fa6.pth"  # IMAGENET1K_V2
    assert get_network_spec("inception_v3").input_size == 299


@pytest.mark.parametrize("name", NAMES)
def test_preprocessing_matches_the_weights_transforms(photos, name):
    transform = get_model_weights(name).DEFAULT.transforms()
    pre = get_network_spec(name).preprocessing
    assert pre.resize_size == transform.resize_size[0] and pre.input_size == transform.crop_size[0]
    landscape = photos["chelsea"]
    portrait = np.ascontiguousarray(landscape.transpose(1, 0, 2))
    for image in (landscape, portrait):
        ours = pre([image])[0]
        theirs = transform(Image.fromarray(image)).numpy()
        assert ours.shape == theirs.shape
        np.testing.assert_allclose(ours, theirs, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_builds_with_random_weights_and_maps_an_image_to_its_classes(name):
    net = get_network(name, random_weights=True, device="cpu", runtime="torch")
    size = net.input_size
    assert not net.module.training
    assert sum(p.numel() for p in net.module.parameters()) == net.spec.num_params
    with torch.inference_mode():
        out = net.module(torch.rand(1, 3, size, size))
    assert out.shape == (1, len(net.labels)) == (1, 1000)


def legacy_densenet_keys(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Lay a DenseNet state out as torchvision's released files do: 'denselayer1.norm.1.weight', no num_batches_tracked."""
    return {
        re.sub(r"(denselayer\d+\.(?:norm|relu|conv))([12])\.", r"\1.\2.", k): v
        for k, v in state.items()
        if not k.endswith("num_batches_tracked")
    }


@pytest.mark.parametrize("name", ["mobilenet_v2", "densenet121", "inception_v3"])
def test_cached_checkpoint_loads_exactly_as_torchvision_loads_it(tmp_path, name):
    """A checkpoint under torchvision's cache name gives the outputs of torchvision's own pre-trained builder.

    DenseNet files hold old key names (torchvision renames them); Inception-v3 needs
    ``transform_input=True`` and the auxiliary head, as torchvision's builder sets them.
    """
    spec = get_network_spec(name)
    state = get_network(name, random_weights=True, device="cpu", runtime="torch").module.state_dict()
    if name.startswith("densenet"):
        state = legacy_densenet_keys(state)
        assert any(".norm.1." in k for k in state)
    folder = tmp_path / "torch" / "hub" / "checkpoints"
    folder.mkdir(parents=True)
    torch.save(state, folder / spec.weights_id)
    assert spec.availability() == "present"

    ours = get_network(name, device="cpu", runtime="torch").module  # offline: only the cache can supply it
    theirs = get_model(name, weights=get_model_weights(name).DEFAULT).eval()  # reads the same cached file
    x = torch.randn(2, 3, spec.input_size, spec.input_size, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        np.testing.assert_allclose(ours(x).numpy(), theirs(x).numpy(), rtol=1e-5, atol=1e-5)
    if name == "inception_v3":
        assert ours.transform_input and ours.AuxLogits is not None
