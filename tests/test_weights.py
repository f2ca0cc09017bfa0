"""Weight resolution: explicit file, the library's cache, a download, and the offline error."""

from __future__ import annotations

import functools
import hashlib
import http.server
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from viewvote import UnknownNameError, WeightsUnavailableError, get_network
from viewvote.errors import SettingsError
from viewvote.networks import fetch, get_network_spec
from viewvote.networks.weights import (
    HfHubWeights,
    TorchHubWeights,
    availability,
    hf_hub_cache_dir,
    read_state_dict,
    resolve_weights,
    torch_hub_checkpoints_dir,
)

NAME = "mobilenet_v2"  # the smallest torchvision entry
FILE = "mobilenet_v2-7ebf99e0.pth"


@pytest.fixture(autouse=True)
def isolated_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Empty torch and Hugging Face caches, and no downloads, unless a test says otherwise."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hf"))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)


@pytest.fixture(scope="module")
def random_model() -> torch.nn.Module:
    return get_network(NAME, random_weights=True, device="cpu", runtime="torch").module


@pytest.fixture(scope="module")
def inputs() -> torch.Tensor:
    return torch.randn(2, 3, 224, 224, generator=torch.Generator().manual_seed(0))


def logits(module: torch.nn.Module, x: torch.Tensor) -> np.ndarray:
    with torch.inference_mode():
        return module(x).numpy()


def checkpoints(tmp_path: Path) -> Path:
    folder = tmp_path / "torch" / "hub" / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def test_torch_cache_folder_honours_torch_home(tmp_path):
    assert torch_hub_checkpoints_dir() == tmp_path / "torch" / "hub" / "checkpoints"
    assert get_network_spec(NAME).weights_id == FILE


@pytest.mark.parametrize("layout", ["state_dict", "wrapped", "safetensors"])
def test_explicit_file_gives_the_in_memory_outputs(tmp_path, random_model, inputs, layout):
    state = random_model.state_dict()
    path = tmp_path / ("mine.safetensors" if layout == "safetensors" else "mine.pth")
    if layout == "safetensors":
        from safetensors.torch import save_file

        save_file({k: v.contiguous() for k, v in state.items()}, path)
    else:
        torch.save({"state_dict": state, "epoch": 3} if layout == "wrapped" else state, path)
    loaded = get_network(NAME, weights=path, device="cpu", runtime="torch").module
    np.testing.assert_array_equal(logits(loaded, inputs), logits(random_model, inputs))


def test_explicit_file_wins_over_the_cache(tmp_path, random_model, inputs):
    other = get_network(NAME, random_weights=True, device="cpu", runtime="torch").module
    torch.save(other.state_dict(), checkpoints(tmp_path) / FILE)
    torch.save(random_model.state_dict(), tmp_path / "mine.pth")
    loaded = get_network(NAME, weights=tmp_path / "mine.pth", device="cpu", runtime="torch").module
    np.testing.assert_array_equal(logits(loaded, inputs), logits(random_model, inputs))


def test_bad_explicit_files_raise_one_line_errors(tmp_path, random_model):
    with pytest.raises(WeightsUnavailableError, match=r"nothere\.pth: weights file not found"):
        get_network(NAME, weights=tmp_path / "nothere.pth")
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsUnavailableError, match=r"garbage\.pth: not a readable weights file") as info:
        get_network(NAME, weights=garbage)
    assert "\n" not in str(info.value)
    resnet_head = {"fc.weight": torch.zeros(1000, 2048), "fc.bias": torch.zeros(1000)}
    torch.save(resnet_head, tmp_path / "resnet.pth")
    with pytest.raises(WeightsUnavailableError, match="does not match mobilenet_v2's architecture") as info:
        get_network(NAME, weights=tmp_path / "resnet.pth")
    assert "\n" not in str(info.value)
    with pytest.raises(SettingsError, match="not both"):
        get_network(NAME, weights=tmp_path / "resnet.pth", random_weights=True)


def test_checkpoint_in_the_torch_cache_is_found_without_download(tmp_path, random_model, inputs, monkeypatch):
    spec = get_network_spec(NAME)
    monkeypatch.delenv("VIEWVOTE_OFFLINE")
    assert spec.availability() == "would download"
    torch.save(random_model.state_dict(), checkpoints(tmp_path) / FILE)
    assert spec.availability() == "present"
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")  # a download attempt would now raise
    loaded = get_network(NAME, device="cpu", runtime="torch").module
    np.testing.assert_array_equal(logits(loaded, inputs), logits(random_model, inputs))
    assert fetch(NAME) == checkpoints(tmp_path) / FILE


def test_offline_with_an_empty_cache_says_which_file_goes_where(tmp_path):
    folder = tmp_path / "torch" / "hub" / "checkpoints"
    assert get_network_spec(NAME).availability() == f"missing (offline): {FILE}"
    with pytest.raises(WeightsUnavailableError) as info:
        get_network(NAME)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{NAME}: weights file {FILE} is not in {folder} ")
    assert f"https://download.pytorch.org/models/{FILE}" in message
    assert f"viewvote networks fetch {NAME}" in message and "a weights file of your own" in message
    with pytest.raises(WeightsUnavailableError, match=FILE):
        fetch(NAME)


def test_fetch_refuses_networks_it_does_not_download():
    with pytest.raises(WeightsUnavailableError, match="efficientnet_lite0: viewvote does not download"):
        fetch("efficientnet_lite0")
    with pytest.raises(UnknownNameError):
        fetch("no_such_network")


def test_unreachable_host_is_detected_quickly(monkeypatch):
    monkeypatch.delenv("VIEWVOTE_OFFLINE")
    source = TorchHubWeights(network="nowhere", url="https://weights.viewvote.invalid/models/nowhere-0123abcd.pth")
    start = time.monotonic()
    with pytest.raises(WeightsUnavailableError, match=r"nowhere-0123abcd.pth is not in .*\(no network: weights.viewvote.invalid"):
        resolve_weights(source)
    assert time.monotonic() - start < 5
    assert availability(source) == "would download"


@pytest.fixture()
def weights_server(tmp_path: Path) -> Iterator[tuple[str, Path]]:
    """A local HTTP server of a folder: (base URL, folder)."""
    folder = tmp_path / "served"
    folder.mkdir()
    handler = functools.partial(_QuietHandler, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}", folder
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


def test_download_lands_in_the_torch_cache_with_its_hash_checked(tmp_path, weights_server, monkeypatch):
    for variable in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        monkeypatch.delenv(variable, raising=False)
    monkeypatch.delenv("VIEWVOTE_OFFLINE")
    base, served = weights_server
    state = torch.nn.Linear(3, 2).state_dict()
    torch.save(state, served / "tiny.pth")
    digest = hashlib.sha256((served / "tiny.pth").read_bytes()).hexdigest()
    (served / "tiny.pth").rename(served / f"tiny-{digest[:8]}.pth")
    good = TorchHubWeights(network="tiny", url=f"{base}/tiny-{digest[:8]}.pth")
    path = resolve_weights(good)
    assert path == tmp_path / "torch" / "hub" / "checkpoints" / f"tiny-{digest[:8]}.pth"
    torch.testing.assert_close(read_state_dict(path), state)
    assert availability(good) == "present"

    (served / f"tiny-{digest[:8]}.pth").rename(served / "tiny-00000000.pth")
    corrupt = TorchHubWeights(network="tiny", url=f"{base}/tiny-00000000.pth")
    with pytest.raises(WeightsUnavailableError, match="download failed"):
        resolve_weights(corrupt)
    assert corrupt.cached_file() is None
    with pytest.raises(WeightsUnavailableError, match="download failed: HTTPError"):
        resolve_weights(TorchHubWeights(network="tiny", url=f"{base}/absent-12345678.pth"))


def write_hf_snapshot(cache: Path, repo_id: str, file_name: str, state: dict[str, torch.Tensor]) -> Path:
    """Lay a weights file out as the Hugging Face hub cache does (refs/main -> snapshots/<commit>/file)."""
    from safetensors.torch import save_file

    commit = "0123456789abcdef0123456789abcdef01234567"
    repo = cache / f"models--{repo_id.replace('/', '--')}"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(commit)
    path = repo / "snapshots" / commit / file_name
    path.parent.mkdir(parents=True)
    if file_name.endswith(".safetensors"):
        save_file(state, path)
    else:
        torch.save(state, path)
    return path


def test_hf_hub_cache_is_found_and_offline_is_explained(tmp_path, monkeypatch):
    source = HfHubWeights(network="tiny", repo_id="viewvote-tests/tiny")
    monkeypatch.delenv("VIEWVOTE_OFFLINE")
    assert availability(source) == "would download"
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    assert availability(source) == "missing (offline): model.safetensors"
    with pytest.raises(WeightsUnavailableError, match=r"\(HF_HUB_OFFLINE=1\)") as info:
        resolve_weights(source)
    message = str(info.value)
    assert "\n" not in message
    assert f"weights file model.safetensors is not in {tmp_path / 'hf'} " in message
    assert "https://huggingface.co/viewvote-tests/tiny/resolve/main/model.safetensors" in message
    assert "models--viewvote-tests--tiny" in message

    state = torch.nn.Linear(3, 2).state_dict()
    path = write_hf_snapshot(tmp_path / "hf", source.repo_id, "pytorch_model.bin", state)  # the fallback name
    assert resolve_weights(source) == path and availability(source) == "present"
    torch.testing.assert_close(read_state_dict(path), state)


def test_hf_cache_folder_follows_hf_home(tmp_path, monkeypatch):
    monkeypatch.delenv("HF_HUB_CACHE")
    monkeypatch.delenv("HUGGINGFACE_HUB_CACHE", raising=False)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hfhome"))
    assert hf_hub_cache_dir() == tmp_path / "hfhome" / "hub"
    source = HfHubWeights(network="tiny", repo_id="viewvote-tests/tiny")
    path = write_hf_snapshot(tmp_path / "hfhome" / "hub", source.repo_id, "model.safetensors", torch.nn.Linear(3, 2).state_dict())
    assert source.cached_file() == path
