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

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from ..classify.scores import Predictions
from ..errors import SettingsError
from ..networks import resolve_target, wordnet
from ..networks.labels import ClassTree, class_tree, label_set_of
from ..networks.registry import label_sets
from ..settings import AggregationName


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
    classes : tuple of int
        The classes the answer stands for: ``(index,)`` for a class; every class below the node
        for a :func:`hierarchy_vote` answered above the classes (``index`` is then -1).
    """

    index: int
    label: str
    score: float
    margin: float
    classes: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.classes and self.index >= 0:
            object.__setattr__(self, "classes", (self.index,))

    def is_within(self, accepted: Iterable[int]) -> bool:
        """Whether the answer is an accepted class or a node below accepted classes only (correct)."""
        return set(self.classes) <= set(accepted)

    def is_above(self, accepted: Iterable[int]) -> bool:
        """Whether the answer is a node above an accepted class that also covers others (correct but general)."""
        covered = set(self.classes)
        return bool(covered & set(accepted)) and not covered <= set(accepted)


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


def solid_angle_weights(polar: NDArray[np.floating]) -> NDArray[np.float64]:
    """The area of the unit sphere each view stands for, steradians.

    Views are grouped into rings of equal polar angle; a ring stands for the band between the
    midpoints to its neighbouring rings (the outermost rings reach half a gap further, clipped to
    the poles), and each of its views for an equal share of the band: ``2 pi (cos lo - cos hi) / n``.
    On the paper's grid a view of a pole ring stands for about 1/15 of what an equator view does; on a
    Fibonacci sphere every view gets about ``4 pi / N``.

    Parameters
    ----------
    polar : (N,) float
        Polar angles, degrees; NaN (images that are not views) gives equal weights.

    Returns
    -------
    (N,) float64
        Steradians; they sum to the area of the band of the sphere the rings cover (``4 pi`` for
        rings from 0 to 180 degrees).
    """
    polar = np.asarray(polar, np.float64)
    n = len(polar)
    if n == 0 or not np.isfinite(polar).all():
        return np.full(n, 4 * np.pi / max(n, 1))
    rings, ring_of, counts = np.unique(np.round(polar, 6), return_inverse=True, return_counts=True)
    if len(rings) == 1:
        return np.full(n, 4 * np.pi / n)
    middle = (rings[1:] + rings[:-1]) / 2
    low = np.concatenate([[max(0.0, rings[0] - (rings[1] - rings[0]) / 2)], middle])
    high = np.concatenate([middle, [min(180.0, rings[-1] + (rings[-1] - rings[-2]) / 2)]])
    band = 2 * np.pi * (np.cos(np.radians(low)) - np.cos(np.radians(high)))
    return (band / counts)[ring_of]


def confidence(probabilities: NDArray[np.floating]) -> NDArray[np.float64]:
    """One minus each view's normalised entropy: 1 for a one-hot prediction, 0 for a uniform one.

    Parameters
    ----------
    probabilities : (N, C) float

    Returns
    -------
    (N,) float64 in [0, 1]
        ``1 - H(p) / log C`` with ``H(p) = -sum p log p`` (natural log, ``0 log 0 = 0``).
    """
    p = np.asarray(probabilities, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        entropy = -np.where(p > 0, p * np.log(p), 0.0).sum(axis=1)
    return np.clip(1.0 - entropy / np.log(p.shape[1]), 0.0, 1.0)


def weighted_soft_vote(
    probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str], weights: NDArray[np.floating]
) -> Vote:
    """The class of highest weighted mean probability, ``sum_i w_i p_i / sum_i w_i``.

    Parameters
    ----------
    probabilities : (N, C) float
    labels : C class names
    weights : (N,) float >= 0, not all zero
    """
    return _argmax_vote(_weighted_mean(probabilities, weights), labels, probabilities)


def weighted_majority_vote(
    probabilities: NDArray[np.floating], labels: tuple[str, ...] | list[str], weights: NDArray[np.floating]
) -> Vote:
    """The class whose top-1 views carry the most weight; ties as :func:`majority_vote`.

    ``score`` is the winner's share of the total weight.
    """
    _check(probabilities)
    w = np.asarray(weights, np.float64)
    share = np.bincount(probabilities.argmax(axis=1), weights=w, minlength=probabilities.shape[1]) / w.sum()
    order = _ranked(share, _weighted_mean(probabilities, w))
    first, second = order[0], order[1]
    return Vote(int(first), labels[first], float(share[first]), float(share[first] - share[second]))


def most_confident(weights: NDArray[np.floating], certainty: NDArray[np.floating], share: float = 0.25) -> NDArray[np.bool_]:
    """The most certain views that together carry ``share`` of the weight (at least one view).

    Parameters
    ----------
    weights : (N,) float >= 0
        What each view counts for (e.g. :func:`solid_angle_weights`).
    certainty : (N,) float
        Higher is more certain (e.g. :func:`confidence`); ties keep the view order.
    share : float in (0, 1]

    Returns
    -------
    (N,) bool
    """
    w = np.asarray(weights, np.float64)
    order = np.argsort(-np.asarray(certainty, np.float64), kind="stable")
    before = np.cumsum(w[order]) - w[order]  # the weight of the more certain views
    chosen = np.zeros(len(w), bool)
    chosen[order[before < share * w.sum()]] = True
    chosen[order[0]] = True
    return chosen


HIERARCHY_THRESHOLD = 0.5
"""The probability a node of the class hierarchy needs to be the answer of :func:`hierarchy_vote` (a majority)."""


def hierarchy_vote(
    probabilities: NDArray[np.floating],
    labels: tuple[str, ...] | list[str],
    weights: NDArray[np.floating] | None = None,
    threshold: float = HIERARCHY_THRESHOLD,
) -> Vote:
    """The most specific node of WordNet's class hierarchy that holds more than ``threshold`` of the probability.

    The (weighted) mean probability of each class is summed over every node of the label set's
    :class:`~viewvote.networks.labels.ClassTree`; the answer is the node with the fewest classes
    below it whose sum exceeds ``threshold`` (ties: the higher sum). A class that holds a majority
    on its own is the answer; 'cup' 0.3 + 'coffee mug' 0.3 is the lowest node above both. Labels
    without WNIDs (COCO, zero-shot prompts) or without WordNet installed give the
    :func:`weighted_soft_vote`.

    Parameters
    ----------
    probabilities : (N, C) float
    labels : C class names
    weights : (N,) float, optional
        View weights (default equal).
    threshold : float in [0, 1)

    Returns
    -------
    Vote
        ``score`` is the node's probability, ``margin`` its lead over the best node of at most as
        many classes that shares none of its classes; ``classes`` the classes below it.
    """
    _check(probabilities)
    w = np.ones(len(probabilities)) if weights is None else weights
    mean = _weighted_mean(probabilities, w)
    tree = _class_tree(labels)
    if tree is None:
        return _argmax_vote(mean, labels, probabilities)
    score = tree.membership @ mean
    sizes = np.diff(tree.membership.indptr)
    candidates = np.flatnonzero(score > threshold)
    node = candidates[np.lexsort((-score[candidates], sizes[candidates]))[0]]
    classes = tree.classes[node]
    disjoint = (tree.membership[:, list(classes)].sum(axis=1).A1 == 0) & (sizes <= len(classes))
    runner_up = float(score[disjoint].max()) if disjoint.any() else 0.0
    index = classes[0] if len(classes) == 1 else -1
    name = labels[index] if index >= 0 else tree.names[node]
    return Vote(int(index), name, float(score[node]), float(score[node] - runner_up), tuple(int(c) for c in classes))


def _class_tree(labels: tuple[str, ...] | list[str]) -> ClassTree | None:
    label_set = label_set_of(labels, label_sets().values())
    if label_set is None or wordnet.missing_reason() is not None:
        return None
    return class_tree(label_set)


def _weighted_mean(probabilities: NDArray[np.floating], weights: NDArray[np.floating]) -> NDArray[np.float64]:
    w = np.asarray(weights, np.float64)
    if w.shape != (len(probabilities),) or (w < 0).any() or w.sum() <= 0:
        raise SettingsError(f"need {len(probabilities)} non-negative view weights, not all zero")
    return (w @ np.asarray(probabilities, np.float64)) / w.sum()


# --------------------------------------------------------------------------------------------
# The aggregations by name


def _area(predictions: Predictions) -> NDArray[np.float64]:
    return solid_angle_weights(predictions.polar)


def _confident(predictions: Predictions) -> Vote:
    p, area = predictions.probabilities, _area(predictions)
    chosen = most_confident(area, confidence(p))
    return weighted_soft_vote(p[chosen], predictions.labels, area[chosen])


@dataclass(frozen=True)
class Aggregation:
    """One way of turning an object's per-view predictions into its label.

    Attributes
    ----------
    name : str
        Its key (``'majority'``), as studies, ``result.json`` and the app name it.
    title : str
        A few words for tables and the app.
    vote : callable
        ``vote(predictions) -> Vote``.
    """

    name: str
    title: str
    vote: Callable[[Predictions], Vote] = field(repr=False)


AGGREGATIONS: dict[str, Aggregation] = {
    a.name: a
    for a in (
        Aggregation(
            AggregationName.MAJORITY, "most common labeling (the paper)", lambda p: majority_vote(p.probabilities, p.labels)
        ),
        Aggregation(AggregationName.SOFT, "highest mean probability", lambda p: soft_vote(p.probabilities, p.labels)),
        Aggregation(AggregationName.LOG, "highest mean log-probability", lambda p: log_vote(p.probabilities, p.labels)),
        Aggregation(
            AggregationName.AREA,
            "mean probability, views weighted by solid angle",
            lambda p: weighted_soft_vote(p.probabilities, p.labels, _area(p)),
        ),
        Aggregation(
            AggregationName.AREA_MAJORITY,
            "most common labeling, views weighted by solid angle",
            lambda p: weighted_majority_vote(p.probabilities, p.labels, _area(p)),
        ),
        Aggregation(
            AggregationName.ENTROPY,
            "mean probability, views weighted by solid angle x confidence",
            lambda p: weighted_soft_vote(p.probabilities, p.labels, _area(p) * confidence(p.probabilities)),
        ),
        Aggregation(AggregationName.CONFIDENT, "mean probability of the most confident quarter of the sphere", _confident),
        Aggregation(
            AggregationName.HIERARCHY,
            "most specific WordNet node with a majority (solid-angle weighted)",
            lambda p: hierarchy_vote(p.probabilities, p.labels, _area(p)),
        ),
    )
}
"""Every aggregation by name, the paper's majority vote first."""

VOTES: dict[str, Callable[[Predictions], Vote]] = {name: a.vote for name, a in AGGREGATIONS.items()}
"""``name -> vote(predictions)`` of every aggregation (studies report any of them)."""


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


class AllAggregations(TypedDict):
    """What :func:`aggregate_all` returns (the keyword arguments of a ``ClassificationResult``)."""

    aggregations: dict[str, Vote]
    votes: dict[str, int]
    top_k: list[dict[str, object]]
    target: TargetSummary | None


def aggregate_all(predictions: Predictions, target: str | Sequence[str] | None = None, k: int = 5) -> AllAggregations:
    """Every aggregation of ``predictions`` (:data:`AGGREGATIONS`), vote counts, top-``k``, target.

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
        "aggregations": {name: vote(predictions) for name, vote in VOTES.items()},
        "votes": vote_counts(p, labels),
        "top_k": top_k(p, labels, k),
        "target": summarize_target(predictions, target) if target else None,
    }
