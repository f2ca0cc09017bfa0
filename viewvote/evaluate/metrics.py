"""Threshold-free scores and the summary of one evaluation (paper section 5).

:func:`summarize` gives everything one network's evaluation on one object
yields: the exact threshold sweep and its best threshold
(:mod:`viewvote.evaluate.sweep`), the confusion counts there
(:mod:`viewvote.evaluate.counts`, Eqs. 3-7), and the threshold-free ranking
scores :func:`roc_auc` and :func:`pr_auc`.  Rates are fractions in ``[0, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .counts import count_at_or_above, score_pair
from .sweep import BestThreshold, ThresholdSweep, best_threshold, sweep_exact, youden_index

__all__ = ["ScoreSummary", "pr_auc", "roc_auc", "summarize"]


# ---------------------------------------------------------------------------
# threshold-free scores
# ---------------------------------------------------------------------------


def roc_auc(scores_pos: ArrayLike, scores_neg: ArrayLike) -> float:
    """Area under the ROC curve (Mann-Whitney U; ties count one half).

    Equals ``P(s_pos > s_neg) + 0.5 * P(s_pos == s_neg)`` and
    ``sklearn.metrics.roc_auc_score``.

    Parameters
    ----------
    scores_pos, scores_neg : array_like, shapes (N,) and (M,)
        Scores of the views and of the negatives; only their order matters.

    Returns
    -------
    float
        In ``[0, 1]``; 0.5 for scores that do not separate views from negatives.
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    neg_sorted = np.sort(neg)
    below = np.searchsorted(neg_sorted, pos, side="left")
    at_or_below = np.searchsorted(neg_sorted, pos, side="right")
    wins = below.sum(dtype=np.int64) * 2 + (at_or_below - below).sum(dtype=np.int64)
    return float(wins) / (2.0 * pos.size * neg.size)


def pr_auc(scores_pos: ArrayLike, scores_neg: ArrayLike) -> float:
    """Average precision, as ``sklearn.metrics.average_precision_score``.

    ``AP = sum_k (R_k - R_{k-1}) * P_k`` over the distinct scores taken as
    thresholds in descending order, with ``R_0 = 0`` (no interpolation).

    Parameters
    ----------
    scores_pos, scores_neg : array_like, shapes (N,) and (M,)
        Scores of the views (the relevant images) and of the negatives.

    Returns
    -------
    float
        In ``(0, 1]``; about ``N / (N + M)`` for scores that do not separate them.
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    thresholds = np.unique(np.concatenate([pos, neg]))[::-1]
    tp = count_at_or_above(np.sort(pos), thresholds)
    fp = count_at_or_above(np.sort(neg), thresholds)
    precision = tp / (tp + fp).astype(np.float64)  # tp + fp >= 1 at a score value
    recall = tp / float(pos.size)
    d_recall = np.diff(np.concatenate([[0.0], recall]))
    return float(np.sum(d_recall * precision))


# ---------------------------------------------------------------------------
# summary
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ScoreSummary:
    """Everything one evaluation of a network on one object yields.

    Attributes
    ----------
    sweep : ThresholdSweep
        The exact sweep.
    best : BestThreshold
        Threshold of maximal accuracy (see :func:`best_threshold`).
    roc_auc, pr_auc : float
    balanced_accuracy : float
        ``(TPR + TNR) / 2`` at ``best.threshold``.
    youden_threshold : float
    youden_j : float
        ``TPR - FPR`` at ``youden_threshold``.
    """

    sweep: ThresholdSweep = field(repr=False)
    best: BestThreshold
    roc_auc: float
    pr_auc: float
    balanced_accuracy: float
    youden_threshold: float
    youden_j: float

    @property
    def n_pos(self) -> int:
        return self.sweep.n_pos

    @property
    def n_neg(self) -> int:
        return self.sweep.n_neg

    def to_dict(self, include_sweep: bool = True) -> dict[str, Any]:
        """Plain-python (JSON-serialisable) representation.

        Parameters
        ----------
        include_sweep : bool
            Include the per-threshold arrays (as lists).
        """
        out: dict[str, Any] = {
            "n_pos": int(self.n_pos),
            "n_neg": int(self.n_neg),
            "best": self.best.to_dict(),
            "overall_success": float(self.best.accuracy),
            "view_success": float(self.best.tpr),
            "roc_auc": float(self.roc_auc),
            "pr_auc": float(self.pr_auc),
            "balanced_accuracy": float(self.balanced_accuracy),
            "youden_threshold": float(self.youden_threshold),
            "youden_j": float(self.youden_j),
        }
        if include_sweep:
            out["sweep"] = self.sweep.to_dict()
        return out


def summarize(scores_pos: ArrayLike, scores_neg: ArrayLike) -> ScoreSummary:
    """Exact sweep, best threshold and threshold-free scores for one object.

    Parameters
    ----------
    scores_pos, scores_neg : array_like, shapes (N,) and (M,)
        Target scores of the generated views and of the negatives, in ``[0, 1]``.

    Returns
    -------
    ScoreSummary
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    sweep = sweep_exact(pos, neg)
    best = best_threshold(sweep)
    j_index = youden_index(sweep)
    return ScoreSummary(
        sweep=sweep,
        best=best,
        roc_auc=roc_auc(pos, neg),
        pr_auc=pr_auc(pos, neg),
        balanced_accuracy=best.counts.balanced_accuracy,
        youden_threshold=float(sweep.thresholds[j_index]),
        youden_j=float(sweep.tpr[j_index] - sweep.fpr[j_index]),
    )
