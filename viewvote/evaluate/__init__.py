"""Evaluation of view-voting results: threshold sweeps, metrics, bootstrap intervals, tables.

:func:`evaluate_model` runs the paper's evaluation of networks on one object through the result
store (:mod:`viewvote.evaluate.evaluation`); negative images come from
:mod:`viewvote.evaluate.negatives`, figures (Figs. 10-11, view-sphere heatmaps, contact sheets)
from :mod:`viewvote.report.figures`. See :mod:`viewvote.evaluate.metrics` (paper section 5, Eqs. 3-7),
:mod:`viewvote.evaluate.bootstrap` (azimuth-block bootstrap intervals) and
:mod:`viewvote.evaluate.table` (the paper's Tables 3-9).
"""

from __future__ import annotations

from .bootstrap import (
    block_resample_indices,
    bootstrap_interval,
    bootstrap_replicates,
    default_block_size,
    draw_block_columns,
    draw_resamples,
    gather_column_views,
)
from .evaluation import (Evaluation, ImageSet, NegativeModel, NetworkEvaluation, evaluate_model, evaluate_network,
                         evaluation_from_store)
from .metrics import (
    BestThreshold,
    Counts,
    ScoreSummary,
    ThresholdSweep,
    balanced_accuracy,
    best_threshold,
    confusion_at,
    exact_thresholds,
    grid_thresholds,
    pr_auc,
    roc_auc,
    summarize,
    sweep_at,
    sweep_exact,
    sweep_grid,
    youden_index,
    youden_threshold,
)
from .negatives import NegativeImages, bundled_photo_negatives, load_negative_images, read_rgb, write_negative_folder
from .table import Row, comparison_table, row_from_best, row_from_scores, to_csv, to_json, to_markdown

__all__ = [
    "Evaluation",
    "ImageSet",
    "NegativeImages",
    "NegativeModel",
    "NetworkEvaluation",
    "bundled_photo_negatives",
    "evaluate_model",
    "evaluate_network",
    "evaluation_from_store",
    "load_negative_images",
    "read_rgb",
    "write_negative_folder",
    "BestThreshold",
    "Counts",
    "Row",
    "ScoreSummary",
    "ThresholdSweep",
    "balanced_accuracy",
    "best_threshold",
    "block_resample_indices",
    "bootstrap_interval",
    "bootstrap_replicates",
    "comparison_table",
    "confusion_at",
    "default_block_size",
    "draw_block_columns",
    "draw_resamples",
    "exact_thresholds",
    "gather_column_views",
    "grid_thresholds",
    "pr_auc",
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
    "youden_index",
    "youden_threshold",
]
