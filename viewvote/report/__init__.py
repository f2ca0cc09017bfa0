"""Reports of viewvote results, shared by the CLI and the app.

* :mod:`viewvote.report.html` -- a self-contained HTML document of :class:`ReportSection`\\ s
  (inline CSS, embedded images, works offline).
* :mod:`viewvote.report.figures` -- the figures as display objects (accuracy and rate curves,
  view-sphere heatmaps) and contact sheets.
* :mod:`viewvote.report.sections` -- what an evaluation's or a classification's report shows, and
  the writing of an evaluation's files (:func:`write_evaluation`).

The layers run one way: :mod:`viewvote.evaluate` computes, this package shows.
"""

from __future__ import annotations

from .figures import (
    AccuracyCurveDisplay,
    Display,
    RatesCurveDisplay,
    ViewSphereHeatmap,
    fooling_negatives_sheet,
    worst_views_sheet,
)
from .html import ReportSection, build_html_report, image_data_uri, render_html, table_html
from .sections import classification_sections, figures_of, report_sections, write_evaluation, write_figures

__all__ = [
    "AccuracyCurveDisplay",
    "Display",
    "RatesCurveDisplay",
    "ReportSection",
    "ViewSphereHeatmap",
    "build_html_report",
    "classification_sections",
    "figures_of",
    "fooling_negatives_sheet",
    "image_data_uri",
    "render_html",
    "report_sections",
    "table_html",
    "worst_views_sheet",
    "write_evaluation",
    "write_figures",
]
