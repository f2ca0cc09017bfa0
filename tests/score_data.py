"""Score data shared by the tests of viewvote.evaluate (counts, sweep, metrics, and sklearn's confusion matrix)."""

from __future__ import annotations

import numpy as np
from sklearn.metrics import confusion_matrix

from viewvote.evaluate.counts import Counts


def continuous(seed: int, n_pos: int = 420, n_neg: int = 350) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.beta(4, 2, n_pos), rng.beta(2, 4, n_neg)


def discrete(seed: int, n_pos: int = 200, n_neg: int = 150) -> tuple[np.ndarray, np.ndarray]:
    """Heavily tied scores on a 0.1 grid, including exact 0.0 and 1.0."""
    rng = np.random.default_rng(seed)
    pos = np.round(rng.choice(np.linspace(0, 1, 11), n_pos, p=np.linspace(1, 3, 11) / 22), 1)
    neg = np.round(rng.choice(np.linspace(0, 1, 11), n_neg, p=np.linspace(3, 1, 11) / 22), 1)
    return pos, neg


def tiny_probabilities(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """1000-class probabilities are spread thin: best thresholds are tiny."""
    rng = np.random.default_rng(seed)
    return rng.beta(0.5, 20, 420), rng.beta(0.3, 60, 350)


DATASETS = {
    "continuous0": lambda: continuous(0),
    "continuous1": lambda: continuous(1, 60, 500),
    "discrete0": lambda: discrete(0),
    "discrete1": lambda: discrete(1, 30, 300),
    "tiny": lambda: tiny_probabilities(2),
    "separable": lambda: (np.linspace(0.6, 1.0, 40), np.linspace(0.0, 0.4, 30)),
    "one_each": lambda: (np.array([0.3]), np.array([0.7])),
}
"""Name -> a function giving (scores of the views (N,), scores of the negatives (M,))."""


def sk_counts(pos: np.ndarray, neg: np.ndarray, t: float) -> Counts:
    """The confusion counts at threshold ``t`` by scikit-learn."""
    y_true = np.r_[np.ones(pos.size, int), np.zeros(neg.size, int)]
    y_pred = (np.r_[pos, neg] >= t).astype(int)
    (tn, fp), (fn, tp) = confusion_matrix(y_true, y_pred, labels=[0, 1])
    return Counts(tp=int(tp), fn=int(fn), tn=int(tn), fp=int(fp))


def paper_scores() -> tuple[np.ndarray, np.ndarray, float]:
    """Table 3, YOLO: 420 views, 350 negatives, TP=416, FN=4, TN=277, FP=73; and the threshold that gives it."""
    rng = np.random.default_rng(42)
    fn_pos = rng.uniform(0.0, 0.04, 4)  # rejected views, below every negative
    tn_neg = rng.uniform(0.05, 0.48, 277)  # rejected negatives
    tp_pos = rng.uniform(0.52, 0.85, 416)  # accepted views
    fp_neg = rng.uniform(0.86, 1.0, 73)  # accepted negatives, above every view
    pos = rng.permutation(np.r_[fn_pos, tp_pos])
    neg = rng.permutation(np.r_[tn_neg, fp_neg])
    return pos, neg, float(tp_pos.min())
