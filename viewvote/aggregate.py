"""Aggregate per-view predictions into one label for the object.

- :func:`majority_vote`: the paper's "most common labeling", the mode of the per-view top-1
  labels. Ties go to the class with the higher mean probability, then to the lower index.
- :func:`soft_vote`: the argmax of the mean probability over views (uses every view's
  confidence, not just its winner).
- :func:`log_vote`: the argmax of the summed log-probabilities (product rule, as if the views
  were independent experts): one confident veto counts.
- :func:`top_k`: classes ranked by mean probability with their margins.
- :func:`summarize_target`: how the views score on the expected class(es).
- :func:`aggregate_all`: all of the above for one :class:`~viewvote.classify.Predictions`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from .classify import Predictions
from .errors import SettingsError
from .networks import resolve_target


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
    winner, runner_up = float(np.exp(mean_log[first])), float(np.exp(mean_log[second]))
    return Vote(int(first), labels[first], winner, winner - runner_up)


VoteFunction = Callable[[NDArray[np.floating], "tuple[str, ...] | list[str]"], Vote]

VOTES: dict[str, VoteFunction] = {"majority": majority_vote, "soft": soft_vote, "log": log_vote}
"""The aggregations of per-view predictions into one label, by name (studies report any of them)."""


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
        out.append(
            {
                "rank": rank + 1,
                "label": labels[i],
                "index": int(i),
                "mean_probability": float(mean[i]),
                "votes": int(votes[i]),
                "margin": float(mean[i] - following),
            }
        )
    return out


def _check(probabilities: NDArray[np.floating]) -> None:
    if probabilities.ndim != 2 or len(probabilities) == 0:
        raise SettingsError(f"need (N, C) probabilities with N >= 1, got shape {probabilities.shape}")
    if probabilities.shape[1] < 2:
        raise SettingsError("need at least two classes to vote")


@dataclass(frozen=True)
class TargetSummary:
    """How the views score on the expected class(es).

    Attributes
    ----------
    name : str
        The target as given.
    classes : list of str
        The network's classes it resolved to.
    top1_share : float
        Share of views whose top-1 label is one of ``classes``, in [0, 1].
    mean_score : float
        Mean over views of the target classes' probability mass, in [0, 1].
    top1_share_by_polar : dict
        Polar angle (degrees, as a string) -> top-1 share on that ring.
    """

    name: str
    classes: list[str]
    top1_share: float
    mean_score: float
    top1_share_by_polar: dict[str, float]

    def text(self) -> str:
        """One line: the target, its classes, the top-1 share (percent) and the mean score."""
        return (
            f"target {self.name!r} ({', '.join(self.classes)}): top-1 in {100 * self.top1_share:.1f}% of views, "
            f"mean score {self.mean_score:.3f}"
        )


def summarize_target(predictions: Predictions, target: str | Sequence[str]) -> TargetSummary:
    """Top-1 share and mean score of ``target`` over the views, overall and per polar ring.

    Parameters
    ----------
    predictions : Predictions
        (N, C) probabilities of N views.
    target : str or sequence of str
        Class names (see :func:`viewvote.networks.resolve_target`).
    """
    classes = resolve_target(target, predictions.labels)
    hit = np.isin(predictions.top1, classes)
    by_polar = {}
    for polar in np.unique(predictions.polar[np.isfinite(predictions.polar)]):
        ring = predictions.polar == polar
        by_polar[f"{polar:g}"] = float(hit[ring].mean())
    name = target if isinstance(target, str) else ", ".join(target)
    return TargetSummary(
        name,
        [predictions.labels[i] for i in classes],
        float(hit.mean()),
        float(predictions.target_score(classes).mean()),
        by_polar,
    )


class Aggregation(TypedDict):
    """What :func:`aggregate_all` returns (the keyword arguments of a ``ClassificationResult``)."""

    majority: Vote
    soft: Vote
    log: Vote
    votes: dict[str, int]
    top_k: list[dict[str, object]]
    target: TargetSummary | None


def aggregate_all(predictions: Predictions, target: str | Sequence[str] | None = None, k: int = 5) -> Aggregation:
    """Every aggregation of ``predictions``: majority, soft and log votes, vote counts, top-``k``, target.

    Parameters
    ----------
    predictions : Predictions
        (N, C) probabilities of N >= 1 views.
    target : str or sequence of str, optional
        Expected class name(s); ``'target'`` is None without one.
    k : int
        Length of the ``'top_k'`` ranking.
    """
    p, labels = predictions.probabilities, predictions.labels
    return {
        "majority": majority_vote(p, labels),
        "soft": soft_vote(p, labels),
        "log": log_vote(p, labels),
        "votes": vote_counts(p, labels),
        "top_k": top_k(p, labels, k),
        "target": summarize_target(predictions, target) if target else None,
    }
