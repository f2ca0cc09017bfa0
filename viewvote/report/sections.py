"""What the reports show: an evaluation's figures and sections, a classification's sections.

The CLI (``viewvote evaluate --out``, ``viewvote report``) and the app build their reports from
these functions, so both show the same thing:

* :func:`figures_of` -- the figures of one network's evaluation (paper Figs. 10-11, view-sphere
  heatmaps, worst views, fooling negatives); :func:`write_figures` writes them into a folder and
  :func:`write_evaluation` writes a whole evaluation (tables, ``evaluation.json``, figures).
* :func:`report_sections` -- the HTML report sections of an evaluation (see
  :mod:`viewvote.report.html`).
* :func:`classification_sections` -- the sections of a classification without negatives: labels,
  vote counts and the labelled views of each network.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..evaluate.evaluation import Evaluation, ImageSet, NetworkEvaluation, negative_images_of
from ..model.photos import encode_png, write_png
from ..networks import display_name
from ..pipeline.result import ClassificationResult
from ..render.images import contact_sheet
from ..settings import AggregationName
from .figures import AccuracyCurveDisplay, RatesCurveDisplay, ViewSphereHeatmap, fooling_negatives_sheet, worst_views_sheet
from .html import ReportSection

__all__ = ["Figure", "classification_sections", "figures_of", "report_sections", "write_evaluation", "write_figures"]

Figure = tuple[str, str, Any]
"""(file stem, caption, a display object with ``save``/``figure_`` or an (H, W, 3) uint8 sheet)."""


def _sphere_maps(e: NetworkEvaluation, name: str) -> list[Figure]:
    """Target score and acceptance per view on the azimuth x polar grid (grid layouts only)."""
    p = e.views.predictions
    if len(np.unique(p.azimuth)) * len(np.unique(p.polar)) != len(p):
        return []
    accepted = (e.view_scores >= e.best.threshold).astype(float)
    return [
        (
            "sphere_score",
            "Target score of every view (rows: polar angle, columns: azimuth)",
            ViewSphereHeatmap.from_scores(p, e.view_scores, title=f"{name}: target score per view"),
        ),
        (
            "sphere_correct",
            f"Views accepted at the best threshold {e.best.threshold:.3g}",
            ViewSphereHeatmap.from_scores(p, accepted, title=f"{name}: accepted at {e.best.threshold:.3g}", cmap="RdYlGn"),
        ),
    ]


def _fooling_negatives(e: NetworkEvaluation) -> tuple[list[NDArray[np.uint8]], list[float], list[str]]:
    """The pictures of the negatives that have any, with their target scores and names."""
    images: list[NDArray[np.uint8]] = []
    scores: list[float] = []
    names: list[str] = []
    offset = 0
    for source in e.negatives:
        n = len(source.predictions)
        pictures = negative_images_of(source)
        if pictures is not None:
            images += pictures
            scores += [float(s) for s in e.negative_scores[offset : offset + n]]
            stem = Path(source.name).stem
            names += [Path(x).name for x in source.paths] if source.paths else [f"{stem} #{i}" for i in range(n)]
        offset += n
    return images, scores, names


def figures_of(e: NetworkEvaluation) -> list[Figure]:
    """The paper's Fig. 10 and 11, view-sphere heatmaps, worst views and fooling negatives."""
    name = f"{e.display_name}: {e.target}"
    figures: list[Figure] = [
        (
            "accuracy",
            "Accuracy against the acceptance threshold (paper Fig. 10)",
            AccuracyCurveDisplay.from_sweep(e.summary.sweep, e.best, name),
        ),
        (
            "rates",
            "TPR, FPR, TNR and FNR against the threshold (paper Fig. 11)",
            RatesCurveDisplay.from_sweep(e.summary.sweep, e.best, name),
        ),
        *_sphere_maps(e, name),
    ]
    if e.views.thumbnails is not None:
        figures.append(
            (
                "worst_views",
                "Views with the lowest target score (score, top-1 label)",
                worst_views_sheet(e.views.thumbnails, e.view_scores, e.views.predictions.top1_labels()),
            )
        )
    images, scores, names = _fooling_negatives(e)
    if images:
        figures.append(
            ("fooling_negatives", "Negatives with the highest target score", fooling_negatives_sheet(images, scores, names))
        )
    return figures


def write_figures(evaluation: NetworkEvaluation, folder: Path) -> list[Path]:
    """Write :func:`figures_of` into ``folder``: plots as PNG and SVG, sheets as PNG."""
    written: list[Path] = []
    for stem, _, figure in figures_of(evaluation):
        if isinstance(figure, np.ndarray):
            write_png(folder / f"{stem}.png", figure)
            written.append(folder / f"{stem}.png")
        else:
            written += figure.save(folder / stem)
    return written


def write_evaluation(evaluation: Evaluation, out_dir: str | os.PathLike[str], figures: bool = True) -> list[Path]:
    """Write an evaluation into ``out_dir``: what :meth:`Evaluation.save` writes, and the figures.

    Parameters
    ----------
    evaluation : Evaluation
    out_dir : path
        Gets ``table.md``, ``table.csv``, ``table.json``, ``evaluation.json`` and, with
        ``figures``, ``figures/<network>/`` (:func:`write_figures`). Every file is written atomically.
    figures : bool
        Also write the figures.

    Returns
    -------
    list of Path
        The written files.
    """
    out = Path(out_dir)
    written = evaluation.save(out)
    if figures:
        for e in evaluation.networks:
            written += write_figures(e, out / "figures" / e.network)
    return written


def _image(figure: Any) -> Any:
    """What :class:`~viewvote.report.html.ReportSection` embeds for a :data:`Figure`'s third item."""
    return encode_png(figure) if isinstance(figure, np.ndarray) else figure.figure_


def report_sections(evaluation: Evaluation) -> list[ReportSection]:
    """Sections of the HTML report of one evaluation: the table, then each network's figures."""
    e = evaluation
    text = (
        f"Model: {e.model}\nTarget: {e.target}\nMost successful network: {e.best_network}\n\n"
        f"Overall success = maximal accuracy over thresholds; view success = TPR at that threshold."
    )
    confidences = sorted({n.interval.confidence for n in e.networks if n.interval is not None})
    if confidences:
        percent = ", ".join(f"{100 * c:g}" for c in confidences)
        text += f" Intervals: {percent} % bootstrap, views resampled in azimuth blocks, negatives independently."
    if e.failed_negatives:
        text += f"\n\n{len(e.failed_negatives)} negative file(s) did not decode: " + ", ".join(p for p, _ in e.failed_negatives)
    sections = [ReportSection(f"Evaluation {e.id or ''}".strip(), text=text, rows=[r.to_dict() for r in e.table])]
    for n in e.networks:
        images = [(caption, _image(figure)) for _, caption, figure in figures_of(n)]
        summary = n.summary
        rows = [
            {
                "TP": summary.best.counts.tp,
                "FN": summary.best.counts.fn,
                "TN": summary.best.counts.tn,
                "FP": summary.best.counts.fp,
                "ROC AUC": summary.roc_auc,
                "PR AUC": summary.pr_auc,
                "balanced accuracy": summary.balanced_accuracy,
                "Youden threshold": summary.youden_threshold,
            }
        ]
        sections.append(
            ReportSection(
                f"{n.display_name} ({n.network})",
                text=(
                    f"{len(n.view_scores)} views, {len(n.negative_scores)} negatives; most common labeling: {n.labeling}; "
                    + "; ".join(f"{name}: {label}" for name, label in n.labels.items() if name != AggregationName.MAJORITY)
                ),
                rows=rows,
                images=images,
            )
        )
    return sections


def classification_sections(
    sets: Sequence[ImageSet], target: str | None, names: Callable[[str], str] = str
) -> list[ReportSection]:
    """Report sections of a classification: labels, vote counts and the labelled views.

    Parameters
    ----------
    sets : sequence of ImageSet
        One network's classified views each.
    target : str or None
        The expected class name(s), for the share of views that find it.
    names : callable
        Maps the stored model path to the name shown (the app hides its server paths).
    """
    sections = []
    for image_set in sets:
        p = image_set.predictions
        network = image_set.run.network or p.network
        result = ClassificationResult.from_predictions(p, target or None)
        text = f"Model: {names(image_set.name)}\n{result.summary()}"
        rows = [{"label": label, "views": count} for label, count in list(result.votes.items())[:15]]
        images: list[tuple[str, bytes]] = []
        thumbs = image_set.thumbnails
        if thumbs is not None and len(thumbs):
            sheet = contact_sheet(thumbs, labels=p.top1_labels())
            images.append(("Every view with its top-1 label", encode_png(sheet)))
        sections.append(ReportSection(f"{display_name(network)} ({network})", text=text, rows=rows, images=images))
    return sections
