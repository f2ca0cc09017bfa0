"""The aggregate stage: per-view predictions -> one answer for the object.

- :mod:`.votes`: the votes (majority, soft, log, weighted, hierarchy), one registry of their
  names (:data:`~viewvote.aggregate.votes.AGGREGATIONS`), top-k and target summaries.
- :mod:`.view_order`: the order a moving camera visits the views in (every prefix spread over the sphere).
- :mod:`.stopping`: deciding from a growing sequence of views (early stopping for a moving
  camera): :class:`~viewvote.aggregate.stopping.StoppingRule`,
  :class:`~viewvote.aggregate.stopping.AnytimeClassifier`, the view order.
"""

from __future__ import annotations

from .stopping import AnytimeClassifier, Stopping, StoppingRule, simulate_stopping
from .view_order import VIEW_ORDERS, view_order
from .votes import (
    AGGREGATIONS,
    HIERARCHY_THRESHOLD,
    VOTES,
    Aggregation,
    AllAggregations,
    TargetSummary,
    Vote,
    aggregate_all,
    confidence,
    hierarchy_vote,
    log_vote,
    majority_vote,
    most_confident,
    soft_vote,
    solid_angle_weights,
    summarize_target,
    top_k,
    vote_counts,
    weighted_majority_vote,
    weighted_soft_vote,
)

__all__ = [
    "AGGREGATIONS",
    "HIERARCHY_THRESHOLD",
    "VIEW_ORDERS",
    "VOTES",
    "Aggregation",
    "AllAggregations",
    "AnytimeClassifier",
    "Stopping",
    "StoppingRule",
    "TargetSummary",
    "Vote",
    "aggregate_all",
    "confidence",
    "hierarchy_vote",
    "log_vote",
    "majority_vote",
    "most_confident",
    "simulate_stopping",
    "soft_vote",
    "solid_angle_weights",
    "summarize_target",
    "top_k",
    "view_order",
    "vote_counts",
    "weighted_majority_vote",
    "weighted_soft_vote",
]
