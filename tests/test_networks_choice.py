"""The classifier choice as one value: names resolved without building, ids as the built network's, errors."""

from __future__ import annotations

import pytest

import viewvote.networks.choice as choice_module
from viewvote.errors import SettingsError
from viewvote.networks import get_network_spec
from viewvote.networks.choice import NetworkChoice
from viewvote.networks.registry import weights_id_for
from viewvote.settings import DEFAULT_NETWORK, DEFAULT_RUNTIME


def test_a_name_is_known_without_building(monkeypatch):
    monkeypatch.setattr(choice_module, "get_network", lambda *a, **k: pytest.fail("built"))
    choice = NetworkChoice()
    spec = get_network_spec(DEFAULT_NETWORK)
    assert (choice.network, choice.weights, choice.runtime) == (DEFAULT_NETWORK, None, DEFAULT_RUNTIME)
    assert choice.name == spec.name and choice.labels == spec.labels and choice.input_size == spec.input_size
    assert choice.weights_id == weights_id_for(spec)


def test_the_built_network_carries_the_same_weights_id(lite0):
    by_name = NetworkChoice("efficientnet_lite0")
    built = NetworkChoice.of(lite0)
    assert built.build() is lite0 and built.name == by_name.name == lite0.name
    assert built.weights_id == by_name.weights_id == lite0.weights_id
    assert built.labels == by_name.labels


def test_runtime_spelling_is_normalised_and_an_unknown_one_refused():
    assert NetworkChoice(runtime="OpenVINO_bf16").runtime == "openvino-bf16"
    assert NetworkChoice(runtime="openvino-bf16").weights_id.endswith("@openvino-bf16")  # reduced precision is kept apart
    with pytest.raises(SettingsError, match="unknown runtime 'tpu'"):
        NetworkChoice(runtime="tpu")


def test_of_passes_a_choice_through_and_drops_weights_of_a_built_network(lite0, tmp_path):
    choice = NetworkChoice("efficientnet_lite0", runtime="onnx")
    assert NetworkChoice.of(choice, weights=tmp_path / "ignored.pth", runtime="torch") is choice
    assert NetworkChoice.of(lite0, weights=tmp_path / "w.pth").weights is None
    with pytest.raises(SettingsError, match="already built network"):
        NetworkChoice(lite0, weights=tmp_path / "w.pth")


def test_a_weights_file_changes_the_id(tmp_path):
    weights = tmp_path / "w.pth"
    weights.write_bytes(b"weights")
    choice = NetworkChoice("efficientnet_lite0", weights)
    assert choice.weights_id.startswith("file:w.pth:") and choice.weights_id != NetworkChoice().weights_id
    assert hash(choice) == hash(NetworkChoice("efficientnet_lite0", weights)) and choice == NetworkChoice(
        "efficientnet_lite0", weights
    )


def test_named_looks_the_weights_file_up_by_name(lite0, tmp_path):
    weights = {"efficientnet_lite0": tmp_path / "w.pth"}
    assert NetworkChoice.named("efficientnet_lite0", weights, "onnx") == NetworkChoice(
        "efficientnet_lite0", weights["efficientnet_lite0"], "onnx"
    )
    assert NetworkChoice.named("efficientnet_lite1", weights).weights is None
    assert NetworkChoice.named(lite0, weights).weights is None and NetworkChoice.named("efficientnet_lite0").weights is None
