"""Tests of viewvote.evaluate.sweep: threshold sweeps against sklearn, invariants, the paper's arithmetic, tie rules."""

from __future__ import annotations

import numpy as np
import pytest
from score_data import DATASETS, continuous, paper_scores, sk_counts, tiny_probabilities
from sklearn.metrics import roc_curve

from viewvote.errors import SettingsError
from viewvote.evaluate.counts import Counts, confusion_at
from viewvote.evaluate.sweep import best_threshold, grid_thresholds, sweep_at, sweep_exact, sweep_grid, youden_threshold


@pytest.fixture(params=sorted(DATASETS))
def scores(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray]:
    return DATASETS[request.param]()


# ---------------------------------------------------------------------------
# cross-checks against scikit-learn
# ---------------------------------------------------------------------------


def test_sweep_exact_matches_sklearn_at_every_threshold(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    sweep = sweep_exact(pos, neg)
    # brute force at every threshold, sklearn at every 5th (sklearn is slow per call)
    t = sweep.thresholds
    np.testing.assert_array_equal(sweep.tp, (pos[None, :] >= t[:, None]).sum(axis=1))
    np.testing.assert_array_equal(sweep.fp, (neg[None, :] >= t[:, None]).sum(axis=1))
    for i in sorted({*range(0, len(sweep), 5), 1, len(sweep) - 2, len(sweep) - 1}):
        assert sweep.counts(i) == sk_counts(pos, neg, t[i])


def test_sweep_grid_matches_sklearn(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    sweep = sweep_grid(pos, neg)
    for i, t in enumerate(sweep.thresholds):
        assert sweep.counts(i) == sk_counts(pos, neg, t)


def test_rates_match_sklearn_roc_curve(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    y = np.r_[np.ones(pos.size), np.zeros(neg.size)]
    fpr, tpr, thr = roc_curve(y, np.r_[pos, neg], drop_intermediate=False)
    sweep = sweep_exact(pos, neg)
    for f, p, t in zip(fpr, tpr, thr, strict=True):
        if np.isinf(t):  # sklearn's "accept nothing" point = our last threshold
            i = len(sweep) - 1
        else:
            i = int(np.searchsorted(sweep.thresholds, t))
            assert sweep.thresholds[i] == t
        assert sweep.tpr[i] == pytest.approx(p, abs=1e-12)
        assert sweep.fpr[i] == pytest.approx(f, abs=1e-12)


# ---------------------------------------------------------------------------
# sweep structure and invariants
# ---------------------------------------------------------------------------


def test_exact_thresholds_structure(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    sweep = sweep_exact(pos, neg)
    t = sweep.thresholds
    assert t.shape == (len(sweep),)
    assert np.all(np.diff(t) > 0)
    assert t[0] == 0.0
    top = max(pos.max(), neg.max())
    assert t[-1] == np.nextafter(top, np.inf)
    assert set(np.unique(np.r_[pos, neg])) <= set(t)
    assert len(sweep) == np.unique(np.r_[pos, neg, 0.0]).size + 1
    # the first threshold accepts everything, the last nothing
    assert (sweep.tp[0], sweep.fp[0]) == (pos.size, neg.size)
    assert (sweep.tp[-1], sweep.fp[-1]) == (0, 0)
    for name in ("thresholds", "tp", "fn", "tn", "fp", "accuracy", "tpr", "fnr", "tnr", "fpr"):
        arr = getattr(sweep, name)
        assert arr.shape == t.shape
        assert not arr.flags.writeable


def test_exact_sweep_holds_every_confusion_matrix(scores: tuple[np.ndarray, np.ndarray]) -> None:
    """Any threshold gives the counts of the smallest sweep threshold >= it
    (or of the last one, which accepts nothing, when it lies above all)."""
    pos, neg = scores
    sweep = sweep_exact(pos, neg)
    rng = np.random.default_rng(7)
    for t in np.r_[rng.random(40), 1.0, 2.0]:
        i = min(int(np.searchsorted(sweep.thresholds, t, side="left")), len(sweep) - 1)
        assert confusion_at(pos, neg, t) == sweep.counts(i)


def test_rate_invariants(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    for sweep in (sweep_exact(pos, neg), sweep_grid(pos, neg)):
        assert np.all(np.diff(sweep.tpr) <= 0)
        assert np.all(np.diff(sweep.fpr) <= 0)
        np.testing.assert_allclose(sweep.tpr + sweep.fnr, 1.0, atol=1e-12)
        np.testing.assert_allclose(sweep.tnr + sweep.fpr, 1.0, atol=1e-12)
        assert np.all(sweep.tp + sweep.fn == pos.size)
        assert np.all(sweep.tn + sweep.fp == neg.size)
        np.testing.assert_allclose(sweep.accuracy, (sweep.tp + sweep.tn) / (pos.size + neg.size), atol=1e-15)


def test_best_accuracy_at_least_majority_rate(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    best = best_threshold(sweep_exact(pos, neg))
    assert best.accuracy >= max(pos.size, neg.size) / (pos.size + neg.size)
    assert best.accuracy == pytest.approx(np.max(sweep_exact(pos, neg).accuracy))


def test_exact_best_dominates_grid_best(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    exact = best_threshold(sweep_exact(pos, neg))
    grid = best_threshold(sweep_grid(pos, neg))
    assert exact.counts.correct >= grid.counts.correct


def test_exact_best_strictly_beats_grid_fortiny_probabilities() -> None:
    pos, neg = tiny_probabilities(2)
    exact = best_threshold(sweep_exact(pos, neg))
    grid = best_threshold(sweep_grid(pos, neg))
    assert exact.threshold < 0.04
    assert exact.accuracy > grid.accuracy


def test_grid_is_the_papers_grid() -> None:
    g = grid_thresholds()
    assert g.size == 26
    assert g[0] == 0.0 and g[-1] == 1.0
    assert g[7] == 0.28 and g[25] == 1.0 and g[3] == 0.12
    np.testing.assert_array_equal(g, np.array([round(0.04 * k, 10) for k in range(26)]))
    assert sweep_grid([0.5], [0.1]).thresholds.size == 26
    assert grid_thresholds(0.25).tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert grid_thresholds(0.3).tolist() == [0.0, 0.3, 0.6, 0.9, 1.0]
    with pytest.raises(ValueError):
        grid_thresholds(0.0)


def test_score_exactly_on_grid_point_is_accepted() -> None:
    sweep = sweep_grid([0.28, 0.28], [0.24])
    i = int(np.flatnonzero(sweep.thresholds == 0.28)[0])
    assert sweep.tp[i] == 2 and sweep.fp[i] == 0


def test_sweep_at_sorts_and_deduplicates() -> None:
    pos, neg = continuous(3, 50, 40)
    sweep = sweep_at(pos, neg, [0.5, 0.1, 0.5, 0.9])
    assert sweep.thresholds.tolist() == [0.1, 0.5, 0.9]
    assert sweep.counts(1) == confusion_at(pos, neg, 0.5)


# ---------------------------------------------------------------------------
# the paper's arithmetic (Table 3, YOLO: 420 views, 350 negatives, TPR 99.0 %, accuracy 90.0 %)
# ---------------------------------------------------------------------------


def test_paper_counts_are_reproduced() -> None:
    assert round(0.99 * 420) == 416
    assert round(0.9 * 770) == 693
    pos, neg, built_threshold = paper_scores()
    assert (pos.size, neg.size) == (420, 350)

    sweep = sweep_exact(pos, neg)
    best = best_threshold(sweep)
    assert best.counts == Counts(tp=416, fn=4, tn=277, fp=73)
    assert best.threshold == built_threshold
    # the built threshold is the unique maximum
    assert np.count_nonzero(sweep.correct == sweep.correct.max()) == 1
    assert sweep.thresholds[best.index] == best.threshold
    assert round(100 * best.tpr, 1) == 99.0
    assert round(100 * best.accuracy, 1) == 90.0
    assert best.accuracy == pytest.approx(0.9, abs=1e-15)
    assert best.fnr == pytest.approx(4 / 420)
    assert best.tnr == pytest.approx(277 / 350)
    assert best.fpr == pytest.approx(73 / 350)

    # on the paper's grid the whole gap (0.48, 0.52] ties; the lowest wins
    grid_best = best_threshold(sweep_grid(pos, neg))
    assert grid_best.counts == best.counts
    assert grid_best.threshold == 0.48


# ---------------------------------------------------------------------------
# tie rule
# ---------------------------------------------------------------------------


def test_tie_rule_prefers_highest_tpr_then_lowest_threshold() -> None:
    # thresholds 0, 0.3, 0.5, 0.7, next(0.7): correct = 2, 2, 1, 2, 1
    sweep = sweep_exact([0.3, 0.7], [0.5])
    assert sweep.correct.tolist() == [2, 2, 1, 2, 1]
    best = best_threshold(sweep)
    assert best.threshold == 0.0
    assert best.index == 0
    assert best.tpr == 1.0
    assert best.accuracy == pytest.approx(2 / 3)


def test_tie_rule_among_equal_counts_takes_lowest_threshold() -> None:
    # grid thresholds 0.24 .. 0.72 all give the same counts
    best = best_threshold(sweep_grid([0.8, 0.75], [0.2, 0.1]))
    assert best.counts == Counts(tp=2, fn=0, tn=2, fp=0)
    assert best.threshold == 0.24


def test_tie_rule_compares_counts_not_floats() -> None:
    # four thresholds share the maximal TP+TN with TPR 1, 1, 2/3, 1/3
    pos = np.array([0.1, 0.2, 0.6])
    neg = np.array([0.15, 0.3])
    sweep = sweep_exact(pos, neg)
    best = best_threshold(sweep)
    ties = np.flatnonzero(sweep.correct == sweep.correct.max())
    assert best.index == ties[np.argmax(sweep.tp[ties])]
    assert best.index == ties.min()


def test_youden_tie_rule() -> None:
    # J = TPR - FPR is 0.5 at t=0.2 (TPR 1, FPR 0.5) and at t=0.6 (TPR 0.5, FPR 0)
    pos = np.array([0.2, 0.6])
    neg = np.array([0.1, 0.4])
    sweep = sweep_exact(pos, neg)
    j = sweep.tp * sweep.n_neg - sweep.fp * sweep.n_pos
    ties = np.flatnonzero(j == j.max())
    assert ties.size >= 2  # the case really has a tie
    assert youden_threshold(sweep) == sweep.thresholds[ties].min()
    assert youden_threshold(sweep) == 0.2


# ---------------------------------------------------------------------------
# errors
# ---------------------------------------------------------------------------


def test_invalid_scores_raise() -> None:
    with pytest.raises(SettingsError, match=r"\[0, 1\]"):
        sweep_exact([0.5, 1.5], [0.1])
    with pytest.raises(SettingsError, match="NaN"):
        sweep_exact([0.5, np.nan], [0.1])
    with pytest.raises(SettingsError, match="1-D"):
        sweep_exact(np.ones((2, 2)), [0.1])
