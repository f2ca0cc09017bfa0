"""Model cards: a user's own network file read, checked against the file, and refused with one line when wrong."""

from __future__ import annotations

import json
import string
from pathlib import Path

import numpy as np
import pytest
from card_files import LITE0_CARD, write_card
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from viewvote.cli.main import main
from viewvote.networks import IMAGENET_1K, get_network_spec
from viewvote.networks.cards import CARD_KEYS, CardError, load_card, read_labels
from viewvote.networks.formats import file_format


def test_a_card_and_the_file_it_names(lite0_files: dict[str, Path]) -> None:
    card = load_card(lite0_files["onnx"])
    assert card.name == "lite0" and card.format == "onnx" and card.classes is IMAGENET_1K
    assert card.preprocessing == get_network_spec("efficientnet_lite0").preprocessing
    assert card.layout == "NCHW" and card.channels == "RGB" and card.output == "logits"
    assert card.declared.input_size == 224 and card.declared.num_outputs == 1000  # read from the ONNX graph
    # the file with its card beside it is the same card
    beside = load_card(lite0_files["onnx"].with_suffix(".onnx"))
    assert beside.weights_id == card.weights_id and beside.card_path == card.card_path


def test_a_timm_folder_declares_everything(lite0_files: dict[str, Path]) -> None:
    card = load_card(lite0_files["timm"])
    assert card.format == "timm" and card.card_path is None
    assert card.classes.labels == IMAGENET_1K.labels  # from config.json's label_names
    assert card.preprocessing.input_size == 224 and card.preprocessing.mean == (0.5, 0.5, 0.5)
    assert card.declared.get("architecture") == "tf_efficientnet_lite0"


def test_the_weights_id_changes_with_the_file_and_with_every_setting_that_changes_the_scores(
    lite0_files: dict[str, Path], tmp_path: Path
) -> None:
    onnx = lite0_files["onnx"].with_suffix(".onnx")
    copy = tmp_path / "lite0.onnx"
    copy.write_bytes(onnx.read_bytes())
    first = load_card(write_card(tmp_path / "lite0.toml", copy.name)).weights_id
    assert first == load_card(lite0_files["onnx"]).weights_id  # the same bytes, the same settings
    import onnx as onnx_lib

    model = onnx_lib.load(str(copy))
    onnx_lib.helper.set_model_props(model, {"note": "retrained"})
    onnx_lib.save(model, str(copy))
    changed_file = load_card(tmp_path / "lite0.toml").weights_id
    write_card(tmp_path / "lite0.toml", copy.name, 'channels = "BGR"\n')
    changed_setting = load_card(tmp_path / "lite0.toml").weights_id
    assert len({first, changed_file, changed_setting}) == 3
    assert first.startswith("card:lite0:")


def test_labels_files_in_every_spelling(tmp_path: Path) -> None:
    def problem(text: str) -> CardError:
        return CardError(text)

    (tmp_path / "a.txt").write_text("cat\n dog \n\n")
    (tmp_path / "b.json").write_text(json.dumps(["cat", "dog"]))
    (tmp_path / "c.json").write_text(json.dumps({"1": "dog", "0": "cat"}))
    (tmp_path / "d.txt").write_text("{0: 'cat', 1: 'dog'}")
    for name in ("a.txt", "b.json", "c.json", "d.txt"):
        assert read_labels(tmp_path / name, problem) == ("cat", "dog"), name
    (tmp_path / "gap.json").write_text(json.dumps({"0": "cat", "2": "dog"}))
    with pytest.raises(CardError, match=r"indices 0\.\.C-1"):
        read_labels(tmp_path / "gap.json", problem)


def _refusal(tmp_path: Path, lite0_files: dict[str, Path], text: str, file: str | None = None) -> str:
    """Write a card beside the exported ONNX file and return load_card's one-line refusal."""
    onnx = lite0_files["onnx"].with_suffix(".onnx")
    target = tmp_path / "lite0.onnx"
    if not target.exists():
        target.symlink_to(onnx)
    card = tmp_path / "bad.toml"
    card.write_text((f'file = "{file}"\n' if file is not None else 'file = "lite0.onnx"\n') + text)
    with pytest.raises(CardError) as info:
        load_card(card)
    message = str(info.value)
    assert "\n" not in message and (str(card) in message or str(tmp_path) in message)
    return message


@pytest.mark.parametrize(
    ("text", "file", "expected"),
    [
        (LITE0_CARD + "colour = 'red'\n", None, "unknown key 'colour'"),
        (LITE0_CARD + "lables = 'x'\n", None, "did you mean 'labels'"),
        (LITE0_CARD, "missing.onnx", "no such file"),
        (LITE0_CARD.replace("224", "256"), None, "input_size 256 but lite0.onnx takes input (?, 3, 224, 224)"),
        (LITE0_CARD + 'layout = "NHWC"\n', None, "layout NHWC but lite0.onnx takes NCHW input"),
        (LITE0_CARD.replace('"imagenet-1k"', '["cat", "dog"]'), None, "2 labels but lite0.onnx has 1000 outputs"),
        (LITE0_CARD.replace('labels = "imagenet-1k"\n', ""), None, "labels are missing and lite0.onnx declares none"),
        (LITE0_CARD.replace('"imagenet-1k"', '"labels.txt"'), None, "labels file"),
        (LITE0_CARD + 'output = "softmax"\n', None, "output must be one of logits, probabilities, sigmoid"),
        (LITE0_CARD.replace("[0.5, 0.5, 0.5]", "[0.5, 0.5]", 1), None, "mean must be 3 numbers"),
        (LITE0_CARD + "std = [0, 1, 1]\n", None, "not valid TOML"),  # a key given twice
        ("file = [", None, "not valid TOML"),
    ],
)
def test_a_wrong_card_is_refused_with_one_line(
    tmp_path: Path, lite0_files: dict[str, Path], text: str, file: str | None, expected: str
) -> None:
    assert expected in _refusal(tmp_path, lite0_files, text, file)


def test_a_corrupt_or_foreign_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "broken.onnx").write_bytes(b"\x08\x07not a protobuf at all" * 50)
    write_card(tmp_path / "broken.toml", "broken.onnx")
    with pytest.raises(CardError, match=r"broken.onnx: not a readable onnx model"):
        load_card(tmp_path / "broken.toml")
    import torch

    torch.save({"weight": torch.zeros(2)}, tmp_path / "state.pt")
    write_card(tmp_path / "state.toml", "state.pt")
    with pytest.raises(CardError, match="not TorchScript"):
        load_card(tmp_path / "state.toml")
    (tmp_path / "model.bin").write_bytes(b"x")
    write_card(tmp_path / "odd.toml", "model.bin")
    with pytest.raises(CardError, match="not a network file viewvote reads"):
        load_card(tmp_path / "odd.toml")
    (tmp_path / "alone.onnx").write_bytes((tmp_path / "broken.onnx").read_bytes())
    with pytest.raises(CardError, match="not a readable onnx model"):
        load_card(tmp_path / "alone.onnx")


def test_a_format_whose_runtime_is_missing_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import viewvote.networks.formats as formats

    (tmp_path / "m.tflite").write_bytes(b"TFL3")
    write_card(tmp_path / "m.toml", "m.tflite")
    monkeypatch.setattr(formats, "missing_modules", lambda extra: ["ai_edge_litert"] if extra == "tflite" else [])
    expected = r"a TFLite model needs ai_edge_litert, which is not installed: pip install 'viewvote\[tflite\]'"
    with pytest.raises(CardError, match=expected):
        load_card(tmp_path / "m.toml")


def test_the_cli_refuses_a_bad_card_with_exit_2_and_writes_nothing(
    tmp_path: Path, lite0_files: dict[str, Path], frypan_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    card = write_card(tmp_path / "bad.toml", str(lite0_files["onnx"].with_suffix(".onnx")), "", LITE0_CARD + "colour = 1\n")
    out = tmp_path / "out"
    assert main(["classify", str(frypan_path), "--network", str(card), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown key 'colour'" in err and str(card) in err
    assert not out.exists()
    assert main(["classify", str(frypan_path), "--network", str(tmp_path / "nothing.toml"), "-q"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_folders_are_told_apart(tmp_path: Path, lite0_files: dict[str, Path]) -> None:
    assert file_format(lite0_files["timm"]) == "timm"
    (tmp_path / "hf").mkdir()
    (tmp_path / "hf" / "config.json").write_text(json.dumps({"architectures": ["ViTForImageClassification"]}))
    assert file_format(tmp_path / "hf") == "huggingface"
    (tmp_path / "clip").mkdir()
    (tmp_path / "clip" / "open_clip_config.json").write_text("{}")
    assert file_format(tmp_path / "clip") == "open_clip"
    assert file_format(tmp_path) is None


_VALUES = st.one_of(
    st.integers(-5, 5000),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(string.printable, max_size=12),
    st.lists(st.one_of(st.floats(-2, 2), st.integers(-1, 3), st.text(max_size=4)), max_size=4),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    table=st.dictionaries(st.sampled_from((*CARD_KEYS, "colour", "file")), _VALUES, max_size=8),
    raw=st.text(max_size=60),
)
def test_fuzzed_cards_are_read_or_refused_with_a_card_error(
    tmp_path: Path, lite0_files: dict[str, Path], table: dict[str, object], raw: str
) -> None:
    """Any table (and any text) is either a card or one CardError: never another exception."""
    onnx = tmp_path / "lite0.onnx"
    if not onnx.exists():
        onnx.symlink_to(lite0_files["onnx"].with_suffix(".onnx"))
    table.setdefault("file", "lite0.onnx")
    lines = [f"{key} = {json.dumps(value)}" for key, value in table.items()]
    for text in ("\n".join(lines), raw):
        (tmp_path / "fuzz.toml").write_text(text)
        try:
            card = load_card(tmp_path / "fuzz.toml")
        except CardError as exc:
            assert "\n" not in str(exc)
        else:
            assert card.preprocessing.input_size == 224 and len(card.classes.labels) == 1000
            assert np.isfinite(card.preprocessing.mean).all()
