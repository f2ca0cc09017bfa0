"""Tests of viewvote.evaluate.counts: confusion counts and the rates of Eqs. 3-7, score validation."""

from __future__ import annotations

import numpy as np
import pytest
from score_data import DATASETS, sk_counts
from sklearn.metrics import balanced_accuracy_score

from viewvote.errors import SettingsError
from viewvote.evaluate.counts import Counts, balanced_accuracy, confusion_at
from viewvote.evaluate.metrics import pr_auc, roc_auc, summarize
from viewvote.evaluate.sweep import sweep_exact, sweep_grid


@pytest.fixture(params=sorted(DATASETS))
def scores(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray]:
    return DATASETS[request.param]()


# ---------------------------------------------------------------------------
# cross-checks against scikit-learn
# ---------------------------------------------------------------------------


def test_confusion_at_matches_sklearn(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    values = np.unique(np.r_[pos, neg])
    thresholds = np.r_[0.0, 0.04, 0.28, 0.5, 1.0, values[:: max(1, values.size // 15)], values[-1]]
    for t in thresholds:
        assert confusion_at(pos, neg, t) == sk_counts(pos, neg, t), t


def test_balanced_accuracy_matches_sklearn(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    y = np.r_[np.ones(pos.size, int), np.zeros(neg.size, int)]
    s = np.r_[pos, neg]
    for t in np.r_[np.unique(s)[::25], 0.0, 0.5]:
        expected = balanced_accuracy_score(y, (s >= t).astype(int))
        assert balanced_accuracy(pos, neg, t) == pytest.approx(expected, abs=1e-12)


# ---------------------------------------------------------------------------
# rates and validation
# ---------------------------------------------------------------------------


def test_counts_rates() -> None:
    c = Counts(tp=416, fn=4, tn=277, fp=73)
    assert (c.n_pos, c.n_neg, c.total, c.correct) == (420, 350, 770, 693)
    assert c.accuracy == pytest.approx(0.9)
    assert c.tpr + c.fnr == pytest.approx(1.0)
    assert c.tnr + c.fpr == pytest.approx(1.0)
    assert c.balanced_accuracy == pytest.approx((416 / 420 + 277 / 350) / 2)


def test_rates_are_the_quotients_of_counts() -> None:
    c = Counts(tp=3, fn=1, tn=5, fp=3)
    assert (c.accuracy, c.tpr, c.fnr, c.tnr, c.fpr) == (8 / 12, 3 / 4, 1 / 4, 5 / 8, 3 / 8)
    assert "Eq. 4" in (Counts.tpr.__doc__ or "")


@pytest.mark.parametrize(
    "func",
    [
        lambda p, n: confusion_at(p, n, 0.5),
        sweep_exact,
        sweep_grid,
        roc_auc,
        pr_auc,
        summarize,
        lambda p, n: balanced_accuracy(p, n, 0.5),
    ],
)
def test_empty_positives_or_negatives_raise(func) -> None:
    with pytest.raises(SettingsError, match="scores_pos is empty"):
        func([], [0.1, 0.2])
    with pytest.raises(SettingsError, match="scores_neg is empty"):
        func([0.1, 0.2], np.array([]))


def test_invalid_threshold_raises() -> None:
    with pytest.raises(SettingsError, match="NaN"):
        confusion_at([0.5], [0.1], float("nan"))
