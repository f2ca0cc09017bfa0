"""The timm zoo (ImageNet-21k/22k and 1k networks) and the 21k/22k class names."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import timm
import torch
from PIL import Image
from safetensors.torch import save_file
from timm.data import create_transform, resolve_data_config

from viewvote import WeightsUnavailableError, get_network
from viewvote.networks import Network, get_labels, get_network_spec, list_networks, resolve_target
from viewvote.networks.zoo.imagenet21k import synsets
from viewvote.networks.zoo.timm import TIMM_MODELS

NAMES = list(TIMM_MODELS)
IN21K = "resnetv2_50x1_bit.goog_in21k"
SMALL = "deit_small_patch16_224.fb_in1k"


@pytest.fixture(autouse=True)
def isolated_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")


@pytest.fixture(scope="module")
def random_net() -> Callable[[str], Network]:
    """Build each network once per module, with random weights."""
    built: dict[str, Network] = {}

    def get(name: str) -> Network:
        if name not in built:
            built[name] = get_network(name, random_weights=True, device="cpu", runtime="torch")
        return built[name]

    return get


def outputs(module: torch.nn.Module, size: int) -> np.ndarray:
    x = torch.randn(2, 3, size, size, generator=torch.Generator().manual_seed(2))
    with torch.inference_mode():
        return module(x).numpy()


def write_hf_snapshot(cache: Path, repo_id: str, state: dict[str, torch.Tensor]) -> Path:
    """Lay ``model.safetensors`` out as the Hugging Face hub cache does."""
    commit = "fedcba9876543210fedcba9876543210fedcba98"
    repo = cache / f"models--{repo_id.replace('/', '--')}"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(commit)
    path = repo / "snapshots" / commit / "model.safetensors"
    path.parent.mkdir(parents=True)
    save_file({k: v.contiguous() for k, v in state.items()}, path)
    return path


def test_registers_21k_22k_and_1k_networks():
    assert set(NAMES) <= set(list_networks())
    label_sets = {n: get_network_spec(n).label_set for n in NAMES}
    assert label_sets[IN21K] == "imagenet-21k" and label_sets["convnext_tiny.fb_in22k"] == "imagenet-22k"
    assert label_sets["convnext_tiny.fb_in22k_ft_in1k"] == label_sets[SMALL] == "imagenet-1k"
    for name in NAMES:
        spec = get_network_spec(name)
        assert spec.source == "timm" and spec.weights_id == f"timm/{name}"
        assert spec.num_classes == len(spec.labels) == timm.models.get_pretrained_cfg(name).num_classes
    assert get_network_spec(IN21K).num_classes == 21843


@pytest.mark.parametrize("name", NAMES)
def test_builds_with_random_weights_and_maps_an_image_to_its_classes(random_net, name):
    net = random_net(name)
    assert not net.module.training
    assert sum(p.numel() for p in net.module.parameters()) == net.spec.num_params
    with torch.inference_mode():
        out = net.module(torch.rand(1, 3, net.input_size, net.input_size))
    assert out.shape == (1, len(net.labels))


@pytest.mark.parametrize("name", NAMES)
def test_preprocessing_matches_timm_create_transform(random_net, photos, name):
    transform = create_transform(**resolve_data_config({}, model=random_net(name).module))
    pre = get_network_spec(name).preprocessing
    landscape = photos["chelsea"]
    for image in (landscape, np.ascontiguousarray(landscape.transpose(1, 0, 2))):
        ours = pre([image])[0]
        theirs = transform(Image.fromarray(image)).numpy()
        assert ours.shape == theirs.shape
        np.testing.assert_allclose(ours, theirs, atol=1e-5)


def test_weights_in_the_hub_cache_load_without_download(tmp_path, random_net):
    reference = random_net(SMALL).module
    spec = get_network_spec(SMALL)
    assert spec.availability() == "missing (offline): model.safetensors"
    with pytest.raises(WeightsUnavailableError, match=f"model.safetensors is not in {tmp_path / 'hf'} ") as info:
        get_network(SMALL)
    assert f"models--timm--{SMALL}" in str(info.value) and "\n" not in str(info.value)
    write_hf_snapshot(tmp_path / "hf", f"timm/{SMALL}", reference.state_dict())
    assert spec.availability() == "present"
    loaded = get_network(SMALL, device="cpu", runtime="torch").module
    np.testing.assert_array_equal(outputs(loaded, 224), outputs(reference, 224))


def test_21k_network_loads_an_explicit_file(tmp_path, random_net):
    reference = random_net(IN21K).module
    path = tmp_path / "bit.safetensors"
    save_file({k: v.contiguous() for k, v in reference.state_dict().items()}, path)
    loaded = get_network(IN21K, weights=path, device="cpu", runtime="torch").module
    np.testing.assert_array_equal(outputs(loaded, 224), outputs(reference, 224))


def test_21k_and_22k_class_names():
    in21k, in22k = get_labels("imagenet-21k"), get_labels("imagenet-22k")
    assert len(in21k) == len(set(in21k)) == 21843
    assert len(in22k) == len(set(in22k)) == 21841
    assert in21k[0] == "organism" and synsets("imagenet-21k")[0] == "n00004475"
    assert in21k.index("coffee mug") == 5769 and in21k.index("frying pan") == 7098
    assert {"teapot", "wine bottle", "mixing bowl", "crane [1932]", "crane [6017]"} <= set(in21k)
    assert set(synsets("imagenet-21k")) - set(synsets("imagenet-22k")) == {"n03931044", "n09859684"}
    assert resolve_target("frying pan", in21k) == [7098]
    assert resolve_target("crane", in21k) == [1932, 6017]
