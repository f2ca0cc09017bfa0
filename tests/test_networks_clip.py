"""Zero-shot CLIP through open_clip: labels and prompts, the text classifier, open_clip's preprocessing,
weights resolution (random weights: no CLIP weights exist offline)."""

from __future__ import annotations

import sys
from dataclasses import asdict

import numpy as np
import pytest
import torch
from PIL import Image

from viewvote import SettingsError, ViewvoteError, WeightsUnavailableError, get_network, list_networks
from viewvote._extras import available
from viewvote.networks import get_network_spec, imagenet_1k_labels
from viewvote.networks.zoo import clip as clip_zoo
from viewvote.networks.zoo.clip import CLIP_MODELS, DEFAULT_TEMPLATES, check_templates, normalise_labels, prompts_for

if not available("open_clip"):
    pytest.skip("the clip extra is not installed: pip install 'viewvote[clip]'", allow_module_level=True)

import open_clip

LABELS = ["apple", "artichoke", "teddy bear"]


@pytest.fixture(scope="module")
def clip():
    """clip_vit_b32 (ViT-B-32, QuickGELU as for the OpenAI weights) with random weights, three labels."""
    return get_network("clip_vit_b32", labels=LABELS, random_weights=True)


def test_registry_entries_match_open_clips_pretrained_configs():
    assert {e.name for e in CLIP_MODELS} <= set(list_networks())
    for entry in CLIP_MODELS:
        spec = get_network_spec(entry.name)
        assert spec.kind == "zero-shot" and spec.extra == "clip" and spec.input_size == 224
        cfg = open_clip.get_pretrained_cfg(entry.architecture, entry.tag)
        assert cfg, (entry.architecture, entry.tag)
        assert cfg["hf_hub"].rstrip("/") == entry.repo_id
        assert cfg.get("quick_gelu", False) == entry.quick_gelu
        assert tuple(cfg["mean"]) == spec.preprocessing.mean and tuple(cfg["std"]) == spec.preprocessing.std
        assert cfg["interpolation"] == spec.preprocessing.interpolation and cfg["resize_mode"] == "shortest"
    assert clip_zoo.OPENAI_MEAN == open_clip.OPENAI_DATASET_MEAN and clip_zoo.OPENAI_STD == open_clip.OPENAI_DATASET_STD


@pytest.mark.parametrize("entry", CLIP_MODELS, ids=lambda e: e.name)
def test_preprocessing_matches_open_clips_transform_on_a_photo(photos, entry):
    from open_clip.transform import PreprocessCfg, image_transform_v2, merge_preprocess_dict

    cfg = merge_preprocess_dict(asdict(PreprocessCfg()), open_clip.get_pretrained_cfg(entry.architecture, entry.tag))
    theirs_transform = image_transform_v2(PreprocessCfg(**cfg), is_train=False)
    ours_pre = get_network_spec(entry.name).preprocessing
    for image in photos.values():
        ours = ours_pre([image])[0]
        theirs = theirs_transform(Image.fromarray(image)).numpy()
        assert ours.shape == theirs.shape == (3, 224, 224)
        np.testing.assert_allclose(ours, theirs, atol=1e-5)


def test_tokenizer_works_offline_from_the_packaged_vocabulary():
    from pathlib import Path

    tokenizer = open_clip.get_tokenizer("ViT-B-32")
    assert type(tokenizer).__name__ == "SimpleTokenizer"
    assert (Path(open_clip.__file__).parent / "bpe_simple_vocab_16e6.txt.gz").is_file()
    tokens = tokenizer(["a photo of a teddy bear."])
    assert tokens.shape == (1, 77) and tokens[0, 0] != tokens[0, 1]


def test_labels_come_back_and_images_map_to_them(clip, photos):
    assert clip.labels == tuple(LABELS) and clip.runner.labels == tuple(LABELS)
    assert clip.spec.kind == "zero-shot" and clip.input_size == 224
    p = clip.predict_proba([photos["chelsea"], photos["coffee"]])
    assert p.shape == (2, 3) and p.dtype == np.float32 and np.isfinite(p).all()
    np.testing.assert_allclose(p.sum(axis=1), 1, atol=1e-5)
    assert clip.runner.text_features.shape == (3, 512)


def test_prompts_are_formatted_from_the_templates(clip):
    assert clip.runner.templates == DEFAULT_TEMPLATES
    assert clip.runner.prompts("teddy bear") == [t.format("teddy bear") for t in DEFAULT_TEMPLATES]
    assert clip.runner.prompts("teddy bear")[0] == "a photo of a teddy bear."
    assert {"a rendering of a teddy bear.", "a 3D model of a teddy bear."} <= set(clip.runner.prompts("teddy bear"))
    assert prompts_for("crane [134]", ["a photo of a {}."]) == ["a photo of a crane."]  # repeats prompt by their name


def test_text_classifier_is_the_normalised_mean_of_prompt_embeddings(clip, photos):
    model, runner = clip.module, clip.runner
    with torch.inference_mode():
        expected = []
        for label in LABELS:
            tokens = open_clip.tokenize([t.format(label) for t in DEFAULT_TEMPLATES])
            emb = torch.nn.functional.normalize(model.encode_text(tokens), dim=-1).mean(dim=0)
            expected.append(torch.nn.functional.normalize(emb, dim=0))
        expected = torch.stack(expected)
        torch.testing.assert_close(runner.text_features, expected, atol=1e-5, rtol=1e-5)
        image = clip.spec.preprocessing.crop_batch([photos["chelsea"]])
        x = torch.from_numpy(clip.spec.preprocessing.normalise(image))
        img = torch.nn.functional.normalize(model.encode_image(x), dim=-1)
        logits = model.logit_scale.exp() * img @ expected.T
    np.testing.assert_allclose(runner.predict(image), torch.softmax(logits, dim=1).numpy(), atol=1e-5)


def test_custom_templates_and_comma_separated_labels(clip):
    runner = clip_zoo.ClipRunner(
        clip.module,
        open_clip.get_tokenizer("ViT-B-32"),
        normalise_labels("mug, cup"),
        check_templates(["a {} on a table"]),
        clip.spec.preprocessing,
    )
    assert runner.labels == ("mug", "cup") and runner.prompts("mug") == ["a mug on a table"]
    assert runner.text_features.shape == (2, 512)


def test_label_and_template_validation():
    assert normalise_labels(None) == imagenet_1k_labels()
    assert normalise_labels(("apple", " pear ")) == ("apple", "pear")
    for bad in ([], ["apple", ""], ["apple", "apple"]):
        with pytest.raises(SettingsError):
            normalise_labels(bad)
    for bad in ([], ["a photo"], ["{} and {}"], ["a {x}"]):
        with pytest.raises(SettingsError):
            check_templates(bad)
    with pytest.raises(SettingsError, match="repeat"):
        get_network("clip_vit_b32", labels=["cup", "cup"], random_weights=True)


def test_offline_missing_weights_error_names_file_and_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    assert get_network_spec("clip_vit_b32").availability() == "missing (offline): open_clip_model.safetensors"
    with pytest.raises(WeightsUnavailableError) as info:
        get_network("clip_vit_b32", labels=LABELS)
    message = str(info.value)
    assert "\n" not in message and "open_clip_model.safetensors" in message and str(tmp_path) in message
    assert "models--timm--vit_base_patch32_clip_224.openai" in message


def test_weights_are_found_in_the_hub_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))
    entry = CLIP_MODELS[1]  # laion/CLIP-ViT-B-32-laion2B-s34B-b79K
    repo = tmp_path / ("models--" + entry.repo_id.replace("/", "--"))
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text("0123abcd")
    snapshot = repo / "snapshots" / "0123abcd"
    snapshot.mkdir(parents=True)
    (snapshot / "open_clip_pytorch_model.bin").write_bytes(b"stand-in")
    source = clip_zoo.weights_source(entry)
    assert source.cached_file() == snapshot / "open_clip_pytorch_model.bin"
    assert get_network_spec(entry.name).availability() == "present"


@pytest.mark.slow
def test_explicit_weights_file_loads_into_the_model(clip, photos, tmp_path):
    path = tmp_path / "clip.pt"
    torch.save(clip.module.state_dict(), path)
    copy = get_network("clip_vit_b32", weights=path, labels=LABELS)
    np.testing.assert_allclose(copy.predict_proba([photos["coffee"]]), clip.predict_proba([photos["coffee"]]), atol=1e-5)
    bad = tmp_path / "bad.pt"
    torch.save({"x": torch.zeros(1)}, bad)
    with pytest.raises(WeightsUnavailableError, match=r"bad\.pt") as info:
        get_network("clip_vit_b32", weights=bad, labels=LABELS)
    assert "\n" not in str(info.value)


def test_missing_extra_is_named(monkeypatch):
    monkeypatch.setitem(sys.modules, "open_clip", None)
    assert get_network_spec("clip_vit_b16").availability() == "needs extra: pip install 'viewvote[clip]'"
    with pytest.raises(ViewvoteError, match=r"pip install 'viewvote\[clip\]'"):
        get_network("clip_vit_b16", labels=LABELS, random_weights=True)
