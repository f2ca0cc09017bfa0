"""The openvino-int8 runtime: EfficientNet-Lite0 quantized by NNCF on renders, validated, cached, refused when it disagrees."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viewvote import RenderSettings, ViewSphere, get_network, render_views
from viewvote.aggregate.votes import majority_vote
from viewvote.networks import get_network_spec
from viewvote.networks.registry import weights_id_for
from viewvote.networks.runtimes import ArtifactValidationError, auto_candidates, available_runtimes, make_runner, quantize
from viewvote.networks.runtimes.validate import INT8_MIN_AGREEMENT, bundled_renders
from viewvote.settings import RuntimeName


@pytest.fixture(scope="module")
def int8_net(module_cache: Path):
    return get_network("efficientnet_lite0", runtime="openvino-int8")


def test_the_bundled_renders_split_by_model_and_resize() -> None:
    calibration, validation = bundled_renders(224, "calibration"), bundled_renders(224, "validation")
    manifest = json.loads((quantize.CALIBRATION_FILE.with_name("manifest.json")).read_text())
    splits = [m["split"] for m in manifest["models"]]
    per_model = manifest["views_per_model"]
    assert (
        len(calibration) == splits.count("calibration") * per_model and len(validation) == splits.count("validation") * per_model
    )
    assert calibration.dtype == np.uint8 and calibration.shape[1:] == (224, 224, 3) and not calibration.flags.writeable
    assert len({m["sha256"] for m in manifest["models"]}) == len(splits)  # distinct models, no copy in both halves
    white = (calibration >= 250).all(axis=-1).mean(axis=(1, 2))
    assert 0.3 < white.mean() < 0.98  # objects on the white background, none empty
    resized = bundled_renders(260, "validation")
    assert resized.shape == (len(validation), 260, 260, 3)
    assert abs(float(resized.mean()) - float(validation.mean())) < 2
    with pytest.raises(ValueError, match="split must be one of"):
        bundled_renders(224, "test")


def test_int8_is_validated_on_renders_and_agrees_on_the_bundled_scan(int8_net, module_cache: Path, frypan) -> None:
    runner = int8_net.runner
    assert int8_net.runtime == runner.runtime == RuntimeName.OPENVINO_INT8 and runner.precision == "int8"
    record = runner.validation
    assert record["passed"] and record["n"] == len(bundled_renders(224, "validation")) and record["precision"] == "int8"
    assert INT8_MIN_AGREEMENT <= record["top1_agreement"] <= 1 and 0 < record["max_abs_prob_diff"] < 0.5
    (stored,) = module_cache.glob("runtimes/efficientnet_lite0/openvino-int8-*/validation-int8-cpu.json")
    assert json.loads(stored.read_text()) == record
    views = render_views(frypan, ViewSphere(azimuth_step=12).views(), RenderSettings(size=224)).images
    fp32 = get_network("efficientnet_lite0", runtime="openvino").predict_proba(views)
    int8 = int8_net.predict_proba(views)
    assert (fp32.argmax(1) == int8.argmax(1)).mean() >= 0.95
    labels = int8_net.labels
    assert majority_vote(int8, labels).label == majority_vote(fp32, labels).label == "frying pan"


def test_int8_results_are_cached_apart_from_fp32() -> None:
    spec = get_network_spec("efficientnet_lite0")
    assert weights_id_for(spec, None, "openvino-int8") == f"{spec.weights_id}@openvino-int8"
    assert weights_id_for(spec, None, "openvino") == spec.weights_id


def test_a_later_process_uses_the_prepared_int8_model_without_torch(int8_net, module_cache: Path) -> None:
    code = (
        "import sys; from viewvote.networks import get_network_spec; "
        "from viewvote.networks.runtimes import prepared_runner; "
        "r = prepared_runner(get_network_spec('efficientnet_lite0'), 'openvino-int8'); "
        "print(r.runtime, r.precision, 'torch' in sys.modules)"
    )
    env = {**os.environ, "VIEWVOTE_CACHE": str(module_cache)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300, check=True)
    assert done.stdout.split() == ["openvino-int8", "int8", "False"]


def test_an_int8_model_below_the_agreement_bound_is_refused(int8_net, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Calibrated on blank white images, the activation ranges are wrong: validation must refuse the model."""

    def blank_calibration(size: int, split: str) -> np.ndarray:
        return np.full((8, size, size, 3), 255, np.uint8) if split == "calibration" else bundled_renders(size, split)

    monkeypatch.setattr(quantize, "bundled_renders", blank_calibration)
    module = int8_net.module
    with pytest.raises(
        ArtifactValidationError, match=r"openvino-int8 int8 model disagrees .*needed: top-1 agreement at least 0\.95"
    ):
        make_runner(module, get_network_spec("efficientnet_lite0"), "openvino-int8", cache_dir=tmp_path)
    (stored,) = tmp_path.glob("efficientnet_lite0/openvino-int8-*/validation-int8-cpu.json")
    record = json.loads(stored.read_text())
    assert record["passed"] is False and record["top1_agreement"] < INT8_MIN_AGREEMENT


def test_int8_is_a_named_runtime_that_auto_never_picks() -> None:
    assert RuntimeName.OPENVINO_INT8 in available_runtimes()
    assert RuntimeName.OPENVINO_INT8 not in auto_candidates("cpu")


def test_without_nncf_the_int8_runtime_says_what_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, int8_net) -> None:
    monkeypatch.setitem(sys.modules, "nncf", None)
    with pytest.raises(Exception, match=r"nncf.*pip install 'viewvote\[int8\]'"):
        make_runner(int8_net.module, get_network_spec("efficientnet_lite0"), "openvino-int8", cache_dir=tmp_path)
