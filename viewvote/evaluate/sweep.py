"""Threshold sweeps and the choice of a threshold (paper section 5).

A sweep holds the confusion counts and the rates of Eqs. 3-7 (see
:mod:`viewvote.evaluate.counts`) at a sorted set of thresholds: every
threshold where the counts can change (:func:`sweep_exact`), the paper's
0.04 grid (:func:`sweep_grid`) or given ones (:func:`sweep_at`).

The paper's *overall success rate* is the maximal accuracy over thresholds and
its *classification success of generated views* is the TPR at that threshold
(see :func:`best_threshold`).  Rates are fractions in ``[0, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SettingsError
from ..settings import DEFAULT_GRID_STEP
from .counts import RATES, Counts, count_at_or_above, score_pair

__all__ = [
    "BestThreshold",
    "ThresholdSweep",
    "best_threshold",
    "exact_thresholds",
    "grid_thresholds",
    "sweep_at",
    "sweep_exact",
    "sweep_grid",
    "youden_index",
    "youden_threshold",
]

_COUNTS = ("tp", "fn", "tn", "fp")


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
        Eqs. 3-7 at every threshold, fractions.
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
        return Counts(**{name: int(getattr(self, name)[i]) for name in _COUNTS})

    def to_dict(self) -> dict[str, Any]:
        """Plain-python (JSON-serialisable) representation; arrays become lists."""
        out: dict[str, Any] = {"n_pos": int(self.n_pos), "n_neg": int(self.n_neg)}
        out["thresholds"] = [float(x) for x in self.thresholds]
        for name in _COUNTS:
            out[name] = [int(x) for x in getattr(self, name)]
        for name in RATES:
            out[name] = [float(x) for x in getattr(self, name)]
        return out


def _build_sweep(pos: NDArray[np.float64], neg: NDArray[np.float64], thresholds: NDArray[np.float64]) -> ThresholdSweep:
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
    tp = count_at_or_above(np.sort(pos), thresholds)
    fp = count_at_or_above(np.sort(neg), thresholds)
    counts: dict[str, Any] = {
        "tp": tp,
        "fn": n_pos - tp,
        "tn": n_neg - fp,
        "fp": fp,
        "correct": tp + (n_neg - fp),
        "n_pos": n_pos,
        "n_neg": n_neg,
        "total": n_pos + n_neg,
    }
    rates = {name: counts[num].astype(np.float64) / float(counts[den]) for name, (num, den) in RATES.items()}
    return ThresholdSweep(
        thresholds=_readonly(thresholds.astype(np.float64)),
        n_pos=n_pos,
        n_neg=n_neg,
        **{name: _readonly(counts[name]) for name in _COUNTS},
        **{name: _readonly(rate) for name, rate in rates.items()},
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
    scores_pos, scores_neg : array_like, shapes (N,) and (M,)
        Scores of the views and of the negatives, in ``[0, 1]``.

    Returns
    -------
    ThresholdSweep
        With ``T <= N + M + 2`` thresholds.
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    return _build_sweep(pos, neg, exact_thresholds(pos, neg))


def grid_thresholds(step: float = DEFAULT_GRID_STEP) -> NDArray[np.float64]:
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
        raise SettingsError(f"step must lie in (0, 1], got {step!r}")
    n = int(np.floor(1.0 / s + 1e-9))
    grid = np.round(np.arange(n + 1, dtype=np.float64) * s, 10)
    grid = grid[grid <= 1.0]
    if grid[-1] < 1.0:
        grid = np.append(grid, 1.0)
    return grid


def sweep_grid(scores_pos: ArrayLike, scores_neg: ArrayLike, step: float = DEFAULT_GRID_STEP) -> ThresholdSweep:
    """Sweep on the paper's grid ``0, 0.04, ..., 1.0`` (26 points for 0.04).

    Parameters
    ----------
    scores_pos, scores_neg : array_like, shapes (N,) and (M,)
    step : float
        Grid spacing; see :func:`grid_thresholds`.

    Returns
    -------
    ThresholdSweep
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    return _build_sweep(pos, neg, grid_thresholds(step))


def sweep_at(scores_pos: ArrayLike, scores_neg: ArrayLike, thresholds: ArrayLike) -> ThresholdSweep:
    """Sweep at user-given thresholds (sorted and de-duplicated first).

    Parameters
    ----------
    scores_pos, scores_neg : array_like, shapes (N,) and (M,)
    thresholds : array_like, shape (T,)
        Any non-NaN values.

    Returns
    -------
    ThresholdSweep
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    t = np.asarray(thresholds, dtype=np.float64).ravel()
    if t.size == 0:
        raise SettingsError("thresholds must not be empty")
    if np.any(np.isnan(t)):
        raise SettingsError("thresholds must not contain NaN")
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
        Eqs. 3-7 at ``threshold``, fractions.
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
        out: dict[str, Any] = {f.name: float(getattr(self, f.name)) for f in fields(self) if f.name not in ("counts", "index")}
        return {**out, "counts": self.counts.to_dict(), "index": int(self.index)}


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
        raise SettingsError("the sweep has no thresholds")
    # np.lexsort sorts by the last key first: maximise key, then tp, then
    # minimise the threshold.
    order = np.lexsort((sweep.thresholds, -sweep.tp, -key))
    return int(order[0])


def _best_from_index(sweep: ThresholdSweep, index: int) -> BestThreshold:
    rates = {name: float(getattr(sweep, name)[index]) for name in RATES}
    return BestThreshold(threshold=float(sweep.thresholds[index]), counts=sweep.counts(index), index=int(index), **rates)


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
