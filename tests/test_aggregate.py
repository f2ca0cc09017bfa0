"""Aggregations checked against independent references (Counter, scipy)."""

from collections import Counter

import numpy as np
import pytest
from scipy.stats import gmean

from viewvote import log_vote, majority_vote, soft_vote, top_k, vote_counts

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
    assert vote_counts(p, LABELS) == {LABELS[k]: v for k, v in sorted(counts.items(), key=lambda kv: -kv[1])} or \
        sorted(vote_counts(p, LABELS).values(), reverse=True) == sorted(counts.values(), reverse=True)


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
    for a, b in zip(ranked, ranked[1:]):
        assert a["margin"] == pytest.approx(a["mean_probability"] - b["mean_probability"])
    assert sum(r["votes"] for r in top_k(p, LABELS, k=6)) == len(p)


def test_empty_input_is_an_error():
    with pytest.raises(ValueError):
        majority_vote(np.zeros((0, 6), np.float32), LABELS)
