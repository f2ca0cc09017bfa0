"""Aggregate per-view predictions into one label for the object.

- :func:`majority_vote`: the paper's "most common labeling", the mode of the per-view top-1
  labels. Ties go to the class with the higher mean probability, then to the lower index.
- :func:`soft_vote`: the argmax of the mean probability over views (uses every view's
  confidence, not just its winner).
- :func:`log_vote`: the argmax of the summed log-probabilities (product rule, as if the views
  were independent experts): one confident veto counts.
- :func:`top_k`: classes ranked by mean probability with their margins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Vote:
    """The winner of an aggregation.

    Attributes
    ----------
    index : int
        Class index.
    label : str
    score : float
        Votes share (majority) or mean probability (soft) of the winner.
    margin : float
        Winner's score minus the runner-up's.
    """

    index: int
    label: str
    score: float
    margin: float


def vote_counts(probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str]) -> dict[str, int]:
    """Top-1 votes per class, most votes first (classes without votes left out).

    Parameters
    ----------
    probabilities : (N, C) float
    labels : C class names
    """
    counts = np.bincount(probabilities.argmax(axis=1), minlength=probabilities.shape[1])
    mean = probabilities.mean(axis=0)
    order = np.lexsort((np.arange(len(counts)), -mean, -counts))
    return {labels[i]: int(counts[i]) for i in order if counts[i] > 0}


def _ranked(score: NDArray[np.float64], tie: NDArray[np.float64]) -> NDArray[np.int64]:
    return np.lexsort((np.arange(len(score)), -tie, -score))


def majority_vote(probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str]) -> Vote:
    """The most common top-1 label over views (the paper's aggregation).

    Parameters
    ----------
    probabilities : (N, C) float
    labels : C class names

    Returns
    -------
    Vote
        ``score`` is the winner's share of the N views, ``margin`` its lead in shares.
    """
    _check(probabilities)
    n = len(probabilities)
    share = np.bincount(probabilities.argmax(axis=1), minlength=probabilities.shape[1]) / n
    order = _ranked(share, probabilities.mean(axis=0))
    first, second = order[0], order[1] if len(order) > 1 else order[0]
    return Vote(int(first), labels[first], float(share[first]), float(share[first] - share[second]))


def soft_vote(probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str]) -> Vote:
    """The class of highest mean probability over views."""
    return _argmax_vote(probabilities.mean(axis=0, dtype=np.float64), labels, probabilities)


def log_vote(probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str], eps: float = 1e-12) -> Vote:
    """The class of highest mean log-probability over views (geometric-mean rule).

    ``score`` is the geometric-mean probability of the winner.
    """
    _check(probabilities)
    mean_log = np.log(np.clip(probabilities, eps, 1.0)).mean(axis=0, dtype=np.float64)
    order = _ranked(mean_log, probabilities.mean(axis=0))
    first, second = order[0], order[1]
    return Vote(int(first), labels[first], float(np.exp(mean_log[first])), float(np.exp(mean_log[first]) - np.exp(mean_log[second])))


def _argmax_vote(score: NDArray[np.float64], labels: tuple[str, ...] | list[str], probabilities: NDArray[np.floating]) -> Vote:
    _check(probabilities)
    order = _ranked(score, score)
    first, second = order[0], order[1]
    return Vote(int(first), labels[first], float(score[first]), float(score[first] - score[second]))


def top_k(probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str], k: int = 5) -> list[dict[str, object]]:
    """Classes ranked by mean probability over views.

    Returns
    -------
    list of dict
        ``rank``, ``label``, ``index``, ``mean_probability``, ``votes`` (top-1 count),
        ``margin`` (to the next rank).
    """
    _check(probabilities)
    mean = probabilities.mean(axis=0, dtype=np.float64)
    votes = np.bincount(probabilities.argmax(axis=1), minlength=probabilities.shape[1])
    order = _ranked(mean, mean)[: k + 1]
    out = []
    for rank, i in enumerate(order[:k]):
        following = mean[order[rank + 1]] if rank + 1 < len(order) else 0.0
        out.append({"rank": rank + 1, "label": labels[i], "index": int(i), "mean_probability": float(mean[i]),
                    "votes": int(votes[i]), "margin": float(mean[i] - following)})
    return out


def _check(probabilities: NDArray[np.floating]) -> None:
    if probabilities.ndim != 2 or len(probabilities) == 0:
        raise ValueError(f"need (N, C) probabilities with N >= 1, got shape {probabilities.shape}")
    if probabilities.shape[1] < 2:
        raise ValueError("need at least two classes to vote")
