"""Matching and the unknown threshold against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from viewvote.references.match import Match, calibrate_threshold, label_similarities, loo_scores, rank_labels


def _unit(*rows: list[float]) -> np.ndarray:
    x = np.array(rows, np.float64)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_nearest_and_centroid_scores() -> None:
    refs = _unit([1, 0], [0, 1], [1, 1])
    query = _unit([1, 0.2])
    labels = ["a", "b", "a"]
    nearest = label_similarities(query, refs, labels, ["a", "b"], "nearest")[0]
    assert nearest == pytest.approx([query[0] @ refs[0], query[0] @ refs[1]])
    centroid = label_similarities(query, refs, labels, ["a", "b"], "centroid")[0]
    c = (refs[0] + refs[2]) / np.linalg.norm(refs[0] + refs[2])
    assert centroid == pytest.approx([query[0] @ c, query[0] @ refs[1]])


def test_leave_one_out_scores_by_hand() -> None:
    refs = _unit([1, 0], [0.8, 0.6], [0, 1])
    known, unknown = loo_scores(refs, ["a", "a", "b"])
    assert known == pytest.approx([0.8, 0.8])  # each 'a' to the other 'a'; 'b' has no other
    assert unknown == pytest.approx([0.0, 0.6, 0.6])  # the best of the other labels
    _, grouped = loo_scores(refs, ["a", "a", "b"], groups=["g", "g", "h"])
    assert grouped == pytest.approx([0.0, 0.6, 0.6])


def test_threshold_marks_the_share_below_it() -> None:
    scores = np.linspace(0, 1, 11)
    t = calibrate_threshold(scores, 0.9)
    assert (scores < t).mean() == pytest.approx(10 / 11)
    assert calibrate_threshold(scores, 0.0) == -1.0
    assert calibrate_threshold(np.array([]), 0.9) == -1.0


def test_ranking_and_the_result_block() -> None:
    ranking = rank_labels(np.array([0.2, 0.9, 0.9, 0.1]), ["d", "b", "a", "c"], n=3)
    assert ranking == [("a", 0.9), ("b", 0.9), ("d", 0.2)]  # ties by name
    block = Match("a", 0.9, False, 0.5, "a (1)", ranking).to_dict()
    assert block["label"] == "a" and block["next"] == [{"label": "b", "similarity": 0.9}, {"label": "d", "similarity": 0.2}]
