"""The network registry, preprocessing and label sets, with the real EfficientNet-Lite weights."""

import numpy as np
import pytest
import torch
from PIL import Image
from torchvision import transforms

from viewvote import UnknownNameError, WeightsUnavailableError, get_network, list_networks
from viewvote.networks import get_network_spec, imagenet_1k_labels, resolve_target
from viewvote.networks.labels import unique_labels

CATS = {"tiger cat", "Egyptian cat", "tabby"}


def test_registry_lists_the_lite_family_with_metadata():
    assert {"efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2"} <= set(list_networks())
    sizes = {n: get_network_spec(n).input_size for n in ("efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2")}
    assert sizes == {"efficientnet_lite0": 224, "efficientnet_lite1": 240, "efficientnet_lite2": 260}
    spec = get_network_spec("EfficientNet-Lite0")  # display-style spelling resolves too
    assert spec.num_classes == len(spec.labels) == 1000 and spec.dataset == "ImageNet-1k"


def test_unknown_network_suggests_the_closest():
    with pytest.raises(UnknownNameError, match="efficientnet_lite0") as info:
        get_network_spec("efficientnet_lit0")
    assert "unknown network" in str(info.value)


@pytest.mark.parametrize("name", ["efficientnet_lite0", "efficientnet_lite2"])
def test_preprocessing_matches_torchvision_transforms(photos, name):
    pre = get_network_spec(name).preprocessing
    size = pre.input_size
    reference = transforms.Compose(
        [
            transforms.Resize(round(size / 0.875), interpolation=transforms.InterpolationMode.BICUBIC),
            transforms.CenterCrop(size),
            transforms.ToTensor(),
            transforms.Normalize([0.5] * 3, [0.5] * 3),
        ]
    )
    for image in photos.values():
        ours = pre([image])[0]
        theirs = reference(Image.fromarray(image)).numpy()
        assert ours.shape == theirs.shape == (3, size, size)
        np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_preprocessing_takes_views_of_the_input_size_as_rendered():
    pre = get_network_spec("efficientnet_lite0").preprocessing
    view = np.random.default_rng(0).integers(0, 256, (2, 224, 224, 3), dtype=np.uint8)
    np.testing.assert_allclose(pre(view), view.transpose(0, 3, 1, 2) / 255 * 2 - 1, atol=1e-6)


def test_lite0_real_weights_on_real_photos(lite0, photos):
    p = lite0.predict_proba([photos["chelsea"], photos["coffee"]])
    assert p.shape == (2, 1000) and p.dtype == np.float32
    np.testing.assert_allclose(p.sum(axis=1), 1, atol=1e-5)
    cat_top3 = {lite0.labels[i] for i in np.argsort(-p[0])[:3]}
    assert lite0.labels[p[0].argmax()] in CATS and len(cat_top3 & CATS) >= 2
    assert lite0.labels[p[1].argmax()] in {"espresso", "cup"}
    assert p[1].max() > 0.5


@pytest.mark.slow
@pytest.mark.parametrize("name", ["efficientnet_lite1", "efficientnet_lite2"])
def test_larger_lites_agree_on_real_photos(photos, name):
    net = get_network(name)
    p = net.predict_proba([photos["chelsea"], photos["coffee"]])
    assert net.labels[p[0].argmax()] in CATS and net.labels[p[1].argmax()] == "espresso"


def test_batching_does_not_change_probabilities(lite0, photos):
    images = [photos["chelsea"], photos["coffee"]] * 3
    np.testing.assert_allclose(lite0.predict_proba(images, batch_size=1), lite0.predict_proba(images, batch_size=4), atol=1e-5)


def test_explicit_weights_file(tmp_path, lite0, photos):
    state = lite0.module.state_dict()
    path = tmp_path / "copy.pth"
    torch.save(state, path)
    copy = get_network("efficientnet_lite0", weights=path)
    np.testing.assert_allclose(copy.predict_proba([photos["coffee"]]), lite0.predict_proba([photos["coffee"]]), atol=1e-6)
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsUnavailableError, match=r"bad\.pth"):
        get_network("efficientnet_lite0", weights=bad)
    with pytest.raises(WeightsUnavailableError, match="does not match"):
        get_network("efficientnet_lite1", weights=path)


def test_imagenet_labels_are_unique_and_complete():
    labels = imagenet_1k_labels()
    assert len(labels) == len(set(labels)) == 1000
    assert labels[0] == "tench" and "frying pan" in labels and "coffee mug" in labels
    assert unique_labels(["a", "b", "a"]) == ("a [0]", "b", "a [2]")


def test_resolve_target():
    labels = imagenet_1k_labels()
    assert resolve_target("coffee mug, cup", labels) == sorted([labels.index("coffee mug"), labels.index("cup")])
    assert resolve_target(["Frying Pan"], labels) == [labels.index("frying pan")]
    assert resolve_target("crane bird", labels) == [134] and resolve_target("crane", labels) == [517]
    with pytest.raises(UnknownNameError, match="'frying pan'"):
        resolve_target("fryingpan", labels)


@pytest.mark.slow
def test_the_lite_ensemble_is_the_mean_of_its_members_on_real_renders(frypan, renderer):
    from viewvote import RenderSettings, ViewSphere
    from viewvote.networks.zoo.ensembles import ENSEMBLES, resize_square

    ensemble = get_network("efficientnet_lite_ensemble")
    members = [get_network(name) for name in ENSEMBLES["efficientnet_lite_ensemble"]]
    spec = get_network_spec("efficientnet_lite_ensemble")
    assert spec.input_size == 260 and spec.num_params == sum(m.spec.num_params for m in members)
    assert ensemble.labels == members[0].labels and ensemble.weights_id == "+".join(m.weights_id for m in members)
    views = ViewSphere(azimuth_step=90, polar_step=60).views()
    images = np.concatenate([b.images for b in renderer.iter_batches(frypan, views, RenderSettings(size=260))])
    got = ensemble.predict_proba(images)
    # the reference: each member on the views resized to its input (bicubic, as PIL does it), then the mean
    expected = np.mean(
        [
            m.predict_proba([np.asarray(Image.fromarray(im).resize((m.input_size,) * 2, Image.BICUBIC)) for im in images])
            for m in members
        ],
        axis=0,
    )
    np.testing.assert_allclose(got, expected, atol=2e-6)
    np.testing.assert_allclose(got.sum(axis=1), 1, atol=1e-5)
    assert resize_square(images, 260) is images
    assert ensemble.labels[np.bincount(got.argmax(axis=1)).argmax()] == "frying pan"
    with pytest.raises(Exception, match="cannot be given"):
        get_network("efficientnet_lite_ensemble", weights="some.pth")


def test_the_flip_entry_averages_each_view_and_its_mirror(lite0, photos):
    flip = get_network("efficientnet_lite0_flip")
    images = lite0.spec.preprocessing.crop_batch([photos["chelsea"], photos["coffee"]])
    got = flip.predict_proba(images)
    mirrored = np.ascontiguousarray(images[:, :, ::-1])
    np.testing.assert_allclose(got, (lite0.predict_proba(images) + lite0.predict_proba(mirrored)) / 2, atol=2e-6)
    assert flip.weights_id == lite0.weights_id + ":flip" and flip.input_size == lite0.input_size
    assert not np.allclose(
        lite0.predict_proba(images), lite0.predict_proba(mirrored), atol=1e-3
    )  # a flip changes the answer a little
