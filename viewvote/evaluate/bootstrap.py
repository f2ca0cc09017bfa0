"""Bootstrap confidence intervals that respect the correlation of neighbouring views.

Why a block bootstrap
---------------------
The generated views of an object sit on a grid of azimuth columns (the paper
uses 60 azimuths at 6 degree steps times 7 polar angles = 420 views).
Neighbouring views look alike, so their scores are strongly correlated: a
network that fails at 40 degrees usually also fails at 34 and 46 degrees.
Resampling single views i.i.d. pretends each view is independent evidence and
gives intervals that are too narrow.

Method
------
*Positives* (generated views) are resampled with a **circular block
bootstrap** over azimuth columns (Politis & Romano 1992; Kuensch 1989):

1. The ``A`` azimuth columns ``0 .. A-1`` are arranged on a circle (azimuth
   wraps around 360 degrees).
2. A block is ``block_size`` contiguous columns starting at a uniformly drawn
   column, wrapping around: ``(s, s+1, ..., s+block_size-1) mod A``.
3. Blocks are drawn with replacement until ``A`` columns are drawn
   (``ceil(A / block_size)`` blocks; the last one is truncated).
4. The resample holds *all* views of every drawn column, as many times as the
   column was drawn.  Whole columns (all polar angles of an azimuth) are kept
   together, so the correlation between polar angles of one azimuth is kept
   as well as the correlation between neighbouring azimuths.

The default block of ``round(A * 30 / 360)`` columns spans about 30 degrees
(5 columns at 6 degree steps).  ``block_size=1`` is an i.i.d. bootstrap over
columns.

*Negatives* are independent images and are resampled i.i.d. (``M`` draws
with replacement).

In every replicate the threshold is **re-optimised**: the statistic is the
maximal accuracy over thresholds (the overall success rate) and the TPR at
that threshold (the classification success of generated views), chosen with
the tie rule of :func:`viewvote.evaluate.sweep.best_threshold`.  The
interval is the percentile interval ``[q(alpha/2), q(1-alpha/2)]`` of the
replicates, ``alpha = 1 - confidence``.

Implementation
--------------
All random numbers are drawn up front by :func:`draw_resamples` from
``numpy.random.default_rng(seed)``, so results depend only on the seed.  Each replicate's confusion counts at
every threshold of the exact sweep of the original data are built with one
``bincount`` and a reversed cumulative sum (the resample's scores are a
subset of the original scores, so this grid holds every confusion matrix the
resample can reach); replicates are processed in chunks to bound memory.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SettingsError
from ..settings import DEFAULT_BOOTSTRAP
from .counts import score_pair
from .sweep import BestThreshold, best_threshold, exact_thresholds, sweep_exact

__all__ = [
    "BootstrapInterval",
    "Interval",
    "block_resample_indices",
    "bootstrap_interval",
    "bootstrap_replicates",
    "default_block_size",
    "draw_block_columns",
    "draw_resamples",
    "gather_column_views",
]

_CHUNK = 256  # replicates processed at once
METHOD = (
    "percentile; circular block bootstrap of views over azimuth columns, "
    "iid bootstrap of negatives; threshold re-optimised per replicate"
)


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------


def _as_azimuth_index(view_azimuth_index: ArrayLike, n_azimuth: int | None) -> tuple[NDArray[np.int64], int]:
    """Validate azimuth column indices.

    Parameters
    ----------
    view_azimuth_index : array_like of int, shape (N,)
        Azimuth column of every view, in ``0 .. A-1``.
    n_azimuth : int or None
        Number of columns ``A``; ``None`` means ``max(index) + 1``.

    Returns
    -------
    index : ndarray of int64, shape (N,)
    n_azimuth : int
    """
    raw = np.asarray(view_azimuth_index)
    if raw.ndim != 1:
        raise SettingsError(f"view_azimuth_index must be 1-D, got shape {raw.shape}")
    if raw.size == 0:
        raise SettingsError("view_azimuth_index is empty")
    whole_floats = np.issubdtype(raw.dtype, np.floating) and np.all(raw == np.round(raw))
    if not (np.issubdtype(raw.dtype, np.integer) or whole_floats):
        raise SettingsError("view_azimuth_index must hold integers")
    idx = raw.astype(np.int64)
    if idx.min() < 0:
        raise SettingsError("view_azimuth_index must be non-negative")
    a = int(idx.max()) + 1 if n_azimuth is None else int(n_azimuth)
    if a < 1:
        raise SettingsError(f"n_azimuth must be >= 1, got {n_azimuth!r}")
    if idx.max() >= a:
        raise SettingsError(f"view_azimuth_index has values >= n_azimuth ({a})")
    return idx, a


def default_block_size(n_azimuth: int, degrees: float = 30.0) -> int:
    """Number of azimuth columns spanning about ``degrees`` (at least 1).

    Parameters
    ----------
    n_azimuth : int
        Number of columns ``A`` covering 360 degrees.
    degrees : float

    Returns
    -------
    int
        ``5`` for ``A == 60`` (6 degree steps) and 30 degrees.
    """
    return int(min(n_azimuth, max(1, round(n_azimuth * degrees / 360.0))))


def _check_block_size(block_size: int, n_azimuth: int) -> int:
    b = int(block_size)
    if b != block_size or not 1 <= b <= n_azimuth:
        raise SettingsError(f"block_size must be an integer in [1, {n_azimuth}], got {block_size!r}")
    return b


def _block_size(block_size: int | None, n_azimuth: int) -> int:
    """``block_size`` validated, or :func:`default_block_size` for ``None``."""
    return default_block_size(n_azimuth) if block_size is None else _check_block_size(block_size, n_azimuth)


# ---------------------------------------------------------------------------
# resampling helpers
# ---------------------------------------------------------------------------


def draw_block_columns(n_azimuth: int, block_size: int, n_boot: int, rng: np.random.Generator) -> NDArray[np.int64]:
    """Draw circular blocks of azimuth columns for ``n_boot`` replicates.

    Parameters
    ----------
    n_azimuth : int
        Number of columns ``A``.
    block_size : int
        Columns per block, ``1 <= block_size <= A``.
    n_boot : int
        Number of replicates ``B``.
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of int64, shape (B, A)
        Drawn column indices; row ``b`` is ``ceil(A / block_size)`` blocks of
        contiguous (mod ``A``) columns, concatenated and truncated to ``A``.
    """
    size = _check_block_size(block_size, n_azimuth)
    n_blocks = -(-n_azimuth // size)
    starts = rng.integers(0, n_azimuth, size=(int(n_boot), n_blocks), dtype=np.int64)
    cols = (starts[:, :, None] + np.arange(size, dtype=np.int64)) % n_azimuth
    return cols.reshape(int(n_boot), n_blocks * size)[:, :n_azimuth]


def gather_column_views(
    view_azimuth_index: NDArray[np.int64], columns: NDArray[np.int64], n_azimuth: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """All views of the drawn columns, for many replicates at once.

    Parameters
    ----------
    view_azimuth_index : ndarray of int64, shape (N,)
        Column of every view.
    columns : ndarray of int64, shape (B, C)
        Drawn columns per replicate.
    n_azimuth : int

    Returns
    -------
    replicate : ndarray of int64, shape (K,)
        Replicate each drawn view belongs to (ascending).
    view : ndarray of int64, shape (K,)
        Index into the N views; for each drawn column, all its views in
        ascending view order.
    """
    order = np.argsort(view_azimuth_index, kind="stable")
    per_col = np.bincount(view_azimuth_index, minlength=n_azimuth).astype(np.int64)
    col_start = np.concatenate([[0], np.cumsum(per_col)[:-1]]).astype(np.int64)

    flat = columns.reshape(-1)
    sizes = per_col[flat]
    entry = np.repeat(np.arange(flat.size, dtype=np.int64), sizes)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    within = np.arange(entry.size, dtype=np.int64) - offsets[entry]
    view = order[col_start[flat[entry]] + within]
    replicate = entry // columns.shape[1]
    return replicate.astype(np.int64), view.astype(np.int64)


def block_resample_indices(
    view_azimuth_index: ArrayLike,
    block_size: int | None = None,
    n_azimuth: int | None = None,
    seed: int | np.random.Generator = 0,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """One circular block resample of the generated views.

    Parameters
    ----------
    view_azimuth_index : array_like of int, shape (N,)
        Azimuth column of every view.
    block_size : int or None
        Columns per block; ``None`` -> :func:`default_block_size`.
    n_azimuth : int or None
        Number of columns ``A``; ``None`` -> ``max(index) + 1``.
    seed : int or numpy.random.Generator

    Returns
    -------
    columns : ndarray of int64, shape (A,)
        The drawn columns, in drawing order.
    indices : ndarray of int64, shape (K,)
        Indices of the resampled views: every view of every drawn column
        (repeated as often as the column was drawn).
    """
    idx, a = _as_azimuth_index(view_azimuth_index, n_azimuth)
    size = _block_size(block_size, a)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    cols = draw_block_columns(a, size, 1, rng)
    _, view = gather_column_views(idx, cols, a)
    return cols[0], view


def draw_resamples(
    n_azimuth: int, n_neg: int, n_boot: int, block_size: int, seed: int = 0
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """All random draws of a bootstrap run (what :func:`bootstrap_replicates` uses).

    Parameters
    ----------
    n_azimuth : int
        Number of azimuth columns ``A``.
    n_neg : int
        Number of negatives ``M``.
    n_boot : int
        Number of replicates ``B``.
    block_size : int
        Columns per block.
    seed : int

    Returns
    -------
    columns : ndarray of int64, shape (B, A)
        Drawn azimuth columns per replicate (see :func:`draw_block_columns`).
    negatives : ndarray of int64, shape (B, M)
        Indices of the negatives drawn i.i.d. with replacement.
    """
    rng = np.random.default_rng(seed)
    columns = draw_block_columns(n_azimuth, block_size, n_boot, rng)
    negatives = rng.integers(0, n_neg, size=(int(n_boot), int(n_neg)), dtype=np.int64)
    return columns, negatives


# ---------------------------------------------------------------------------
# replicate statistics
# ---------------------------------------------------------------------------


def _counts_at_or_above(replicate: NDArray[np.int64], bins: NDArray[np.int64], n_rep: int, n_thr: int) -> NDArray[np.int64]:
    """Per replicate, number of drawn scores ``>=`` each threshold.

    Parameters
    ----------
    replicate : ndarray of int64, shape (K,)
        Replicate (``0 .. n_rep-1``) of each drawn score.
    bins : ndarray of int64, shape (K,)
        Threshold index of each drawn score (its score equals that threshold).
    n_rep, n_thr : int

    Returns
    -------
    ndarray of int64, shape (n_rep, n_thr)
    """
    hist = np.bincount(replicate * n_thr + bins, minlength=n_rep * n_thr)
    hist = hist.reshape(n_rep, n_thr)
    return np.cumsum(hist[:, ::-1], axis=1)[:, ::-1].astype(np.int64)


def _best_per_replicate(
    tp: NDArray[np.int64], fp: NDArray[np.int64], n_neg: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Maximal accuracy and TPR at it, per replicate (tie rule of ``best_threshold``).

    Parameters
    ----------
    tp, fp : ndarray of int64, shape (B, T)
        Counts at ascending thresholds; column 0 accepts every image.
    n_neg : int

    Returns
    -------
    success : ndarray of float64, shape (B,)
    tpr : ndarray of float64, shape (B,)
    valid : ndarray of bool, shape (B,)
        False where a replicate drew no positive view.
    """
    n_pos = tp[:, 0]
    correct = tp + (n_neg - fp)
    # exact lexicographic key: max correct, then max tp; argmax takes the
    # first (= lowest) threshold among remaining ties.
    key = correct * (int(n_pos.max()) + 1) + tp
    k = np.argmax(key, axis=1)
    rows = np.arange(tp.shape[0])
    valid = n_pos > 0
    safe_pos = np.where(valid, n_pos, 1)
    success = correct[rows, k] / (n_pos + n_neg).astype(np.float64)
    tpr = tp[rows, k] / safe_pos.astype(np.float64)
    return success, tpr, valid


def bootstrap_replicates(
    scores_pos: ArrayLike,
    scores_neg: ArrayLike,
    view_azimuth_index: ArrayLike,
    n_boot: int = DEFAULT_BOOTSTRAP,
    block_size: int | None = None,
    seed: int = 0,
    n_azimuth: int | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bootstrap replicates of the overall success rate and the TPR at the best threshold.

    Parameters
    ----------
    scores_pos : array_like, shape (N,)
        Scores of the generated views.
    scores_neg : array_like, shape (M,)
        Scores of the negatives.
    view_azimuth_index : array_like of int, shape (N,)
        Azimuth column (``0 .. A-1``) of every view.
    n_boot : int
        Number of replicates ``B``.
    block_size : int or None
        Azimuth columns per block; ``None`` -> about 30 degrees
        (:func:`default_block_size`).
    seed : int
    n_azimuth : int or None
        Number of columns ``A``; ``None`` -> ``max(index) + 1``.

    Returns
    -------
    success : ndarray of float64, shape (B',)
        Maximal accuracy of every replicate.
    tpr : ndarray of float64, shape (B',)
        TPR at that replicate's best threshold.
        ``B' <= B``: replicates that drew no view (possible only when many
        columns are empty) are dropped.
    """
    pos, neg = score_pair(scores_pos, scores_neg)
    idx, a = _as_azimuth_index(view_azimuth_index, n_azimuth)
    if idx.size != pos.size:
        raise SettingsError(f"view_azimuth_index has {idx.size} entries but scores_pos has {pos.size}")
    n_boot = int(n_boot)
    if n_boot < 1:
        raise SettingsError("n_boot must be >= 1")
    size = _block_size(block_size, a)

    thresholds = exact_thresholds(pos, neg)
    n_thr = thresholds.size
    pos_bin = np.searchsorted(thresholds, pos).astype(np.int64)
    neg_bin = np.searchsorted(thresholds, neg).astype(np.int64)

    columns, neg_draws = draw_resamples(a, neg.size, n_boot, size, seed)

    success_parts: list[NDArray[np.float64]] = []
    tpr_parts: list[NDArray[np.float64]] = []
    for lo in range(0, n_boot, _CHUNK):
        hi = min(n_boot, lo + _CHUNK)
        n_rep = hi - lo
        rep, view = gather_column_views(idx, columns[lo:hi], a)
        tp = _counts_at_or_above(rep, pos_bin[view], n_rep, n_thr)
        neg_rep = np.repeat(np.arange(n_rep, dtype=np.int64), neg.size)
        fp = _counts_at_or_above(neg_rep, neg_bin[neg_draws[lo:hi].ravel()], n_rep, n_thr)
        success, tpr, valid = _best_per_replicate(tp, fp, neg.size)
        success_parts.append(success[valid])
        tpr_parts.append(tpr[valid])
    success_all = np.concatenate(success_parts)
    tpr_all = np.concatenate(tpr_parts)
    if success_all.size == 0:
        raise SettingsError("no bootstrap replicate drew any generated view")
    return success_all, tpr_all


@dataclass(frozen=True)
class Interval:
    """A percentile interval around a value on the full data.

    Attributes
    ----------
    estimate : float
        The value on the full data (a fraction, not percent).
    low, high : float
        The ``alpha / 2`` and ``1 - alpha / 2`` quantiles of the replicates.
    """

    estimate: float
    low: float
    high: float

    @classmethod
    def of(cls, replicates: NDArray[np.float64], estimate: float, confidence: float) -> Interval:
        """The percentile interval of ``replicates`` (B,) at ``confidence`` around ``estimate``."""
        alpha = 1.0 - confidence
        low, high = np.quantile(replicates, [alpha / 2.0, 1.0 - alpha / 2.0])
        return cls(float(estimate), float(low), float(high))

    def to_dict(self) -> dict[str, float]:
        """``{"estimate", "low", "high"}``."""
        return {"estimate": self.estimate, "low": self.low, "high": self.high}


@dataclass(frozen=True)
class BootstrapInterval:
    """Bootstrap intervals of the overall success rate and of the TPR at the best threshold.

    Attributes
    ----------
    success_rate : Interval
        Of the maximal accuracy over thresholds (fractions).
    tpr_at_best : Interval
        Of the TPR at each replicate's best threshold (fractions).
    threshold : float
        The best threshold on the full data.
    confidence : float
        In ``(0, 1)``.
    n_boot, n_valid : int
        Replicates drawn, and those that drew at least one view.
    block_size, n_azimuth : int
        Azimuth columns per block, and columns in all.
    seed : int
    method : str
        How the intervals were made, in words.
    """

    success_rate: Interval
    tpr_at_best: Interval
    threshold: float
    confidence: float
    n_boot: int
    n_valid: int
    block_size: int
    n_azimuth: int
    seed: int
    method: str = METHOD

    def to_dict(self) -> dict[str, Any]:
        """Plain python types, the intervals as ``{"estimate", "low", "high"}`` dicts."""
        return {
            "success_rate": self.success_rate.to_dict(),
            "tpr_at_best": self.tpr_at_best.to_dict(),
            **{f.name: getattr(self, f.name) for f in fields(self)[2:]},
        }


def bootstrap_interval(
    scores_pos: ArrayLike,
    scores_neg: ArrayLike,
    view_azimuth_index: ArrayLike,
    n_boot: int = DEFAULT_BOOTSTRAP,
    block_size: int | None = None,
    confidence: float = 0.95,
    seed: int = 0,
    n_azimuth: int | None = None,
    best: BestThreshold | None = None,
) -> BootstrapInterval:
    """Percentile intervals for the overall success rate and the TPR at the best threshold.

    See the module docstring for the method (circular block bootstrap of the
    views over azimuth columns, i.i.d. bootstrap of the negatives, threshold
    re-optimised per replicate) and :func:`bootstrap_replicates` for every
    parameter but ``confidence``.

    Parameters
    ----------
    confidence : float
        In ``(0, 1)``.
    best : BestThreshold, optional
        The best threshold of these scores when already known
        (``summarize(scores_pos, scores_neg).best``); computed from them otherwise.

    Returns
    -------
    BootstrapInterval
        Estimates are the values on the full data (fractions, not percent).
    """
    conf = float(confidence)
    if not 0.0 < conf < 1.0:
        raise SettingsError(f"confidence must lie in (0, 1), got {confidence!r}")
    pos, neg = score_pair(scores_pos, scores_neg)
    idx, a = _as_azimuth_index(view_azimuth_index, n_azimuth)
    size = _block_size(block_size, a)
    success, tpr = bootstrap_replicates(pos, neg, idx, n_boot=n_boot, block_size=size, seed=seed, n_azimuth=a)
    if best is None:
        best = best_threshold(sweep_exact(pos, neg))
    return BootstrapInterval(
        success_rate=Interval.of(success, best.accuracy, conf),
        tpr_at_best=Interval.of(tpr, best.tpr, conf),
        threshold=float(best.threshold),
        confidence=conf,
        n_boot=int(n_boot),
        n_valid=int(success.size),
        block_size=int(size),
        n_azimuth=int(a),
        seed=int(seed),
    )
