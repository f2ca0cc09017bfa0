"""Confusion counts and rates at one threshold (paper section 5, Eqs. 3-7).

A network is judged on one object by scoring its ``N`` generated views (the
positives, label 1) and ``M`` negative images (label 0).  Each image carries a
score in ``[0, 1]`` -- the probability mass the network puts on the target
classes.  An image is *accepted* as the object when ``score >= threshold``.

At a threshold ``t`` this gives the confusion counts

* ``TP`` -- views accepted, ``FN`` -- views rejected,
* ``TN`` -- negatives rejected, ``FP`` -- negatives accepted,

and from them the paper's rates (fractions in ``[0, 1]``, never percent)::

    accuracy = (TP + TN) / (TP + TN + FP + FN)      (Eq. 3)
    TPR      = TP / (TP + FN)                        (Eq. 4)
    FNR      = FN / (TP + FN)                        (Eq. 5)
    TNR      = TN / (TN + FP)                        (Eq. 6)
    FPR      = FP / (TN + FP)                        (Eq. 7)

Every evaluation needs at least one positive and one negative; functions raise
:class:`~viewvote.errors.SettingsError` (a ``ValueError``) otherwise.  Scores
must be finite and lie in ``[0, 1]``.  The sweep over all thresholds is in
:mod:`viewvote.evaluate.sweep`, threshold-free scores and the summary of one
object in :mod:`viewvote.evaluate.metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SettingsError

__all__ = ["RATES", "Counts", "as_threshold", "balanced_accuracy", "confusion_at", "count_at_or_above", "score_pair"]

RATES: dict[str, tuple[str, str]] = {
    "accuracy": ("correct", "total"),
    "tpr": ("tp", "n_pos"),
    "fnr": ("fn", "n_pos"),
    "tnr": ("tn", "n_neg"),
    "fpr": ("fp", "n_neg"),
}
"""Rate name -> (numerator, denominator): Eqs. 3-7 as names of counts (the sweep computes its rate arrays from them)."""


# ---------------------------------------------------------------------------
# validation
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
    SettingsError
        If the array is not 1-D, is empty, contains non-finite values or
        values outside ``[0, 1]``.
    """
    arr = np.asarray(scores, dtype=np.float64)
    if arr.ndim != 1:
        raise SettingsError(f"{name} must be a 1-D array of scores, got shape {arr.shape}")
    if arr.size == 0:
        kind = "positive (generated view)" if name.endswith("pos") else "negative"
        raise SettingsError(
            f"{name} is empty: an evaluation needs at least one {kind} score (both positives and negatives are required)"
        )
    if not np.all(np.isfinite(arr)):
        raise SettingsError(f"{name} contains NaN or infinite scores")
    if arr.min() < 0.0 or arr.max() > 1.0:
        raise SettingsError(
            f"{name} must lie in [0, 1] (probability mass of the target classes); got range [{arr.min()!r}, {arr.max()!r}]"
        )
    return arr


def score_pair(scores_pos: ArrayLike, scores_neg: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validated scores of the views (N,) and of the negatives (M,), float64.

    Raises
    ------
    SettingsError
        Either array is empty, not 1-D, or holds values that are not finite or outside ``[0, 1]``.
    """
    return _as_scores(scores_pos, "scores_pos"), _as_scores(scores_neg, "scores_neg")


def as_threshold(threshold: float) -> float:
    """Validate a scalar threshold (any non-NaN float)."""
    t = float(threshold)
    if np.isnan(t):
        raise SettingsError("threshold must not be NaN")
    return t


def count_at_or_above(sorted_scores: NDArray[np.float64], thresholds: NDArray[np.float64]) -> NDArray[np.int64]:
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


# ---------------------------------------------------------------------------
# counts at one threshold
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Counts:
    """Confusion counts at one threshold, and the rates of Eqs. 3-7 (fractions) computed from them.

    Attributes
    ----------
    tp, fn : int
        Generated views accepted / rejected.
    tn, fp : int
        Negatives rejected / accepted.
    n_pos, n_neg, total, correct : int
        ``TP + FN``, ``TN + FP``, all images, and ``TP + TN`` (read-only).
    accuracy, tpr, fnr, tnr, fpr : float
        Eqs. 3-7 (read-only).
    """

    tp: int
    fn: int
    tn: int
    fp: int

    @property
    def n_pos(self) -> int:
        return self.tp + self.fn

    @property
    def n_neg(self) -> int:
        return self.tn + self.fp

    @property
    def total(self) -> int:
        return self.n_pos + self.n_neg

    @property
    def correct(self) -> int:
        return self.tp + self.tn

    @property
    def accuracy(self) -> float:
        """Eq. 3: ``(TP + TN) / (TP + TN + FP + FN)``."""
        return int(self.correct) / int(self.total)

    @property
    def tpr(self) -> float:
        """Eq. 4: ``TP / (TP + FN)``."""
        return int(self.tp) / int(self.n_pos)

    @property
    def fnr(self) -> float:
        """Eq. 5: ``FN / (TP + FN)``."""
        return int(self.fn) / int(self.n_pos)

    @property
    def tnr(self) -> float:
        """Eq. 6: ``TN / (TN + FP)``."""
        return int(self.tn) / int(self.n_neg)

    @property
    def fpr(self) -> float:
        """Eq. 7: ``FP / (TN + FP)``."""
        return int(self.fp) / int(self.n_neg)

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
    pos, neg = score_pair(scores_pos, scores_neg)
    t = as_threshold(threshold)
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
