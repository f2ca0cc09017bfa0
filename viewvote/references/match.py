"""Match a query descriptor to a reference library: the best label, its similarity, the unknown test.

:func:`rank_labels` scores every label of the library for one query (the nearest reference of each
label, or the label's centroid, after SimpleShot's centring on the library mean); :func:`loo_scores`
and :func:`calibrate_threshold` set the similarity below which a query is ``unknown`` from the
library alone, by leaving each reference out: a reference whose own label is taken away is a query
of a category the library does not hold, and its best similarity is what an unknown query scores.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .descriptors import l2_normalise, label_scores, similarities

MATCHES = ("nearest", "centroid")
"""How a label is scored: its most similar reference, or the mean of its references (SimpleShot)."""

DEFAULT_MATCH = "nearest"

DEFAULT_UNKNOWN_SHARE = 0.9
"""Share of the library's leave-one-label-out queries that the calibrated threshold marks unknown."""

RANKED = 5
"""Labels listed in a match, best first."""


@dataclass(frozen=True)
class Match:
    """The library's answer for one query.

    Attributes
    ----------
    label : str
        The best label (reported even when ``unknown``).
    similarity : float
        Its cosine similarity, in [-1, 1].
    unknown : bool
        ``similarity < threshold``: the query is probably none of the library's labels.
    threshold : float
    nearest : str
        The name of the most similar reference of ``label``.
    ranking : list of (label, similarity)
        The best :data:`RANKED` labels, best first.
    """

    label: str
    similarity: float
    unknown: bool
    threshold: float
    nearest: str
    ranking: list[tuple[str, float]] = field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        """The ``references`` block of ``result.json`` (without the library's own facts)."""
        return {
            "label": self.label,
            "similarity": round(self.similarity, 6),
            "unknown": self.unknown,
            "threshold": round(self.threshold, 6),
            "nearest": self.nearest,
            "next": [{"label": label, "similarity": round(s, 6)} for label, s in self.ranking[1:]],
        }


def label_similarities(
    query_unit: NDArray[np.floating],
    references_unit: NDArray[np.floating],
    reference_labels: list[str],
    labels: list[str],
    how: str = DEFAULT_MATCH,
) -> NDArray[np.float64]:
    """(Q, L) similarity of each query to each label.

    Parameters
    ----------
    query_unit : (Q, D) float
        Queries centred on the library mean and normalised, like ``references_unit``.
    references_unit : (R, D) float
    reference_labels : list of str
        R labels.
    labels : list of str
        The L distinct labels (the columns).
    how : {'nearest', 'centroid'}
    """
    if how == "nearest":
        return label_scores(similarities(query_unit, references_unit), reference_labels, labels)
    if how != "centroid":
        raise ValueError(f"unknown match {how!r}; use one of {', '.join(MATCHES)}")
    owner = np.array([labels.index(label) for label in reference_labels])
    centroids = l2_normalise(np.stack([references_unit[owner == i].mean(axis=0) for i in range(len(labels))]))
    return similarities(query_unit, centroids)


def loo_scores(
    references_unit: NDArray[np.floating], reference_labels: list[str], groups: list[str] | None = None, how: str = DEFAULT_MATCH
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Leave-one-out similarities of every reference: as a known query and as an unknown one.

    Parameters
    ----------
    references_unit : (R, D) float
        Normalised reference descriptors.
    reference_labels : list of str
    groups : list of str, optional
        References of one group (copies of one object) are left out together; default each alone.
    how : {'nearest', 'centroid'}

    Returns
    -------
    known : (K,) float64
        For each reference whose label has other references (outside its group): its best
        similarity to its own label.
    unknown : (R,) float64
        For each reference: its best similarity to any other label (its own label left out).
    """
    labels = sorted(set(reference_labels))
    groups = groups or [str(i) for i in range(len(reference_labels))]
    owner = np.array(reference_labels)
    group = np.array(groups)
    known, unknown = [], []
    for r in range(len(reference_labels)):
        keep = group != group[r]
        scores = (
            label_similarities(references_unit[r : r + 1], references_unit[keep], list(owner[keep]), labels, how)[0]
            if keep.any()
            else np.full(len(labels), -np.inf)
        )
        own = labels.index(reference_labels[r])
        if np.isfinite(scores[own]):
            known.append(scores[own])
        others = np.delete(scores, own)
        unknown.append(others.max() if len(others) and np.isfinite(others).any() else -1.0)
    return np.array(known, np.float64), np.array(unknown, np.float64)


def calibrate_threshold(unknown_scores: NDArray[np.floating], share: float = DEFAULT_UNKNOWN_SHARE) -> float:
    """The similarity below which ``share`` of the leave-one-label-out queries fall (they are then unknown).

    Parameters
    ----------
    unknown_scores : (R,) float
        From :func:`loo_scores`.
    share : float
        In [0, 1]: the quantile taken (0: nothing is ever unknown, -1 returned).

    Returns
    -------
    float
        A threshold in [-1, 1]; a query is unknown when its best similarity is below it.
    """
    scores = np.asarray(unknown_scores, np.float64)
    if not len(scores) or share <= 0:
        return -1.0
    # just above the share-quantile, so that exactly that share of the calibration scores is below it
    return float(min(1.0, np.nextafter(np.quantile(scores, min(share, 1.0), method="higher"), np.inf)))


def rank_labels(scores: NDArray[np.floating], labels: list[str], n: int = RANKED) -> list[tuple[str, float]]:
    """The ``n`` best ``(label, similarity)`` of one query's (L,) label scores, best first (ties by name)."""
    order = sorted(range(len(labels)), key=lambda i: (-float(scores[i]), labels[i]))
    return [(labels[i], float(scores[i])) for i in order[:n]]
