"""The whole method through the Python API, on real scanned models with real weights."""

import json

import numpy as np
import pytest

from viewvote import ClassificationResult, RenderSettings, UnknownNameError, ViewSphere, classify_model
from viewvote.aggregate.votes import AGGREGATIONS
from viewvote.model import model3d
from viewvote.model.pointcloud import DEFAULT_MAX_POINTS
from viewvote.networks import choice as choice_module
from viewvote.networks import get_network_spec
from viewvote.networks.registry import weights_id_for
from viewvote.pipeline import ModelSource, ViewClassifier
from viewvote.pipeline import classifier as classifier_module
from viewvote.pipeline.classifier import views_key
from viewvote.render.images import view_filename
from viewvote.settings import DEFAULT_AGGREGATION
from viewvote.store import ResultStore


@pytest.mark.slow
def test_bundled_example_is_labelled_a_frying_pan(frypan_path, lite0, renderer, tmp_path):
    result = classify_model(frypan_path, lite0, target="frying pan", out_dir=tmp_path, renderer=renderer)
    assert isinstance(result, ClassificationResult)
    assert result.n_views == 420
    assert result.soft.label == result.majority.label == "frying pan"
    assert result.target.top1_share > 0.6
    # the edge-on ring (polar 90) is the hard one, the paper's observation for flat objects
    by_polar = result.target.top1_share_by_polar
    assert by_polar["90"] < min(by_polar["30"], by_polar["60"])
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["labels"]["majority"] == "frying pan" and saved["n_views"] == 420
    # the answer is the default aggregation's, every aggregation's label beside it
    assert saved["aggregation"] == DEFAULT_AGGREGATION and saved["label"] == saved["labels"][DEFAULT_AGGREGATION] == result.label
    assert list(saved["labels"]) == list(AGGREGATIONS) == list(saved["aggregations"])
    assert saved["aggregations"]["area"]["classes"] == [saved["aggregations"]["area"]["index"]]
    assert sum(saved["votes"].values()) == 420
    assert not list(tmp_path.glob(".checkpoint-*"))


def test_interrupted_run_resumes_without_redoing_views(mug_path, lite0, renderer, tmp_path):
    sphere = ViewSphere(azimuth_step=30)  # 12 x 7 = 84 views
    settings = RenderSettings(size=224)

    class Stop(Exception):
        pass

    def stop_after_two_batches(stage, done, total):
        if done >= 32:
            raise Stop

    with pytest.raises(Stop):
        classify_model(
            mug_path, lite0, sphere, settings, out_dir=tmp_path, batch_size=16, progress=stop_after_two_batches, renderer=renderer
        )
    assert not (tmp_path / "result.json").exists()
    (checkpoint,) = tmp_path.glob(".checkpoint-*")
    shards = sorted(checkpoint.iterdir())  # one append-only shard per batch, named by its first view
    assert [p.name for p in shards] == ["000000000.npy", "000000008.npy", "000000024.npy"]  # a short first batch
    assert [np.load(p).shape for p in shards] == [(8, 1000), (16, 1000), (16, 1000)]

    starts = []
    resumed = classify_model(
        mug_path,
        lite0,
        sphere,
        settings,
        out_dir=tmp_path,
        batch_size=16,
        progress=lambda s, d, t: starts.append(d),
        renderer=renderer,
    )
    assert starts[0] == 40 and starts[-1] == 84
    fresh = classify_model(mug_path, lite0, sphere, settings, batch_size=16, renderer=renderer)
    np.testing.assert_array_equal(resumed.predictions.probabilities, fresh.predictions.probabilities)
    assert resumed.majority == fresh.majority
    assert not list(tmp_path.glob(".checkpoint-*"))


def test_unknown_target_fails_before_rendering(mug_path, lite0):
    with pytest.raises(UnknownNameError, match="coffee mug"):
        classify_model(mug_path, lite0, target="cofee mug")


def test_mug_from_the_side_is_a_cup_or_mug(mug_path, lite0, renderer):
    result = classify_model(
        mug_path, lite0, ViewSphere(azimuth_step=30, min_polar=60, max_polar=90), target="coffee mug, cup", renderer=renderer
    )
    assert result.n_views == 24
    assert result.soft.label in {"coffee mug", "cup"}
    assert result.target.top1_share > 0.6


def test_store_serves_the_second_classification(mug_path, lite0, renderer, tmp_path, monkeypatch):
    sphere, settings = ViewSphere(azimuth_step=90), RenderSettings(size=224)  # 4 x 7 = 28 views
    with ResultStore(tmp_path / "store" / "viewvote.db") as store:
        batches = []
        first = classify_model(
            mug_path, lite0, sphere, settings, target="coffee mug, cup", store=store, renderer=renderer, on_render=batches.append
        )
        assert store.counters() == {"renders": 1, "classifications": 1, "descriptors": 0, "cache_hits": 0}
        assert first.run is not None and first.run.kind == "views" and first.run.n_images == 28
        thumbs = store.get_thumbnails(first.run.cache_key)
        assert thumbs is not None and thumbs.shape == (28, 112, 112, 3)
        np.testing.assert_array_equal(thumbs, np.concatenate([classifier_module.thumbnails_of(b) for b in batches]))

        rendered, loaded = [], []
        load_model = classifier_module.load_model
        monkeypatch.setattr(classifier_module, "load_model", lambda *a, **k: loaded.append(a) or load_model(*a, **k))
        second = classify_model(
            mug_path, lite0, sphere, settings, target="coffee mug, cup", store=store, on_render=rendered.append
        )
        assert store.counters() == {"renders": 1, "classifications": 1, "descriptors": 0, "cache_hits": 1}
        assert rendered == [] and second.run == first.run  # read back: no GL context, no rendering
        assert loaded == []  # nor is the mesh loaded: the model summary comes from the stored run
        monkeypatch.setattr(classifier_module, "load_model", load_model)
        np.testing.assert_array_equal(second.predictions.probabilities, first.predictions.probabilities)
        np.testing.assert_array_equal(second.predictions.polar, first.predictions.polar)
        assert second.to_dict()["model"] == first.to_dict()["model"]
        assert (second.majority, second.soft, second.votes, second.target) == (
            first.majority,
            first.soft,
            first.votes,
            first.target,
        )
        by_name = classify_model(mug_path, "efficientnet_lite0", sphere, settings, store=store)  # same key as the network
        assert by_name.run == first.run and store.counters()["cache_hits"] == 2
        other = classify_model(mug_path, lite0, ViewSphere(azimuth_step=120), settings, store=store, renderer=renderer)
        assert other.run.id != first.run.id and store.counters()["renders"] == 2  # other views: a miss

    (tmp_path / "empty").mkdir()
    monkeypatch.chdir(tmp_path / "empty")
    plain = classify_model(mug_path, lite0, sphere, settings, renderer=renderer)  # no store: nothing written
    assert plain.run is None and list((tmp_path / "empty").iterdir()) == []
    np.testing.assert_allclose(plain.predictions.probabilities, first.predictions.probabilities, atol=1e-6)


def test_saved_views_are_written_on_a_miss_and_on_a_store_hit(mug_path, lite0, renderer, tmp_path):
    sphere, settings = ViewSphere(azimuth_step=120), RenderSettings(size=64)  # 3 x 7 = 21 views
    names = {view_filename(v) for v in sphere.views()}
    with ResultStore(tmp_path / "viewvote.db") as store:
        for out, hits in ((tmp_path / "miss", 0), (tmp_path / "hit", 1)):
            classify_model(mug_path, lite0, sphere, settings, out_dir=out, save_views=True, store=store, renderer=renderer)
            assert store.counters()["cache_hits"] == hits and store.counters()["renders"] == 1
            written = list((out / "views").glob("*.png"))
            assert len(written) == 21 and {p.name for p in written} == names


def test_a_store_miss_hashes_the_model_files_once(mug_path, lite0, renderer, tmp_path, monkeypatch):
    hashed = []
    file_hash = model3d._file_hash
    monkeypatch.setattr(model3d, "_file_hash", lambda paths: hashed.append(paths) or file_hash(paths))
    with ResultStore(tmp_path / "viewvote.db") as store:
        result = classify_model(mug_path, lite0, ViewSphere(azimuth_step=180, polar_step=90), store=store, renderer=renderer)
    assert len(hashed) == 1 and result.model["sha256"] == model3d.model_sha256(mug_path)


def test_max_points_enters_the_views_key_only_when_not_the_default(mug_path):
    sphere, settings = ViewSphere(), RenderSettings(size=224)
    default, default_settings = views_key(ModelSource(mug_path), sphere, settings, "efficientnet_lite0", "w")
    same, _ = views_key(ModelSource(mug_path, max_points=DEFAULT_MAX_POINTS), sphere, settings, "efficientnet_lite0", "w")
    fewer, fewer_settings = views_key(ModelSource(mug_path, max_points=1000), sphere, settings, "efficientnet_lite0", "w")
    assert "max_points" not in default_settings and same == default
    assert fewer_settings["max_points"] == 1000 and fewer != default


def test_weights_ids_of_names_are_those_of_the_built_networks(lite0, tmp_path, monkeypatch):
    classifier = ViewClassifier()
    assert classifier.weights_id("efficientnet_lite0") == lite0.weights_id == get_network_spec("efficientnet_lite0").weights_id
    spec = get_network_spec("efficientnet_lite0")
    assert ViewClassifier(runtime="openvino-bf16").weights_id(spec.name) == weights_id_for(spec, None, "openvino-bf16")
    assert weights_id_for(spec, None, "openvino-bf16") == f"{spec.weights_id}@openvino-bf16"
    weights = tmp_path / "w.pth"
    weights.write_bytes(b"weights")
    reads = []
    rule = choice_module.weights_id_for
    monkeypatch.setattr(choice_module, "weights_id_for", lambda *a, **k: reads.append(a) or rule(*a, **k))
    with_file = ViewClassifier(weights={spec.name: weights})
    first, second = with_file.weights_id(spec.name), with_file.weights_id(spec.name)
    assert first == second and first.startswith("file:w.pth:") and len(reads) == 1  # hashed once per name
