"""Threshold sweep and detection metrics for one object (paper section 5, Eqs. 3-7).

A network is judged on one object by scoring its ``N`` generated views (the
positives, label 1) and ``M`` negative images (label 0).  Each image carries a
score in ``[0, 1]`` -- the probability mass the network puts on the target
classes.  An image is *accepted* as the object when ``score >= threshold``.

At a threshold ``t`` this gives the confusion counts

* ``TP`` -- views accepted, ``FN`` -- views rejected,
* ``TN`` -- negatives rejected, ``FP`` -- negatives accepted,

and from them the paper's rates::

    accuracy = (TP + TN) / (TP + TN + FP + FN)      (Eq. 3)
    TPR      = TP / (TP + FN)                        (Eq. 4)
    FNR      = FN / (TP + FN)                        (Eq. 5)
    TNR      = TN / (TN + FP)                        (Eq. 6)
    FPR      = FP / (TN + FP)                        (Eq. 7)

The paper's *overall success rate* is the maximal accuracy over thresholds and
its *classification success of generated views* is the TPR at that threshold
(see :func:`best_threshold`).

Every evaluation needs at least one positive and one negative; functions raise
``ValueError`` otherwise.  Scores must be finite and lie in ``[0, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Counts",
    "ThresholdSweep",
    "BestThreshold",
    "ScoreSummary",
    "confusion_at",
    "sweep_exact",
    "sweep_grid",
    "sweep_at",
    "exact_thresholds",
    "grid_thresholds",
    "youden_index",
    "best_threshold",
    "youden_threshold",
    "roc_auc",
    "pr_auc",
    "balanced_accuracy",
    "summarize",
]


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


def _as_scores(scores: ArrayLike, name: str) -> NDArray[np.float64]:
    """Validate one score array.

    Parameters
    ----------
    scores : array_like, shape (K,)
        Scores in ``[0, 1]``.
    name : str
        Name used in error messages (``"scores_pos"`` or ``"scores_neg"``).

    Returns
    -------
    ndarray of float64, shape (K,)

    Raises
    ------
    ValueError
        If the array is not 1-D, is empty, contains non-finite values or
        values outside ``[0, 1]``.
    """
    arr = np.asarray(scores, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array of scores, got shape {arr.shape}")
    if arr.size == 0:
        kind = "positive (generated view)" if name.endswith("pos") else "negative"
        raise ValueError(
            f"{name} is empty: an evaluation needs at least one {kind} score "
            "(both positives and negatives are required)"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite scores")
    if arr.min() < 0.0 or arr.max() > 1.0:
        raise ValueError(
            f"{name} must lie in [0, 1] (probability mass of the target classes); "
            f"got range [{arr.min()!r}, {arr.max()!r}]"
        )
    return arr


def _validate_pair(
    scores_pos: ArrayLike, scores_neg: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate positives and negatives; see :func:`_as_scores`."""
    return _as_scores(scores_pos, "scores_pos"), _as_scores(scores_neg, "scores_neg")


def _as_threshold(threshold: float) -> float:
    """Validate a scalar threshold (any non-NaN float)."""
    t = float(threshold)
    if np.isnan(t):
        raise ValueError("threshold must not be NaN")
    return t


def _count_at_or_above(
    sorted_scores: NDArray[np.float64], thresholds: NDArray[np.float64]
) -> NDArray[np.int64]:
    """Number of scores ``>= t`` for every threshold ``t``.

    Parameters
    ----------
    sorted_scores : ndarray, shape (K,)
        Scores sorted ascending.
    thresholds : ndarray, shape (T,)

    Returns
    -------
    ndarray of int64, shape (T,)
    """
    below = np.searchsorted(sorted_scores, thresholds, side="left")
    return (sorted_scores.size - below).astype(np.int64)


def _safe_ratio(num: NDArray[np.int64], den: int) -> NDArray[np.float64]:
    """``num / den`` as float64 (``den`` is validated to be positive)."""
    return np.asarray(num, dtype=np.float64) / float(den)


# ---------------------------------------------------------------------------
# counts at one threshold
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Counts:
    """Confusion counts at one threshold.

    Attributes
    ----------
    tp, fn : int
        Generated views accepted / rejected.
    tn, fp : int
        Negatives rejected / accepted.
    """

    tp: int
    fn: int
    tn: int
    fp: int

    @property
    def n_pos(self) -> int:
        """Number of positives, ``TP + FN``."""
        return self.tp + self.fn

    @property
    def n_neg(self) -> int:
        """Number of negatives, ``TN + FP``."""
        return self.tn + self.fp

    @property
    def total(self) -> int:
        """Number of images, ``TP + FN + TN + FP``."""
        return self.n_pos + self.n_neg

    @property
    def correct(self) -> int:
        """Number of correctly decided images, ``TP + TN``."""
        return self.tp + self.tn

    @property
    def accuracy(self) -> float:
        """Eq. 3: ``(TP + TN) / (TP + TN + FP + FN)``."""
        return self.correct / self.total

    @property
    def tpr(self) -> float:
        """Eq. 4: ``TP / (TP + FN)``."""
        return self.tp / self.n_pos

    @property
    def fnr(self) -> float:
        """Eq. 5: ``FN / (TP + FN)``."""
        return self.fn / self.n_pos

    @property
    def tnr(self) -> float:
        """Eq. 6: ``TN / (TN + FP)``."""
        return self.tn / self.n_neg

    @property
    def fpr(self) -> float:
        """Eq. 7: ``FP / (TN + FP)``."""
        return self.fp / self.n_neg

    @property
    def balanced_accuracy(self) -> float:
        """``(TPR + TNR) / 2``."""
        return 0.5 * (self.tpr + self.tnr)

    def to_dict(self) -> dict[str, int]:
        """Plain-python representation ``{"tp", "fn", "tn", "fp"}``."""
        return {"tp": int(self.tp), "fn": int(self.fn), "tn": int(self.tn), "fp": int(self.fp)}


def confusion_at(scores_pos: ArrayLike, scores_neg: ArrayLike, threshold: float) -> Counts:
    """Confusion counts at one threshold (accept when ``score >= threshold``).

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
        Scores of the generated views.
    scores_neg : array_like, shape (M,)
        Scores of the negative images.
    threshold : float
        Acceptance threshold.

    Returns
    -------
    Counts
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
    t = _as_threshold(threshold)
    tp = int(np.count_nonzero(pos >= t))
    fp = int(np.count_nonzero(neg >= t))
    return Counts(tp=tp, fn=pos.size - tp, tn=neg.size - fp, fp=fp)


def balanced_accuracy(scores_pos: ArrayLike, scores_neg: ArrayLike, threshold: float) -> float:
    """Balanced accuracy ``(TPR + TNR) / 2`` at one threshold.

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
    scores_neg : array_like, shape (M,)
    threshold : float

    Returns
    -------
    float
    """
    return confusion_at(scores_pos, scores_neg, threshold).balanced_accuracy


# ---------------------------------------------------------------------------
# threshold sweeps
# ---------------------------------------------------------------------------


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ThresholdSweep:
    """Counts and rates at a sorted set of thresholds.

    All array attributes have shape ``(T,)`` and are read-only; ``thresholds``
    is strictly ascending.  Equality is identity (arrays do not compare as
    booleans).  Build one with :func:`sweep_exact`,
    :func:`sweep_grid` or :func:`sweep_at`.

    Attributes
    ----------
    thresholds : ndarray of float64, shape (T,)
    tp, fn, tn, fp : ndarray of int64, shape (T,)
    accuracy, tpr, fnr, tnr, fpr : ndarray of float64, shape (T,)
        Eqs. 3-7 at every threshold.
    n_pos, n_neg : int
        Number of generated views and of negatives.
    """

    thresholds: NDArray[np.float64]
    tp: NDArray[np.int64]
    fn: NDArray[np.int64]
    tn: NDArray[np.int64]
    fp: NDArray[np.int64]
    accuracy: NDArray[np.float64]
    tpr: NDArray[np.float64]
    fnr: NDArray[np.float64]
    tnr: NDArray[np.float64]
    fpr: NDArray[np.float64]
    n_pos: int
    n_neg: int

    def __len__(self) -> int:
        return int(self.thresholds.size)

    @property
    def correct(self) -> NDArray[np.int64]:
        """``TP + TN``, shape (T,), the exact numerator of the accuracy."""
        return self.tp + self.tn

    def counts(self, index: int) -> Counts:
        """Confusion counts at ``thresholds[index]``."""
        i = int(index)
        return Counts(
            tp=int(self.tp[i]), fn=int(self.fn[i]), tn=int(self.tn[i]), fp=int(self.fp[i])
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-python (JSON-serialisable) representation; arrays become lists."""
        out: dict[str, Any] = {"n_pos": int(self.n_pos), "n_neg": int(self.n_neg)}
        out["thresholds"] = [float(x) for x in self.thresholds]
        for name in ("tp", "fn", "tn", "fp"):
            out[name] = [int(x) for x in getattr(self, name)]
        for name in ("accuracy", "tpr", "fnr", "tnr", "fpr"):
            out[name] = [float(x) for x in getattr(self, name)]
        return out


def _build_sweep(
    pos: NDArray[np.float64], neg: NDArray[np.float64], thresholds: NDArray[np.float64]
) -> ThresholdSweep:
    """Evaluate validated scores at sorted, unique thresholds (vectorised).

    Parameters
    ----------
    pos : ndarray, shape (N,)
    neg : ndarray, shape (M,)
    thresholds : ndarray, shape (T,), strictly ascending

    Returns
    -------
    ThresholdSweep
    """
    n_pos, n_neg = int(pos.size), int(neg.size)
    tp = _count_at_or_above(np.sort(pos), thresholds)
    fp = _count_at_or_above(np.sort(neg), thresholds)
    fn = n_pos - tp
    tn = n_neg - fp
    return ThresholdSweep(
        thresholds=_readonly(thresholds.astype(np.float64)),
        tp=_readonly(tp),
        fn=_readonly(fn),
        tn=_readonly(tn),
        fp=_readonly(fp),
        accuracy=_readonly(_safe_ratio(tp + tn, n_pos + n_neg)),
        tpr=_readonly(_safe_ratio(tp, n_pos)),
        fnr=_readonly(_safe_ratio(fn, n_pos)),
        tnr=_readonly(_safe_ratio(tn, n_neg)),
        fpr=_readonly(_safe_ratio(fp, n_neg)),
        n_pos=n_pos,
        n_neg=n_neg,
    )


def exact_thresholds(pos: NDArray[np.float64], neg: NDArray[np.float64]) -> NDArray[np.float64]:
    """Thresholds of the exact sweep.

    Every distinct score, plus ``0.0`` and ``np.nextafter(max, inf)`` (a
    threshold that accepts nothing), sorted ascending.

    Parameters
    ----------
    pos : ndarray, shape (N,)
    neg : ndarray, shape (M,)

    Returns
    -------
    ndarray of float64, shape (T,), T <= N + M + 2
    """
    top = max(float(pos.max()), float(neg.max()))
    extra = np.array([0.0, np.nextafter(top, np.inf)])
    return np.unique(np.concatenate([pos, neg, extra]))


def sweep_exact(scores_pos: ArrayLike, scores_neg: ArrayLike) -> ThresholdSweep:
    """Sweep at every threshold where the counts can change.

    The thresholds are every distinct score value, plus ``0.0`` (accept all)
    and ``np.nextafter(max_score, inf)`` (accept nothing), sorted ascending.
    Any other threshold gives the same counts as the smallest of these that
    is ``>=`` it, so the sweep holds every achievable confusion matrix.
    Cost ``O((N + M) log(N + M))`` (sorting and ``searchsorted``).

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
    scores_neg : array_like, shape (M,)

    Returns
    -------
    ThresholdSweep
        With ``T <= N + M + 2`` thresholds.
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
    return _build_sweep(pos, neg, exact_thresholds(pos, neg))


def grid_thresholds(step: float = 0.04) -> NDArray[np.float64]:
    """The paper's threshold grid ``0, step, 2*step, ..., 1.0``.

    Values are rounded with ``np.round(..., 10)`` to avoid float drift
    (``7 * 0.04`` is exactly ``0.28``).  ``1.0`` is always included; if
    ``step`` does not divide 1 it is appended as the last point.

    Parameters
    ----------
    step : float
        Grid spacing in ``(0, 1]``.

    Returns
    -------
    ndarray of float64, shape (T,)
        ``T == 26`` for ``step == 0.04``.
    """
    s = float(step)
    if not (np.isfinite(s) and 0.0 < s <= 1.0):
        raise ValueError(f"step must lie in (0, 1], got {step!r}")
    n = int(np.floor(1.0 / s + 1e-9))
    grid = np.round(np.arange(n + 1, dtype=np.float64) * s, 10)
    grid = grid[grid <= 1.0]
    if grid[-1] < 1.0:
        grid = np.append(grid, 1.0)
    return grid


def sweep_grid(scores_pos: ArrayLike, scores_neg: ArrayLike, step: float = 0.04) -> ThresholdSweep:
    """Sweep on the paper's grid ``0, 0.04, ..., 1.0`` (26 points for 0.04).

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
    scores_neg : array_like, shape (M,)
    step : float
        Grid spacing; see :func:`grid_thresholds`.

    Returns
    -------
    ThresholdSweep
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
    return _build_sweep(pos, neg, grid_thresholds(step))


def sweep_at(scores_pos: ArrayLike, scores_neg: ArrayLike, thresholds: ArrayLike) -> ThresholdSweep:
    """Sweep at user-given thresholds (sorted and de-duplicated first).

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
    scores_neg : array_like, shape (M,)
    thresholds : array_like, shape (T,)
        Any non-NaN values.

    Returns
    -------
    ThresholdSweep
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
    t = np.asarray(thresholds, dtype=np.float64).ravel()
    if t.size == 0:
        raise ValueError("thresholds must not be empty")
    if np.any(np.isnan(t)):
        raise ValueError("thresholds must not contain NaN")
    return _build_sweep(pos, neg, np.unique(t))


# ---------------------------------------------------------------------------
# choosing a threshold
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class BestThreshold:
    """The operating point chosen from a sweep.

    Attributes
    ----------
    threshold : float
    accuracy, tpr, tnr, fpr, fnr : float
        Eqs. 3-7 at ``threshold``.
    counts : Counts
    index : int
        Position of ``threshold`` in the sweep.
    """

    threshold: float
    accuracy: float
    tpr: float
    tnr: float
    fpr: float
    fnr: float
    counts: Counts
    index: int

    def to_dict(self) -> dict[str, Any]:
        """Plain-python (JSON-serialisable) representation."""
        return {
            "threshold": float(self.threshold),
            "accuracy": float(self.accuracy),
            "tpr": float(self.tpr),
            "tnr": float(self.tnr),
            "fpr": float(self.fpr),
            "fnr": float(self.fnr),
            "counts": self.counts.to_dict(),
            "index": int(self.index),
        }


def _select_index(sweep: ThresholdSweep, key: NDArray[np.int64]) -> int:
    """Index maximising an exact integer ``key``; ties -> highest TP, then lowest threshold.

    Parameters
    ----------
    sweep : ThresholdSweep
    key : ndarray of int64, shape (T,)

    Returns
    -------
    int
    """
    if len(sweep) == 0:
        raise ValueError("the sweep has no thresholds")
    # np.lexsort sorts by the last key first: maximise key, then tp, then
    # minimise the threshold.
    order = np.lexsort((sweep.thresholds, -sweep.tp, -key))
    return int(order[0])


def _best_from_index(sweep: ThresholdSweep, index: int) -> BestThreshold:
    return BestThreshold(
        threshold=float(sweep.thresholds[index]),
        accuracy=float(sweep.accuracy[index]),
        tpr=float(sweep.tpr[index]),
        tnr=float(sweep.tnr[index]),
        fpr=float(sweep.fpr[index]),
        fnr=float(sweep.fnr[index]),
        counts=sweep.counts(index),
        index=int(index),
    )


def best_threshold(sweep: ThresholdSweep) -> BestThreshold:
    """The threshold of maximal accuracy (the paper's "overall success rate").

    Tie rule: accuracies are compared exactly through the integer
    ``TP + TN`` (the denominator is the same at every threshold).  Among the
    thresholds with maximal accuracy the one with the highest TPR (largest
    ``TP``) is chosen, and among those the *lowest* threshold.  Because TP is
    non-increasing in the threshold, this is the lowest threshold of maximal
    accuracy.

    Parameters
    ----------
    sweep : ThresholdSweep

    Returns
    -------
    BestThreshold
    """
    return _best_from_index(sweep, _select_index(sweep, sweep.correct))


def youden_index(sweep: ThresholdSweep) -> int:
    """Sweep index of maximal Youden's J = TPR - FPR.

    J is compared exactly via the integer ``TP * n_neg - FP * n_pos``.  Tie
    rule as in :func:`best_threshold`: highest TPR, then lowest threshold.

    Parameters
    ----------
    sweep : ThresholdSweep

    Returns
    -------
    int
    """
    key = sweep.tp * np.int64(sweep.n_neg) - sweep.fp * np.int64(sweep.n_pos)
    return _select_index(sweep, key)


def youden_threshold(sweep: ThresholdSweep) -> float:
    """Threshold of maximal Youden's J = TPR - FPR (tie rule of :func:`youden_index`).

    Parameters
    ----------
    sweep : ThresholdSweep

    Returns
    -------
    float
    """
    return float(sweep.thresholds[youden_index(sweep)])


# ---------------------------------------------------------------------------
# threshold-free scores
# ---------------------------------------------------------------------------


def roc_auc(scores_pos: ArrayLike, scores_neg: ArrayLike) -> float:
    """Area under the ROC curve (Mann-Whitney U; ties count one half).

    Equals ``P(s_pos > s_neg) + 0.5 * P(s_pos == s_neg)`` and
    ``sklearn.metrics.roc_auc_score``.

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
    scores_neg : array_like, shape (M,)

    Returns
    -------
    float
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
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
    scores_pos : array_like, shape (N,)
    scores_neg : array_like, shape (M,)

    Returns
    -------
    float
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
    thresholds = np.unique(np.concatenate([pos, neg]))[::-1]
    tp = _count_at_or_above(np.sort(pos), thresholds)
    fp = _count_at_or_above(np.sort(neg), thresholds)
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
    scores_pos : array_like, shape (N,)
        Scores of the generated views.
    scores_neg : array_like, shape (M,)
        Scores of the negatives.

    Returns
    -------
    ScoreSummary
    """
    pos, neg = _validate_pair(scores_pos, scores_neg)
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
