"""Predictions: classifying real rendered views and photos, and the npz round trip."""

import numpy as np

from viewvote import Predictions, RenderSettings, ViewSphere, classify_batches, classify_images


def test_classify_batches_keeps_view_angles(renderer, lite0, frypan):
    views = ViewSphere(azimuth_step=90).views()  # 4 x 7 = 28
    batches = renderer.iter_batches(frypan, views, RenderSettings(size=224), batch_size=10)
    seen = []
    classified = []
    preds = classify_batches(
        lite0, batches, batch_size=8, on_batch=seen.append, on_classified=lambda b, p: classified.append((len(b), p))
    )
    assert preds.probabilities.shape == (28, 1000) and sum(seen) == 28
    assert [n for n, _ in classified] == [10, 10, 8]  # once per render batch, with its scores
    np.testing.assert_array_equal(np.concatenate([p for _, p in classified]), preds.probabilities)
    np.testing.assert_array_equal(preds.polar, [v.polar for v in views])
    np.testing.assert_array_equal(preds.azimuth_index, [v.azimuth_index for v in views])
    side = preds.polar == 60
    assert (np.array(preds.top1_labels())[side] == "frying pan").mean() >= 0.75


def test_predictions_round_trip(tmp_path, lite0, photos):
    preds = classify_images(lite0, [photos["coffee"], photos["chelsea"]])
    assert np.isnan(preds.azimuth).all() and (preds.polar_index == -1).all()
    preds.save(tmp_path / "p.npz")
    back = Predictions.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.probabilities, preds.probabilities)
    assert back.labels == preds.labels and back.network == "efficientnet_lite0"
    assert back.weights_id == preds.weights_id == "efficientnet-lite0-57934424.pth"
    cup = [preds.labels.index("espresso"), preds.labels.index("cup")]
    np.testing.assert_allclose(back.target_score(cup), preds.probabilities[:, cup].sum(axis=1), rtol=1e-6)
