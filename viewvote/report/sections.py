"""The figures of a network's evaluation: written to a folder, or embedded in an HTML report."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._files import write_atomic
from .figures import AccuracyCurveDisplay, RatesCurveDisplay, ViewSphereHeatmap, fooling_negatives_sheet, worst_views_sheet

if TYPE_CHECKING:
    from .html import ReportSection
    from ..evaluate.evaluation import Evaluation, NetworkEvaluation

Figure = tuple[str, str, Any]
"""(file stem, caption, a display object with ``save``/``figure_`` or an (H, W, 3) uint8 sheet)."""


def _sphere_maps(e: NetworkEvaluation, name: str) -> list[Figure]:
    """Target score and acceptance per view on the azimuth x polar grid (grid layouts only)."""
    p = e.views.predictions
    if len(np.unique(p.azimuth)) * len(np.unique(p.polar)) != len(p):
        return []
    accepted = (e.view_scores >= e.best.threshold).astype(float)
    return [
        ("sphere_score", "Target score of every view (rows: polar angle, columns: azimuth)",
         ViewSphereHeatmap.from_scores(p, e.view_scores, title=f"{name}: target score per view")),
        ("sphere_correct", f"Views accepted at the best threshold {e.best.threshold:.3g}",
         ViewSphereHeatmap.from_scores(p, accepted, title=f"{name}: accepted at {e.best.threshold:.3g}", cmap="RdYlGn")),
    ]


def _fooling_negatives(e: NetworkEvaluation) -> tuple[list[np.ndarray], list[float], list[str]]:
    from ..evaluate.evaluation import negative_images_of

    images: list[np.ndarray] = []
    scores: list[float] = []
    names: list[str] = []
    offset = 0
    for source in e.negatives:
        n = len(source.predictions)
        pictures = negative_images_of(source)
        if pictures is not None:
            images += pictures
            scores += [float(s) for s in e.negative_scores[offset:offset + n]]
            names += [Path(x).name for x in source.paths] if source.paths else [f"{Path(source.name).stem} #{i}" for i in range(n)]
        offset += n
    return images, scores, names


def figures_of(e: NetworkEvaluation) -> list[Figure]:
    """The paper's Fig. 10 and 11, view-sphere heatmaps, worst views and fooling negatives."""
    name = f"{e.display_name}: {e.target}"
    figures: list[Figure] = [
        ("accuracy", "Accuracy against the acceptance threshold (paper Fig. 10)",
         AccuracyCurveDisplay.from_sweep(e.summary.sweep, e.best, name)),
        ("rates", "TPR, FPR, TNR and FNR against the threshold (paper Fig. 11)",
         RatesCurveDisplay.from_sweep(e.summary.sweep, e.best, name)),
        *_sphere_maps(e, name),
    ]
    if e.views.thumbnails is not None:
        figures.append(("worst_views", "Views with the lowest target score (score, top-1 label)",
                        worst_views_sheet(e.views.thumbnails, e.view_scores, e.views.predictions.top1_labels())))
    images, scores, names = _fooling_negatives(e)
    if images:
        figures.append(("fooling_negatives", "Negatives with the highest target score",
                        fooling_negatives_sheet(images, scores, names)))
    return figures


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def write_figures(evaluation: NetworkEvaluation, folder: Path) -> list[Path]:
    """Write :func:`figures_of` into ``folder``: plots as PNG and SVG, sheets as PNG."""
    written: list[Path] = []
    for stem, _, figure in figures_of(evaluation):
        if isinstance(figure, np.ndarray):
            data = _png_bytes(figure)
            write_atomic(folder / f"{stem}.png", lambda f, d=data: f.write(d))
            written.append(folder / f"{stem}.png")
        else:
            written += figure.save(folder / stem)
    return written


def report_sections(evaluation: Evaluation) -> list[ReportSection]:
    """Sections of the HTML report of one evaluation: the table, then each network's figures."""
    from .html import ReportSection

    e = evaluation
    text = (f"Model: {e.model}\nTarget: {e.target}\nMost successful network: {e.best_network}\n\n"
            f"Overall success = maximal accuracy over thresholds; view success = TPR at that threshold. "
            f"Intervals: 95 % bootstrap, views resampled in azimuth blocks, negatives independently.")
    if e.failed_negatives:
        text += f"\n\n{len(e.failed_negatives)} negative file(s) did not decode: " + ", ".join(p for p, _ in e.failed_negatives)
    sections = [ReportSection(f"Evaluation {e.id or ''}".strip(), text=text, rows=[r.to_dict() for r in e.table])]
    for n in e.networks:
        images = [(caption, _png_bytes(figure) if isinstance(figure, np.ndarray) else figure.figure_)
                  for _, caption, figure in figures_of(n)]
        summary = n.summary
        rows = [{"TP": summary.best.counts.tp, "FN": summary.best.counts.fn, "TN": summary.best.counts.tn,
                 "FP": summary.best.counts.fp, "ROC AUC": summary.roc_auc, "PR AUC": summary.pr_auc,
                 "balanced accuracy": summary.balanced_accuracy, "Youden threshold": summary.youden_threshold}]
        sections.append(ReportSection(f"{n.display_name} ({n.network})",
                                      text=f"{len(n.view_scores)} views, {len(n.negative_scores)} negatives; "
                                           f"most common labeling: {n.labeling}", rows=rows, images=images))
    return sections

