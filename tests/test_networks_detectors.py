"""COCO detectors as classifiers: the label set, the detections -> class-score reduction, the full
detector path on a rendered view (random weights: no detector weights exist offline), weights resolution."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

import viewvote
from viewvote import SettingsError, ViewvoteError, WeightsUnavailableError, get_network, list_networks
from viewvote._extras import available
from viewvote.model.examples import get_example
from viewvote.networks import get_labels, get_network_spec
from viewvote.networks.zoo import detectors
from viewvote.networks.zoo.detectors import Detections, coco91_to_80, coco_labels, detections_to_class_scores

RCNN_FILES = {
    "maskrcnn_resnet50_fpn": "maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth",
    "fasterrcnn_resnet50_fpn": "fasterrcnn_resnet50_fpn_coco-258fb6c6.pth",
}
needs_yolo = pytest.mark.skipif(not available("ultralytics"), reason="the yolo extra is not installed")


@pytest.fixture(scope="module")
def view() -> np.ndarray:
    """One real render of the bundled frying pan, 320 x 320."""
    model = viewvote.load_model(get_example().path)
    views = viewvote.ViewSphere(azimuth_step=180, max_polar=90).views()[:1]
    return viewvote.render_views(model, views, viewvote.RenderSettings(size=320)).images


@pytest.fixture(scope="module")
def maskrcnn():
    return get_network("maskrcnn_resnet50_fpn", random_weights=True, max_detections=8)


@pytest.fixture(scope="module")
def fasterrcnn():
    return get_network("fasterrcnn_resnet50_fpn", random_weights=True, max_detections=8)


# ---------------------------------------------------------------- labels


def test_coco_label_set_has_the_80_classes():
    labels = get_labels("coco")
    assert labels == coco_labels() and len(labels) == 80 and len(set(labels)) == 80
    assert labels[0] == "person" and labels[79] == "toothbrush" and "N/A" not in labels and "__background__" not in labels


def test_torchvision_91_slots_map_onto_the_80():
    from torchvision.models._meta import _COCO_CATEGORIES

    table = coco91_to_80()
    assert table.shape == (91,) and table[0] == -1 and table[1] == 0 and table[90] == 79
    assert [i for i, name in enumerate(_COCO_CATEGORIES) if table[i] < 0] == [
        i for i, name in enumerate(_COCO_CATEGORIES) if name in ("N/A", "__background__")
    ]
    for slot, index in enumerate(table):
        if index >= 0:
            assert coco_labels()[index] == _COCO_CATEGORIES[slot]


@needs_yolo
def test_ultralytics_coco_names_are_the_same_80_in_the_same_order():
    from pathlib import Path

    import ultralytics
    import yaml

    names = yaml.safe_load((Path(ultralytics.__file__).parent / "cfg" / "datasets" / "coco.yaml").read_text())["names"]
    assert tuple(names[i] for i in range(80)) == coco_labels()


def test_registry_entries():
    names = set(list_networks())
    assert {"maskrcnn_resnet50_fpn", "fasterrcnn_resnet50_fpn", "yolov8n", "yolo11x"} <= names
    for name, file in RCNN_FILES.items():
        spec = get_network_spec(name)
        assert spec.kind == "detector" and spec.label_set == "coco" and spec.num_classes == 80 and spec.extra is None
        assert spec.weights_id == file and spec.input_size == 800 and spec.preprocessing.crop_pct == 1.0
    yolo = get_network_spec("yolov8n")
    assert yolo.extra == "yolo" and yolo.kind == "detector" and yolo.input_size == 640 and yolo.weights_id == "yolov8n.pt"
    assert "AGPL-3.0" in yolo.source and "AGPL-3.0" in detectors.__doc__ and "AGPL-3.0" in yolo.weights_hint


# ---------------------------------------------------------------- the reduction


def test_class_score_is_the_best_confidence_per_class():
    scores = detections_to_class_scores(np.array([2, 0, 2, 5]), np.array([0.3, 0.9, 0.7, 0.1]), 6)
    assert scores.dtype == np.float32
    np.testing.assert_allclose(scores, [0.9, 0, 0.7, 0, 0, 0.1], atol=1e-7)


def test_no_detections_give_zeros_and_unmapped_labels_are_ignored():
    np.testing.assert_array_equal(detections_to_class_scores(np.zeros(0, int), np.zeros(0), 80), np.zeros(80, np.float32))
    np.testing.assert_allclose(detections_to_class_scores([-1, 3, -1], [0.99, 0.2, 0.5], 4), [0, 0, 0, 0.2], atol=1e-7)


def test_reduction_rejects_bad_detections():
    with pytest.raises(ValueError, match="2 labels but 1 scores"):
        detections_to_class_scores([1, 2], [0.5], 80)
    with pytest.raises(ValueError, match="out of range"):
        detections_to_class_scores([80], [0.5], 80)


def test_torchvision_output_to_detections_maps_labels_and_drops_na():
    output = {
        "boxes": torch.tensor([[0, 0, 10, 10], [5, 5, 20, 20], [1, 1, 2, 2]], dtype=torch.float32),
        "labels": torch.tensor([1, 12, 90]),  # person, N/A, toothbrush
        "scores": torch.tensor([0.8, 0.95, 0.4]),
        "masks": torch.tensor([0.2, 0.6, 0.9]).reshape(3, 1, 1, 1).expand(3, 1, 4, 4).clone(),
    }
    d = detectors._to_detections(output, keep_masks=True)
    assert len(d) == 2 and d.labels.tolist() == [0, 79]
    np.testing.assert_allclose(d.scores, [0.8, 0.4])
    assert d.boxes.shape == (2, 4) and d.masks.shape == (2, 4, 4) and d.masks.dtype == bool
    assert not d.masks[0].any() and d.masks[1].all()
    expected = np.zeros(80, np.float32)
    expected[[0, 79]] = [0.8, 0.4]
    np.testing.assert_allclose(d.class_scores(), expected)
    assert detectors._to_detections(output, keep_masks=False).masks is None


# ---------------------------------------------------------------- the full path, random weights


def _check_detector_output(net, view: np.ndarray, masks: bool) -> None:
    p = net.predict_proba(view)
    assert p.shape == (1, 80) and p.dtype == np.float32 and np.isfinite(p).all()
    assert ((p >= 0) & (p <= 1)).all()
    (d,) = net.runner.last_detections
    assert isinstance(d, Detections) and d.boxes.shape == (len(d), 4) and d.scores.shape == (len(d),)
    assert ((d.labels >= 0) & (d.labels < 80)).all() and len(d) <= 8
    if len(d):
        assert d.boxes.max() <= net.input_size + 1e-3  # pixels of the 800 px network input
    if masks:
        assert d.masks is not None and d.masks.shape == (len(d), net.input_size, net.input_size) and d.masks.dtype == bool
    else:
        assert d.masks is None
    np.testing.assert_allclose(p[0], d.class_scores())


@pytest.mark.slow
def test_mask_rcnn_on_a_rendered_view(maskrcnn, view):
    assert maskrcnn.labels == coco_labels() and maskrcnn.input_size == 800
    _check_detector_output(maskrcnn, view, masks=True)


@pytest.mark.slow
def test_faster_rcnn_on_a_rendered_view(fasterrcnn, view):
    _check_detector_output(fasterrcnn, view, masks=False)


def test_rcnn_architecture_is_torchvisions_for_its_coco_weights():
    from torchvision.models.detection import FasterRCNN_ResNet50_FPN_Weights, MaskRCNN_ResNet50_FPN_Weights
    from torchvision.ops.misc import FrozenBatchNorm2d

    enums = (MaskRCNN_ResNet50_FPN_Weights, FasterRCNN_ResNet50_FPN_Weights)
    for entry, weights in zip(detectors.RCNN_DETECTORS, enums, strict=True):
        model = detectors.build_rcnn_architecture(entry)
        assert sum(p.numel() for p in model.parameters()) == weights.COCO_V1.meta["num_params"]
        assert any(isinstance(m, FrozenBatchNorm2d) for m in model.modules())
        assert model.transform.min_size == (800,) and model.roi_heads.score_thresh == 0.05
        assert weights.COCO_V1.url.endswith(RCNN_FILES[entry.name])


@pytest.mark.slow
def test_rcnn_weights_from_the_torch_cache_and_an_explicit_file(fasterrcnn, view, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    spec = get_network_spec("fasterrcnn_resnet50_fpn")
    assert spec.availability().startswith("missing (offline)")
    path = tmp_path / "hub" / "checkpoints" / RCNN_FILES["fasterrcnn_resnet50_fpn"]
    path.parent.mkdir(parents=True)
    torch.save(fasterrcnn.module.state_dict(), path)
    assert spec.availability() == "present"
    for net in (get_network(spec.name, max_detections=8), get_network(spec.name, weights=path, max_detections=8)):
        ours, theirs = net.module.state_dict(), fasterrcnn.module.state_dict()
        assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)
        assert {m.eps for m in net.module.modules() if hasattr(m, "eps") and type(m).__name__ == "FrozenBatchNorm2d"} == {0.0}


def test_offline_missing_rcnn_weights_error_names_file_and_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    with pytest.raises(WeightsUnavailableError) as info:
        get_network("maskrcnn_resnet50_fpn")
    message = str(info.value)
    assert "\n" not in message and RCNN_FILES["maskrcnn_resnet50_fpn"] in message
    assert str(tmp_path / "hub" / "checkpoints") in message


def test_foreign_rcnn_weights_fail_in_one_line(tmp_path):
    bad = tmp_path / "bad.pth"
    torch.save({"conv.weight": torch.zeros(1)}, bad)
    with pytest.raises(WeightsUnavailableError, match="does not match fasterrcnn_resnet50_fpn") as info:
        get_network("fasterrcnn_resnet50_fpn", weights=bad)
    assert "\n" not in str(info.value)
    with pytest.raises(SettingsError, match="not both"):
        get_network("fasterrcnn_resnet50_fpn", weights=bad, random_weights=True)


# ---------------------------------------------------------------- YOLO


@pytest.fixture(scope="module")
def yolo():
    return get_network("yolov8n", random_weights=True, score_threshold=0.0, max_detections=8)


@needs_yolo
def test_yolo_on_a_rendered_view(yolo, view):
    assert yolo.input_size == 640 and yolo.runtime == "ultralytics"
    p = yolo.predict_proba(view)
    assert p.shape == (1, 80) and p.dtype == np.float32 and np.isfinite(p).all()
    (d,) = yolo.runner.last_detections
    assert 0 < len(d) <= 8 and d.boxes.shape == (len(d), 4) and d.masks is None  # threshold 0: random weights detect
    assert ((d.labels >= 0) & (d.labels < 80)).all()
    np.testing.assert_allclose(p[0], d.class_scores())


@needs_yolo
def test_yolo_weights_from_the_cache_and_an_explicit_file(yolo, view, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    monkeypatch.setenv("VIEWVOTE_OFFLINE", "1")
    with pytest.raises(WeightsUnavailableError) as info:
        get_network("yolov8n")
    message = str(info.value)
    assert "\n" not in message and "yolov8n.pt" in message and str(tmp_path / "hub" / "checkpoints") in message
    path = tmp_path / "hub" / "checkpoints" / "yolov8n.pt"
    path.parent.mkdir(parents=True)
    yolo.runner.model.save(path)  # Ultralytics' own checkpoint format (fp16)
    reference = yolo.predict_proba(view)
    for net in (
        get_network("yolov8n", score_threshold=0.0, max_detections=8),
        get_network("yolov8n", weights=path, score_threshold=0.0, max_detections=8),
    ):
        np.testing.assert_allclose(net.predict_proba(view), reference, atol=1e-3)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    with pytest.raises(WeightsUnavailableError, match="not an Ultralytics YOLO checkpoint") as info:
        get_network("yolov8n", weights=bad)
    assert "\n" not in str(info.value)


def test_missing_yolo_extra_is_named_with_its_licence(monkeypatch):
    monkeypatch.setitem(sys.modules, "ultralytics", None)
    assert get_network_spec("yolov8n").availability() == "needs extra: pip install 'viewvote[yolo]' (Ultralytics, AGPL-3.0)"
    with pytest.raises(ViewvoteError, match=r"Ultralytics, AGPL-3.0.*pip install 'viewvote\[yolo\]'"):
        get_network("yolov8n", random_weights=True)


def test_zoo_modules_import_without_their_extras():
    """keras, open_clip and ultralytics absent: the entries are listed and say which extra they need."""
    script = textwrap.dedent("""
        import sys
        for name in ("keras", "open_clip", "ultralytics"):
            sys.modules[name] = None  # import fails, find_spec gives None
        from viewvote import ViewvoteError, get_network, list_networks
        from viewvote.networks import get_network_spec
        names = set(list_networks())
        assert {"keras_resnet50", "yolov8n", "clip_vit_b32", "maskrcnn_resnet50_fpn"} <= names, names
        for name, extra in (("keras_resnet50", "keras"), ("yolov8n", "yolo"), ("clip_vit_b32", "clip")):
            assert get_network_spec(name).extra == extra
            assert f"viewvote[{extra}]" in get_network_spec(name).availability()
            try:
                get_network(name, random_weights=True)
            except ViewvoteError as exc:
                assert f"viewvote[{extra}]" in str(exc), exc
            else:
                raise AssertionError(name)
        print("ok")
    """)
    env = {**os.environ, "VIEWVOTE_OFFLINE": "1"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]
