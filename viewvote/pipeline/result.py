"""What a classification of one model reports: :class:`ClassificationResult` (``result.json``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .._files import write_json_atomic
from ..aggregate.votes import AGGREGATIONS, TargetSummary, Vote, aggregate_all
from ..classify.scores import Predictions
from ..settings import DEFAULT_AGGREGATION, AggregationName
from ..store import RunRecord

UNKNOWN = "unknown"
"""The label of a query that a reference library holds nothing like."""


@dataclass
class ClassificationResult:
    """Everything ``viewvote classify`` reports (``result.json``) plus the predictions.

    Attributes
    ----------
    predictions : Predictions
        (N, C) probabilities of the N views.
    network, weights_id : str
        The classifier.
    model, views, render : dict
        The model's summary (files, hash, up axis, sizes), the view sphere and the render settings.
    aggregations : dict
        Every aggregation's answer by name (:data:`viewvote.aggregate.AGGREGATIONS`): a :class:`Vote`.
    votes : dict
        Top-1 votes per class, most first.
    top_k : list of dict
        Classes ranked by mean probability.
    target : TargetSummary or None
        How the views score on the expected class(es).
    timings : dict
        Seconds per step (``network_s``, ``load_s``, ``render_classify_s``, ``total_s``).
    run : RunRecord or None
        The result store's views run holding the predictions (None without a store).
    references : dict or None
        The match of a reference library (:meth:`viewvote.references.match.Match.to_dict` and the
        library's summary), when one was given: then :attr:`label` is its answer.
    """

    predictions: Predictions
    network: str
    weights_id: str
    model: dict[str, object]
    views: dict[str, object]
    render: dict[str, object]
    aggregations: dict[str, Vote]
    votes: dict[str, int]
    top_k: list[dict[str, object]]
    target: TargetSummary | None = None
    timings: dict[str, float] = field(default_factory=dict)
    run: RunRecord | None = None
    references: dict[str, object] | None = None

    @classmethod
    def from_predictions(
        cls,
        predictions: Predictions,
        target: str | Sequence[str] | None = None,
        *,
        model: dict[str, object] | None = None,
        views: dict[str, object] | None = None,
        render: dict[str, object] | None = None,
        timings: dict[str, float] | None = None,
        run: RunRecord | None = None,
    ) -> ClassificationResult:
        """Aggregate ``predictions`` (:func:`viewvote.aggregate.aggregate_all`) into a result.

        Parameters
        ----------
        predictions : Predictions
            (N, C) probabilities of N >= 1 views.
        target : str or list of str, optional
            Expected class name(s).
        model, views, render, timings, run : optional
            As the attributes (empty when not given).
        """
        return cls(
            predictions=predictions,
            network=predictions.network,
            weights_id=predictions.weights_id,
            model=model or {},
            views=views or {},
            render=render or {},
            timings=timings or {},
            run=run,
            **aggregate_all(predictions, target),
        )

    @property
    def n_views(self) -> int:
        return len(self.predictions)

    @property
    def label(self) -> str:
        """The answer: a reference library's (``'unknown'`` below its threshold) when one was given,
        else the label of the default aggregation (:data:`~viewvote.settings.DEFAULT_AGGREGATION`)."""
        if self.references is not None:
            return UNKNOWN if self.references.get("unknown") else str(self.references["label"])
        return self.vote_label

    @property
    def vote_label(self) -> str:
        """The network's answer: the label of the default aggregation, with or without a library."""
        return self.aggregations[DEFAULT_AGGREGATION].label

    @property
    def majority(self) -> Vote:
        """The paper's answer: the most common per-view label."""
        return self.aggregations[AggregationName.MAJORITY]

    @property
    def soft(self) -> Vote:
        """The class of highest mean probability."""
        return self.aggregations[AggregationName.SOFT]

    @property
    def log(self) -> Vote:
        """The class of highest mean log-probability."""
        return self.aggregations[AggregationName.LOG]

    def summary(self) -> str:
        """The few lines ``viewvote classify`` prints: the labels, the vote histogram's top 5, the target."""
        n, votes = self.n_views, self.votes
        default = AGGREGATIONS[DEFAULT_AGGREGATION]
        shown = (DEFAULT_AGGREGATION, AggregationName.MAJORITY)
        others = "   ".join(f"{name}: {vote.label}" for name, vote in self.aggregations.items() if name not in shown)
        lines = [f"label: {self.label}  ({default.name}: {default.title})"]
        if self.references is not None:
            r: dict[str, Any] = self.references
            following = ", ".join(f"{x['label']} {x['similarity']:.3f}" for x in r["next"][:3])
            unknown = f", below the threshold {r['threshold']:.3f}: unknown" if r["unknown"] else ""
            lines = [
                f"label: {self.label}  (reference library {r['library']}: {r['label']}, "
                f"similarity {r['similarity']:.3f}{unknown}; next: {following})",
                f"network's vote: {self.vote_label}  ({default.name}: {default.title})",
            ]
        lines += [
            f"most common labeling (the paper): {self.majority.label} ({votes.get(self.majority.label, 0)}/{n} views)",
            f"other aggregations: {others}",
            "top-5 of the vote histogram:",
        ]
        lines += [f"  {count:5d}  {100 * count / n:5.1f}%  {label}" for label, count in list(votes.items())[:5]]
        if self.target is not None:
            rings = "  ".join(f"{polar}:{100 * share:.0f}%" for polar, share in self.target.top1_share_by_polar.items())
            lines += [self.target.text(), f"  top-1 share by polar angle: {rings}"]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, object]:
        """The content of ``result.json`` (plain JSON types)."""
        return {
            "network": self.network,
            "weights": self.weights_id,
            "n_views": self.n_views,
            "label": self.label,
            "vote_label": self.vote_label,
            "aggregation": DEFAULT_AGGREGATION,
            "labels": {name: vote.label for name, vote in self.aggregations.items()},
            "aggregations": {name: asdict(vote) for name, vote in self.aggregations.items()},
            "votes": self.votes,
            "top_k": self.top_k,
            "target": asdict(self.target) if self.target else None,
            "model": self.model,
            "views": self.views,
            "render": self.render,
            "timings": self.timings,
            **({"references": self.references} if self.references is not None else {}),
        }

    def save(self, out_dir: str | os.PathLike[str]) -> None:
        """Write ``result.json`` and ``predictions.npz`` into ``out_dir``, atomically."""
        out = Path(out_dir)
        self.predictions.save(out / "predictions.npz")
        write_json_atomic(out / "result.json", self.to_dict())
