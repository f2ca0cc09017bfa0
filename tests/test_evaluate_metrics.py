"""Tests of viewvote.evaluate.metrics: ROC and PR AUC against sklearn, the summary of one object."""

from __future__ import annotations

import json

import numpy as np
import pytest
from score_data import DATASETS, paper_scores
from sklearn.metrics import average_precision_score, roc_auc_score, roc_curve

from viewvote.evaluate.metrics import pr_auc, roc_auc, summarize
from viewvote.evaluate.sweep import ThresholdSweep


@pytest.fixture(params=sorted(DATASETS))
def scores(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray]:
    return DATASETS[request.param]()


# ---------------------------------------------------------------------------
# cross-checks against scikit-learn
# ---------------------------------------------------------------------------


def test_roc_auc_matches_sklearn(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    y = np.r_[np.ones(pos.size), np.zeros(neg.size)]
    assert roc_auc(pos, neg) == pytest.approx(roc_auc_score(y, np.r_[pos, neg]), abs=1e-12)


def test_pr_auc_matches_sklearn_average_precision(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    y = np.r_[np.ones(pos.size), np.zeros(neg.size)]
    assert pr_auc(pos, neg) == pytest.approx(average_precision_score(y, np.r_[pos, neg]), abs=1e-12)


def test_youden_matches_max_of_roc_curve(scores: tuple[np.ndarray, np.ndarray]) -> None:
    pos, neg = scores
    y = np.r_[np.ones(pos.size), np.zeros(neg.size)]
    fpr, tpr, _ = roc_curve(y, np.r_[pos, neg], drop_intermediate=False)
    summary = summarize(pos, neg)
    assert summary.youden_j == pytest.approx(np.max(tpr - fpr), abs=1e-12)
    i = int(np.searchsorted(summary.sweep.thresholds, summary.youden_threshold))
    assert summary.sweep.tpr[i] - summary.sweep.fpr[i] == pytest.approx(summary.youden_j)


# ---------------------------------------------------------------------------
# summary
# ---------------------------------------------------------------------------


def test_summary_to_dict_is_json_serialisable() -> None:
    pos, neg, _ = paper_scores()
    summary = summarize(pos, neg)
    d = json.loads(json.dumps(summary.to_dict()))
    assert d["best"]["counts"] == {"tp": 416, "fn": 4, "tn": 277, "fp": 73}
    assert d["overall_success"] == pytest.approx(0.9)
    assert d["n_pos"] == 420 and d["n_neg"] == 350
    assert len(d["sweep"]["thresholds"]) == len(summary.sweep)
    assert d["sweep"]["tp"] == summary.sweep.tp.tolist()
    assert d["balanced_accuracy"] == pytest.approx(summary.best.counts.balanced_accuracy)
    assert 0.5 < d["roc_auc"] <= 1.0 and 0.5 < d["pr_auc"] <= 1.0
    assert "sweep" not in summary.to_dict(include_sweep=False)
    assert isinstance(summary.sweep, ThresholdSweep)
