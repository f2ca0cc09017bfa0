"""Card networks run like the zoo's: every format of the real Lite0 gives the built-in entry's answers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from card_files import smooth_images, write_card

from viewvote import ViewSphere, classify_model
from viewvote.networks import get_network, get_network_spec
from viewvote.networks.card_runners import FileRunner, scores_of
from viewvote.networks.cards import CardError
from viewvote.networks.runners import softmax
from viewvote.networks.runtimes import FP32_TOLERANCE

FORMAT_RUNTIMES = [
    ("onnx", "onnx"),
    ("onnx", "openvino"),
    ("onnx", "auto"),
    ("openvino", "auto"),
    ("torchscript", "torch"),
    ("torchscript", "auto"),
    ("timm", "torch"),
    ("timm", "auto"),
    ("tflite", "auto"),
    ("keras", "auto"),
]


@pytest.fixture(scope="module")
def reference() -> tuple[np.ndarray, np.ndarray]:
    images = smooth_images()
    return images, get_network("efficientnet_lite0", runtime="torch").predict_proba(images)


@pytest.mark.parametrize(("fmt", "runtime"), FORMAT_RUNTIMES)
def test_every_format_gives_the_built_in_probabilities(
    lite0_files: dict[str, Path], reference: tuple[np.ndarray, np.ndarray], fmt: str, runtime: str
) -> None:
    images, expected = reference
    net = get_network(str(lite0_files[fmt]), runtime=runtime)
    got = net.predict_proba(images)
    assert got.shape == expected.shape
    assert np.abs(got - expected).max() <= FP32_TOLERANCE
    assert (got.argmax(axis=1) == expected.argmax(axis=1)).all()
    assert net.weights_id == get_network_spec(str(lite0_files[fmt])).weights_id and net.weights_id.startswith("card:")
    if runtime != "auto":
        assert net.runtime == runtime


def test_auto_on_an_onnx_file_validates_openvino_against_onnx_runtime_and_remembers(lite0_files: dict[str, Path]) -> None:
    net = get_network(str(lite0_files["onnx"]))
    assert isinstance(net.runner, FileRunner) and net.runtime in ("onnx", "openvino")
    record = net.runner.auto
    assert record is not None and set(record["images_per_s"]) == {"onnx", "openvino"}
    assert record["validation"]["openvino"]["passed"] and record["validation"]["openvino"]["max_abs_prob_diff"] <= FP32_TOLERANCE
    again = get_network(str(lite0_files["onnx"]))
    assert again.runtime == net.runtime and again.runner.auto["measured"] == record["measured"]  # type: ignore[union-attr]


def test_a_file_runs_only_in_runtimes_that_can_run_it(lite0_files: dict[str, Path]) -> None:
    with pytest.raises(CardError, match="ONNX files run in onnx, openvino, openvino-bf16, not torch"):
        get_network(str(lite0_files["onnx"]), runtime="torch")
    with pytest.raises(CardError, match="OpenVINO IR files run in openvino"):
        get_network(str(lite0_files["openvino"]), runtime="onnx")
    with pytest.raises(CardError, match="brings its weights in its file"):
        get_network(str(lite0_files["onnx"]), weights=lite0_files["onnx"])


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["onnx", "openvino", "torchscript", "timm", "tflite", "keras"])
def test_the_bundled_scan_gets_the_built_in_answer_view_by_view(
    lite0_files: dict[str, Path], frypan_path: Path, renderer, fmt: str
) -> None:
    built_in = classify_model(frypan_path, network="efficientnet_lite0", up="z", renderer=renderer, runtime="torch")
    card = classify_model(frypan_path, network=str(lite0_files[fmt]), up="z", renderer=renderer)
    assert card.label == built_in.label == "frying pan"
    a, b = built_in.predictions.probabilities, card.predictions.probabilities
    assert a.shape == b.shape == (420, 1000)
    assert np.abs(a.astype(np.float64) - b).max() <= 1e-3  # the stored predictions are float16
    assert (a.argmax(axis=1) == b.argmax(axis=1)).mean() >= 0.995  # float16 ties aside
    assert card.predictions.network == get_network_spec(str(lite0_files[fmt])).name


def test_the_store_never_serves_a_changed_file_old_predictions(
    lite0_files: dict[str, Path], frypan_path: Path, tmp_path: Path
) -> None:
    import onnx

    onnx_file = tmp_path / "net.onnx"
    onnx_file.write_bytes(lite0_files["onnx"].with_suffix(".onnx").read_bytes())
    card = write_card(tmp_path / "net.toml", onnx_file.name, "")
    store = tmp_path / "store.db"
    first = classify_model(frypan_path, network=str(card), up="z", store=store, views=ViewSphere(azimuth_step=60))
    again = classify_model(frypan_path, network=str(card), up="z", store=store, views=ViewSphere(azimuth_step=60))
    assert again.run is not None and first.run is not None and again.run.id == first.run.id  # the same file: read back
    model = onnx.load(str(onnx_file))
    init = next(t for t in model.graph.initializer if t.dims == [1000])  # the classifier's bias
    bias = onnx.numpy_helper.to_array(init).copy()
    bias[0] += 50.0  # class 0 (tench) now wins everywhere
    init.CopyFrom(onnx.numpy_helper.from_array(bias, init.name))
    onnx.save(model, str(onnx_file))
    changed = classify_model(frypan_path, network=str(card), up="z", store=store, views=ViewSphere(azimuth_step=60))
    assert changed.run is not None and changed.run.id != first.run.id and changed.weights_id != first.weights_id
    assert changed.label == "tench" and first.label == "frying pan"


def test_a_hugging_face_folder_is_read_without_a_card(tmp_path: Path) -> None:
    import torch
    from transformers import ViTConfig, ViTForImageClassification, ViTImageProcessor

    labels = {0: "mug", 1: "bowl", 2: "plate"}
    config = ViTConfig(
        image_size=32,
        patch_size=8,
        num_hidden_layers=2,
        hidden_size=48,
        num_attention_heads=3,
        intermediate_size=96,
        num_labels=3,
        id2label=labels,
        label2id={v: k for k, v in labels.items()},
    )
    torch.manual_seed(0)
    model = ViTForImageClassification(config).eval()
    processor = ViTImageProcessor(size={"height": 32, "width": 32}, image_mean=[0.4, 0.5, 0.6], image_std=[0.2, 0.25, 0.3])
    folder = tmp_path / "vit"
    model.save_pretrained(folder)
    processor.save_pretrained(folder)
    spec = get_network_spec(str(folder))
    assert spec.labels == ("mug", "bowl", "plate") and spec.input_size == 32
    assert spec.preprocessing.mean == (0.4, 0.5, 0.6) and spec.preprocessing.resize == "stretch"
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (5, 32, 32, 3), dtype=np.uint8)
    with torch.no_grad():
        expected = torch.softmax(model(**processor(list(images), return_tensors="pt")).logits, dim=1).numpy()
    for runtime in ("torch", "auto"):
        got = get_network(str(folder), runtime=runtime).predict_proba(images)
        np.testing.assert_allclose(got, expected, atol=1e-4)
    # a view at another size is stretched as the processor does
    big = rng.integers(0, 256, (2, 64, 48, 3), dtype=np.uint8)
    with torch.no_grad():
        expected = torch.softmax(model(**processor(list(big), return_tensors="pt")).logits, dim=1).numpy()
    np.testing.assert_allclose(get_network(str(folder), runtime="torch").predict_proba(list(big)), expected, atol=2e-2)


def test_channels_layout_and_outputs_are_applied(lite0_files: dict[str, Path], tmp_path: Path) -> None:
    """A BGR file gets BGR; an output of probabilities is not softmaxed again; sigmoids are sigmoids."""
    import torch

    module = get_network("efficientnet_lite0", runtime="torch").module

    class BgrProbabilities(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.inner = module

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.softmax(self.inner(x.flip(1)), dim=1)

    path = tmp_path / "bgr.pt"
    with torch.no_grad():
        torch.jit.trace(BgrProbabilities().eval(), torch.zeros(1, 3, 224, 224)).save(str(path))
    write_card(tmp_path / "bgr.toml", path.name, 'channels = "BGR"\noutput = "probabilities"\n')
    images = smooth_images(4)
    expected = get_network("efficientnet_lite0", runtime="torch").predict_proba(images)
    got = get_network(str(tmp_path / "bgr.toml"), runtime="torch").predict_proba(images)
    assert np.abs(got - expected).max() <= FP32_TOLERANCE
    raw = np.array([[0.0, 2.0, -1.0]], np.float32)
    np.testing.assert_allclose(scores_of(raw, "sigmoid"), 1 / (1 + np.exp(-raw)), rtol=1e-6)
    np.testing.assert_allclose(scores_of(raw, "logits"), softmax(raw))


def test_an_open_clip_folder_is_zero_shot_over_the_cards_labels(tmp_path: Path) -> None:
    import open_clip
    import torch

    folder = tmp_path / "clip_tiny"
    folder.mkdir()
    config = {
        "embed_dim": 32,
        "vision_cfg": {"image_size": 32, "layers": 2, "width": 64, "patch_size": 8, "head_width": 32},
        "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
    }
    (folder / "open_clip_config.json").write_text(json.dumps({"model_cfg": config, "preprocess_cfg": {"mean": [0.5] * 3}}))
    torch.manual_seed(0)
    model = open_clip.create_model(f"local-dir:{folder}")
    torch.save(model.state_dict(), folder / "open_clip_pytorch_model.bin")
    (folder / "card.toml").write_text('labels = ["mug", "bowl", "plate"]\n')
    net = get_network(str(folder))
    assert net.spec.kind == "zero-shot" and net.labels == ("mug", "bowl", "plate") and net.input_size == 32
    saved = model.state_dict()
    assert all(torch.equal(value, saved[key]) for key, value in net.runner.module.state_dict().items())  # type: ignore[union-attr]
    images = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    scores = net.predict_proba(images)
    np.testing.assert_allclose(scores.sum(axis=1), 1.0, rtol=1e-5)
    other = get_network(str(folder), labels=["cat", "dog"])  # labels chosen at build time, as for the zoo's CLIP
    assert other.labels == ("cat", "dog") and other.weights_id.startswith(net.weights_id + ":labels-")
    (folder / "card.toml").unlink()
    with pytest.raises(CardError, match="labels are missing"):
        get_network_spec(str(folder))


def test_the_head_of_an_onnx_graph_is_found_or_not(lite0_files: dict[str, Path]) -> None:
    import onnx
    from onnx import TensorProto, helper

    from viewvote.networks.card_runners import head_input

    graph = onnx.load(str(lite0_files["onnx"].with_suffix(".onnx"))).graph
    name = head_input(graph)
    (gemm,) = [n for n in graph.node if n.op_type == "Gemm"]
    assert name == gemm.input[0]  # the pooled 1280 features the classifier takes
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 4])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 4])
    no_head = helper.make_graph([helper.make_node("Relu", ["x"], ["y"])], "g", [x], [y])
    assert head_input(no_head) is None
