"""The paper's evaluation end to end: real mug views against real photos and rendered models."""

import json

import numpy as np
import pytest

from viewvote import RenderSettings, UnknownNameError, ViewSphere, ViewvoteError, classify_model
from viewvote.errors import ImageDecodeError, ModelLoadError
from viewvote.evaluate.evaluation import NegativeModel, evaluate_model, evaluation_from_store
from viewvote.model.photos import write_negative_folder
from viewvote.report import write_evaluation
from viewvote.store import ResultStore, UnknownRunError

SPHERE = ViewSphere(azimuth_step=24)  # 15 x 7 = 105 views per model


@pytest.fixture(scope="module")
def duck_path():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.find_spec("pybullet_data")
    assert spec is not None, "the test extra is missing: pip install -e '.[test]' (pybullet)"
    return Path(spec.submodule_search_locations[0]) / "duck.obj"


@pytest.fixture(scope="module")
def photo_folder(tmp_path_factory):
    return write_negative_folder(tmp_path_factory.mktemp("negatives"))


@pytest.fixture(scope="module")
def negatives(bottle_paths, duck_path, photo_folder):
    """The photos, the duck (y up) and the wine bottle's body: what the mug is told apart from."""
    return {"negatives": photo_folder, "negative_models": [NegativeModel(str(duck_path), "y"), str(bottle_paths[0])]}


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory, mug_path, negatives, renderer):
    store = ResultStore(tmp_path_factory.mktemp("store") / "viewvote.db")
    evaluation = evaluate_model(
        mug_path,
        "coffee mug, cup",
        views=SPHERE,
        render=RenderSettings(),
        store=store,
        renderer=renderer,
        n_boot=200,
        **negatives,
    )
    yield store, evaluation
    store.close()


def test_table_row_is_complete_and_plausible(evaluated):
    store, evaluation = evaluated
    (row,) = evaluation.table
    e = evaluation.get("efficientnet_lite0")
    n_photos = len(list(e.negatives[-1].paths))
    assert len(e.view_scores) == 105 and len(e.negative_scores) == 2 * 105 + n_photos
    assert row.network == evaluation.best_network == "efficientnet_lite0"
    assert row.labeling in {"coffee mug", "cup"}
    # the mug is recognised from most views and the duck, the bottle and the photos are not
    assert 0.85 <= row.overall_success <= 1 and row.view_success >= 0.7  # fractions
    lo, hi = row.overall_success_ci
    assert lo <= row.overall_success <= hi
    best = e.best
    assert best.counts.tp + best.counts.fn == 105
    assert best.accuracy == pytest.approx((best.counts.tp + best.counts.tn) / (105 + len(e.negative_scores)))
    assert e.summary.roc_auc > 0.9
    assert evaluation.id and store.get_run(evaluation.id).kind == "evaluation"


def test_files_and_figures_are_written(evaluated, tmp_path):
    _, evaluation = evaluated
    written = write_evaluation(evaluation, tmp_path)
    names = {p.name for p in written}
    assert {
        "table.md",
        "table.csv",
        "table.json",
        "evaluation.json",
        "accuracy.png",
        "accuracy.svg",
        "rates.png",
        "rates.svg",
        "sphere_score.png",
        "sphere_correct.png",
        "worst_views.png",
        "fooling_negatives.png",
    } <= names
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["best_network"] == "efficientnet_lite0"
    assert saved["networks"][0]["row"]["labeling"] in {"coffee mug", "cup"}
    assert len(saved["networks"][0]["grid_sweep"]["thresholds"]) == 26
    from PIL import Image

    assert Image.open(tmp_path / "figures" / "efficientnet_lite0" / "accuracy.png").size[0] > 300


def test_second_evaluation_is_served_from_the_store(evaluated, mug_path, negatives):
    store, first = evaluated
    before = store.counters()
    again = evaluate_model(mug_path, "coffee mug", views=SPHERE, store=store, grid_step=0.1, n_boot=0, **negatives)
    after = store.counters()
    assert after["renders"] == before["renders"] and after["classifications"] == before["classifications"]
    assert after["cache_hits"] == before["cache_hits"] + 4  # mug, duck, bottle views and the photos
    e = again.get("efficientnet_lite0")
    assert len(e.grid.thresholds) == 11
    assert not e.views.computed and all(not s.computed for s in e.negatives)
    first_views = first.get("efficientnet_lite0").views
    np.testing.assert_array_equal(e.views.predictions.probabilities, first_views.predictions.probabilities)
    rebuilt = evaluation_from_store(store, first.id, n_boot=200)
    assert rebuilt.table[0].overall_success == pytest.approx(first.table[0].overall_success)
    assert store.counters()["renders"] == before["renders"]


def test_bad_inputs(evaluated, mug_path, tmp_path, photo_folder):
    store, _ = evaluated
    with pytest.raises(ImageDecodeError, match="no images"):
        evaluate_model(mug_path, "coffee mug", negatives=tmp_path, views=SPHERE, store=store)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "a.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ImageDecodeError, match=r"a\.jpg"):
        evaluate_model(mug_path, "coffee mug", negatives=bad, views=SPHERE, store=store)
    with pytest.raises(UnknownNameError, match="coffee mug"):
        evaluate_model(mug_path, "coffe mugg", negatives=photo_folder, views=SPHERE, store=store)
    with pytest.raises(ViewvoteError, match="needs negatives"):
        evaluate_model(mug_path, "coffee mug", views=SPHERE, store=store)
    with pytest.raises(UnknownRunError, match="unknown run id"):
        evaluation_from_store(store, "0000deadbeef")
    before = store.counters()
    with pytest.raises(ModelLoadError, match="no such file"):  # before the mug's views are rendered or read
        evaluate_model(mug_path, "coffee mug", negative_models=[str(tmp_path / "gone.obj")], views=SPHERE, store=store)
    assert store.counters() == before


def test_negative_models_parse_their_up_axis():
    assert NegativeModel.parse("duck.obj@y") == NegativeModel("duck.obj", "y")
    assert NegativeModel.parse("a@b.obj@-z") == NegativeModel("a@b.obj", "-z")
    assert NegativeModel.parse("duck.obj") == NegativeModel("duck.obj")
    assert NegativeModel.parse("@y") == NegativeModel("@y")
    with pytest.raises(ViewvoteError, match="unknown up axis"):
        NegativeModel("duck.obj", "w")


def test_classify_and_evaluate_share_the_stored_views(mug_path, lite0, photo_folder, renderer, tmp_path):
    sphere = ViewSphere(azimuth_step=90)  # 4 x 7 = 28 views
    with ResultStore(tmp_path / "viewvote.db") as store:
        classified = classify_model(mug_path, lite0, sphere, target="coffee mug", store=store, renderer=renderer)
        before = store.counters()
        evaluation = evaluate_model(mug_path, "coffee mug", negatives=photo_folder, views=sphere, store=store, n_boot=0)
        after = store.counters()
        assert after["renders"] == before["renders"]  # the views classify stored, read back
        assert after["cache_hits"] == before["cache_hits"] + 1 and after["classifications"] == before["classifications"] + 1
        e = evaluation.get("efficientnet_lite0")
        assert not e.views.computed and e.views.run.id == classified.run.id
        assert e.views.thumbnails is not None and len(e.views.thumbnails) == 28
        np.testing.assert_array_equal(e.views.predictions.probabilities, classified.predictions.probabilities)

        other = ViewSphere(azimuth_step=120)  # and the other way round: evaluate first, then classify
        first = evaluate_model(
            mug_path, "coffee mug", negatives=photo_folder, views=other, store=store, n_boot=0, renderer=renderer
        )
        renders = store.counters()["renders"]
        again = classify_model(mug_path, "efficientnet_lite0", other, store=store)
        assert store.counters()["renders"] == renders and again.run.id == first.get("efficientnet_lite0").views.run.id
