"""Evaluation of view-voting results: threshold sweeps, metrics, bootstrap intervals, tables.

:func:`evaluate_model` runs the paper's evaluation of networks on one object through the result
store (:mod:`viewvote.evaluate.evaluation`); negative images come from
:mod:`viewvote.model.photos`. The arithmetic of paper section 5 is in
:mod:`viewvote.evaluate.counts` (confusion counts and the rates of Eqs. 3-7),
:mod:`viewvote.evaluate.sweep` (threshold sweeps, the best threshold) and
:mod:`viewvote.evaluate.metrics` (ROC and PR AUC, the summary of one object);
:mod:`viewvote.evaluate.bootstrap` gives azimuth-block bootstrap intervals and
:mod:`viewvote.evaluate.table` the paper's Tables 3-9. Every rate is a fraction in ``[0, 1]``;
percent appear only in written tables. Figures and HTML reports of an evaluation are in
:mod:`viewvote.report`, which builds on this package (never the other way round).
"""

from __future__ import annotations

from ..model.photos import NegativeImages, bundled_photo_negatives, load_negative_images, read_rgb, write_negative_folder
from .bootstrap import (
    BootstrapInterval,
    Interval,
    block_resample_indices,
    bootstrap_interval,
    bootstrap_replicates,
    default_block_size,
    draw_block_columns,
    draw_resamples,
    gather_column_views,
)
from .counts import Counts, balanced_accuracy, confusion_at
from .evaluation import (
    Evaluation,
    ImageSet,
    NegativeModel,
    NetworkEvaluation,
    evaluate_model,
    evaluate_network,
    evaluation_from_store,
)
from .metrics import ScoreSummary, pr_auc, roc_auc, summarize
from .sweep import (
    BestThreshold,
    ThresholdSweep,
    best_threshold,
    exact_thresholds,
    grid_thresholds,
    sweep_at,
    sweep_exact,
    sweep_grid,
    youden_index,
    youden_threshold,
)
from .table import Row, comparison_table, row_from_best, row_from_scores, to_csv, to_json, to_markdown

__all__ = [
    "BestThreshold",
    "BootstrapInterval",
    "Counts",
    "Evaluation",
    "ImageSet",
    "Interval",
    "NegativeImages",
    "NegativeModel",
    "NetworkEvaluation",
    "Row",
    "ScoreSummary",
    "ThresholdSweep",
    "balanced_accuracy",
    "best_threshold",
    "block_resample_indices",
    "bootstrap_interval",
    "bootstrap_replicates",
    "bundled_photo_negatives",
    "comparison_table",
    "confusion_at",
    "default_block_size",
    "draw_block_columns",
    "draw_resamples",
    "evaluate_model",
    "evaluate_network",
    "evaluation_from_store",
    "exact_thresholds",
    "gather_column_views",
    "grid_thresholds",
    "load_negative_images",
    "pr_auc",
    "read_rgb",
    "roc_auc",
    "row_from_best",
    "row_from_scores",
    "summarize",
    "sweep_at",
    "sweep_exact",
    "sweep_grid",
    "to_csv",
    "to_json",
    "to_markdown",
    "write_negative_folder",
    "youden_index",
    "youden_threshold",
]
