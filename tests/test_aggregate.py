"""Aggregations checked against independent references (Counter, numpy, scipy)."""

import itertools
from collections import Counter

import numpy as np
import pytest
from scipy.stats import gmean

from viewvote import Predictions, SettingsError, log_vote, majority_vote, soft_vote, top_k, vote_counts
from viewvote.aggregate import aggregate_all, summarize_target

LABELS = tuple(f"class{i}" for i in range(6))


def _probs(seed: int, n: int = 50, c: int = 6) -> np.ndarray:
    logits = np.random.default_rng(seed).normal(size=(n, c)) * 2
    p = np.exp(logits)
    return (p / p.sum(axis=1, keepdims=True)).astype(np.float32)


@pytest.mark.parametrize("seed", range(5))
def test_majority_vote_is_the_mode_of_top1_labels(seed):
    p = _probs(seed)
    counts = Counter(p.argmax(axis=1).tolist())
    vote = majority_vote(p, LABELS)
    top = max(counts.values())
    assert counts[vote.index] == top
    assert vote.score == pytest.approx(top / len(p))
    second = sorted(counts.values(), reverse=True)[1] if len(counts) > 1 else 0
    assert vote.margin == pytest.approx((top - second) / len(p))
    # the reference order: most votes first, ties to the higher mean probability, then the lower index
    mean = p.astype(np.float64).mean(axis=0)
    expected = sorted(counts, key=lambda k: (-counts[k], -mean[k], k))
    got = vote_counts(p, LABELS)
    assert list(got) == [LABELS[k] for k in expected]
    assert got == {LABELS[k]: counts[k] for k in expected}


def test_majority_tie_goes_to_the_higher_mean_probability():
    p = np.array([[0.6, 0.4, 0.0], [0.45, 0.55, 0.0], [0.9, 0.1, 0.0], [0.1, 0.9, 0.0]], np.float32)
    # two votes each; class 0 has mean 0.5125, class 1 0.4875
    assert majority_vote(p, ("a", "b", "c")).label == "a"
    assert majority_vote(p[:, [1, 0, 2]], ("b", "a", "c")).label == "a"
    assert list(vote_counts(p, ("a", "b", "c"))) == ["a", "b"]


@pytest.mark.parametrize("seed", range(3))
def test_soft_and_log_votes_against_numpy_and_scipy(seed):
    p = _probs(seed)
    assert soft_vote(p, LABELS).index == int(np.argmax(p.astype(np.float64).mean(axis=0)))
    assert log_vote(p, LABELS).index == int(np.argmax(gmean(p.astype(np.float64), axis=0)))
    assert log_vote(p, LABELS).score == pytest.approx(gmean(p.astype(np.float64), axis=0).max(), rel=1e-6)


def test_soft_vote_can_disagree_with_majority():
    # three lukewarm votes for A against two confident ones for B
    p = np.array([[0.4, 0.35, 0.25]] * 3 + [[0.0, 1.0, 0.0]] * 2, np.float32)
    assert majority_vote(p, ("A", "B", "C")).label == "A"
    assert soft_vote(p, ("A", "B", "C")).label == "B"


def test_top_k_is_ranked_with_telescoping_margins():
    p = _probs(7)
    ranked = top_k(p, LABELS, k=4)
    mean = p.astype(np.float64).mean(axis=0)
    assert [r["index"] for r in ranked] == list(np.argsort(-mean)[:4])
    assert [r["rank"] for r in ranked] == [1, 2, 3, 4]
    for a, b in itertools.pairwise(ranked):
        assert a["margin"] == pytest.approx(a["mean_probability"] - b["mean_probability"])
    assert sum(r["votes"] for r in top_k(p, LABELS, k=6)) == len(p)


def test_empty_input_is_an_error():
    with pytest.raises(SettingsError, match="N >= 1"):
        majority_vote(np.zeros((0, 6), np.float32), LABELS)
    with pytest.raises(SettingsError, match="two classes"):
        soft_vote(np.ones((3, 1), np.float32), LABELS[:1])


def _ring_predictions(seed: int) -> tuple[np.ndarray, np.ndarray, Predictions]:
    p = _probs(seed, n=40)
    polar = np.repeat([0.0, 30.0, 60.0, 90.0], 10)
    azimuth = np.tile(np.arange(10) * 36.0, 4)
    preds = Predictions(p, LABELS, "toy", "toy-weights", azimuth, polar, np.tile(np.arange(10), 4), np.repeat(np.arange(4), 10))
    return p, polar, preds


def test_summarize_target_against_per_ring_counts():
    p, polar, preds = _ring_predictions(3)
    summary = summarize_target(preds, "class2, class4")
    hit = np.isin(p.argmax(axis=1), [2, 4])
    assert summary.name == "class2, class4" and summary.classes == ["class2", "class4"]
    assert summary.top1_share == pytest.approx(hit.mean())
    assert summary.mean_score == pytest.approx((p[:, 2].astype(np.float64) + p[:, 4]).mean())
    assert list(summary.top1_share_by_polar) == ["0", "30", "60", "90"]
    for ring, share in summary.top1_share_by_polar.items():
        assert share == pytest.approx(hit[polar == float(ring)].mean())
    assert summary.text().startswith("target 'class2, class4' (class2, class4): top-1 in ")


def test_aggregate_all_is_every_aggregation():
    p, _, preds = _ring_predictions(4)
    agg = aggregate_all(preds, "class1", k=3)
    assert agg["majority"] == majority_vote(p, LABELS) and agg["soft"] == soft_vote(p, LABELS)
    assert agg["log"] == log_vote(p, LABELS) and agg["votes"] == vote_counts(p, LABELS)
    assert agg["top_k"] == top_k(p, LABELS, 3)
    assert agg["target"] == summarize_target(preds, "class1")
    assert aggregate_all(preds)["target"] is None
