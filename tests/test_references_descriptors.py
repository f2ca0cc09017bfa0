"""Descriptor math against hand-computed cases: pooling, centring, normalisation, label scores."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from viewvote.aggregate.votes import solid_angle_weights
from viewvote.references.descriptors import ViewFeatures, centred, l2_normalise, label_scores, pool_views, similarities


def test_mean_pooling_of_unit_views_by_hand() -> None:
    views = np.array([[3.0, 4.0], [0.0, 2.0]])  # unit: (0.6, 0.8) and (0, 1)
    assert pool_views(views) == pytest.approx([0.3, 0.9])
    assert pool_views(views, normalise_views=False) == pytest.approx([1.5, 3.0])
    assert pool_views(views, np.array([3.0, 1.0])) == pytest.approx([0.45, 0.85])  # (3 * 0.6 + 0) / 4, (3 * 0.8 + 1) / 4


def test_max_pooling_is_mvcnn_element_wise() -> None:
    views = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    assert pool_views(views, how="max") == pytest.approx([1.0, 0.6, 0.8])
    assert pool_views(views, np.array([1.0, 0.0]), how="max") == pytest.approx([1.0, 0.6, 0.8])  # weights do not apply


def test_pooling_refuses_what_is_not_views() -> None:
    with pytest.raises(ValueError, match="V >= 1"):
        pool_views(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="weights"):
        pool_views(np.ones((2, 3)), np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="unknown pooling"):
        pool_views(np.ones((2, 3)), how="median")


def test_cl2n_centres_then_scales_to_unit_length() -> None:
    x = np.array([[2.0, 1.0], [0.0, 3.0]])
    mean = np.array([1.0, 1.0])
    assert centred(x, mean) == pytest.approx(np.array([[1.0, 0.0], [-1.0, 2.0] / np.sqrt(5)]))
    assert centred(np.zeros((1, 2)), None) == pytest.approx(np.zeros((1, 2)))  # a zero vector stays zero


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, (5, 4), elements=st.floats(-10, 10)), arrays(np.float64, (3, 4), elements=st.floats(-10, 10)))
def test_similarities_are_scipy_cosines(a: np.ndarray, b: np.ndarray) -> None:
    from scipy.spatial.distance import cdist

    ua, ub = l2_normalise(a), l2_normalise(b)
    nonzero = (np.linalg.norm(a, axis=1) > 1e-6)[:, None] & (np.linalg.norm(b, axis=1) > 1e-6)[None, :]
    expected = 1 - cdist(a, b, "cosine")
    assert similarities(ua, ub)[nonzero] == pytest.approx(expected[nonzero], abs=1e-9)


def test_label_scores_take_each_labels_nearest_reference() -> None:
    sim = np.array([[0.1, 0.9, 0.3], [0.8, 0.2, 0.5]])
    out = label_scores(sim, ["mug", "pan", "mug"], ["mug", "pan"])
    assert out == pytest.approx(np.array([[0.3, 0.9], [0.8, 0.2]]))


def test_view_features_pool_by_solid_angle() -> None:
    polar = np.array([0.0, 90.0, 90.0, 180.0])
    features = np.eye(4, dtype=np.float32)
    f = ViewFeatures(features, polar, np.zeros(4), "net", "w", "penultimate")
    w = solid_angle_weights(polar)
    assert f.descriptor() == pytest.approx(w / w.sum())
    assert f.descriptor(area_weighted=False) == pytest.approx(np.full(4, 0.25))
