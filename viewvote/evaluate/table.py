"""The paper's comparison table (Tables 3-9): one row per network.

Columns:

* network,
* overall success rate (%) -- the maximal accuracy over thresholds,
* classification success of generated views (%) -- TPR at that threshold,
* acceptance threshold at maximum success,
* the most common labeling (a string supplied by the caller),
* optionally the bootstrap confidence intervals of the two rates
  (see :mod:`viewvote.evaluate.bootstrap`).

:func:`comparison_table` ranks rows; :func:`to_markdown`, :func:`to_csv` and
:func:`to_json` write rows in the order given.

Units: a :class:`Row` holds fractions in ``[0, 1]``, like every other result of
:mod:`viewvote.evaluate`; the written tables (Markdown, CSV, JSON and
:meth:`Row.to_dict`) show percent, in fields named ``..._pct``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from numpy.typing import ArrayLike

from ..errors import SettingsError
from .bootstrap import BootstrapInterval
from .sweep import BestThreshold, best_threshold, sweep_exact

__all__ = [
    "CSV_CI_FIELDS",
    "CSV_FIELDS",
    "Row",
    "comparison_table",
    "row_from_best",
    "row_from_scores",
    "to_csv",
    "to_json",
    "to_markdown",
]

MARKDOWN_HEADERS: tuple[str, ...] = (
    "Network",
    "Overall success rate (%)",
    "Classification success of generated views (%)",
    "Acceptance threshold at max. success",
    "Most common labeling",
)

CSV_FIELDS: tuple[str, ...] = (
    "network",
    "overall_success_pct",
    "view_success_pct",
    "threshold",
    "labeling",
)

CSV_CI_FIELDS: tuple[str, ...] = (
    "overall_success_ci_low_pct",
    "overall_success_ci_high_pct",
    "view_success_ci_low_pct",
    "view_success_ci_high_pct",
    "confidence",
)


@dataclass(frozen=True)
class Row:
    """One network's row of the comparison table.

    Attributes
    ----------
    network : str
    overall_success : float
        Maximal accuracy, a fraction in ``[0, 1]``.
    view_success : float
        TPR at the best threshold, a fraction in ``[0, 1]``.
    threshold : float
        Acceptance threshold at maximal success.
    labeling : str
        The most common label the network gave the views.
    overall_success_ci, view_success_ci : tuple of float or None
        ``(low, high)``, fractions.
    confidence : float or None
        Confidence level of the intervals, e.g. ``0.95``.
    """

    network: str
    overall_success: float
    view_success: float
    threshold: float
    labeling: str
    overall_success_ci: tuple[float, float] | None = None
    view_success_ci: tuple[float, float] | None = None
    confidence: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.network, str) or not self.network:
            raise SettingsError("network must be a non-empty string")
        if not isinstance(self.labeling, str):
            raise SettingsError("labeling must be a string")
        for name in ("overall_success", "view_success"):
            value = float(getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise SettingsError(f"{name} must be a fraction in [0, 1], got {value!r}")
            object.__setattr__(self, name, value)
        threshold = float(self.threshold)
        if not math.isfinite(threshold):
            raise SettingsError("threshold must be finite")
        object.__setattr__(self, "threshold", threshold)
        for name in ("overall_success_ci", "view_success_ci"):
            ci = getattr(self, name)
            if ci is not None:
                low, high = (float(x) for x in ci)
                if not low <= high:
                    raise SettingsError(f"{name} must be (low, high) with low <= high, got {ci!r}")
                object.__setattr__(self, name, (low, high))
        if self.confidence is not None:
            conf = float(self.confidence)
            if not 0.0 < conf < 1.0:
                raise SettingsError(f"confidence must lie in (0, 1), got {self.confidence!r}")
            object.__setattr__(self, "confidence", conf)

    @property
    def has_ci(self) -> bool:
        """Whether the row carries any confidence interval."""
        return self.overall_success_ci is not None or self.view_success_ci is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain-python (JSON-serialisable) representation; success rates and intervals in percent."""

        def pair(ci: tuple[float, float] | None) -> list[float] | None:
            return None if ci is None else [_pct(ci[0]), _pct(ci[1])]

        return {
            "network": self.network,
            "overall_success_pct": _pct(self.overall_success),
            "view_success_pct": _pct(self.view_success),
            "threshold": float(self.threshold),
            "labeling": self.labeling,
            "overall_success_ci_pct": pair(self.overall_success_ci),
            "view_success_ci_pct": pair(self.view_success_ci),
            "confidence": None if self.confidence is None else float(self.confidence),
        }


def _pct(fraction: float) -> float:
    """``fraction`` in percent (the written tables' unit)."""
    return 100.0 * float(fraction)


def row_from_best(network: str, best: BestThreshold, labeling: str, interval: BootstrapInterval | None = None) -> Row:
    """Build a row from a chosen operating point.

    Parameters
    ----------
    network : str
    best : BestThreshold
        From :func:`viewvote.evaluate.sweep.best_threshold`.
    labeling : str
        The most common labeling of the views.
    interval : BootstrapInterval or None
        From :func:`viewvote.evaluate.bootstrap.bootstrap_interval`.

    Returns
    -------
    Row
    """
    if interval is None:
        return Row(network, best.accuracy, best.tpr, best.threshold, labeling)
    success, tpr = interval.success_rate, interval.tpr_at_best
    return Row(
        network,
        best.accuracy,
        best.tpr,
        best.threshold,
        labeling,
        overall_success_ci=(success.low, success.high),
        view_success_ci=(tpr.low, tpr.high),
        confidence=interval.confidence,
    )


def row_from_scores(
    network: str, scores_pos: ArrayLike, scores_neg: ArrayLike, labeling: str, interval: BootstrapInterval | None = None
) -> Row:
    """Build a row from raw scores (exact sweep, then :func:`best_threshold`).

    ``scores_pos`` (N,) and ``scores_neg`` (M,) are the target scores of the views and of the
    negatives; the other parameters are those of :func:`row_from_best`.
    """
    return row_from_best(network, best_threshold(sweep_exact(scores_pos, scores_neg)), labeling, interval)


def comparison_table(rows: Iterable[Row]) -> list[Row]:
    """Rank rows by overall success rate, descending.

    Ties are broken by view success (descending), then network name
    (ascending), so the order is deterministic.

    Parameters
    ----------
    rows : iterable of Row

    Returns
    -------
    list of Row
    """
    return sorted(rows, key=lambda r: (-r.overall_success, -r.view_success, r.network))


# ---------------------------------------------------------------------------
# writers
# ---------------------------------------------------------------------------


def _common_confidence(rows: Sequence[Row]) -> float | None:
    levels = {r.confidence for r in rows if r.has_ci and r.confidence is not None}
    if len(levels) > 1:
        raise SettingsError(f"rows carry intervals at different confidence levels: {sorted(levels)}")
    return levels.pop() if levels else None


def _md_cell(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def _fmt_pct(fraction: float, decimals: int) -> str:
    return f"{_pct(fraction):.{decimals}f}"


def _fmt_ci(ci: tuple[float, float] | None, decimals: int) -> str:
    if ci is None:
        return "\N{EN DASH}"
    return f"[{_fmt_pct(ci[0], decimals)}, {_fmt_pct(ci[1], decimals)}]"


def _fmt_threshold(value: float, digits: int) -> str:
    return f"{value:.{digits}g}"


def to_markdown(rows: Sequence[Row], decimals: int = 1, threshold_digits: int = 4) -> str:
    """A GitHub-flavoured markdown table, one line per row (order kept).

    CI columns are added when any row carries an interval.

    Parameters
    ----------
    rows : sequence of Row
    decimals : int
        Decimals of the percentages.
    threshold_digits : int
        Significant digits of the threshold (best thresholds can be tiny).

    Returns
    -------
    str
        Header line, separator line, then one line per row; ends in a newline.
    """
    rows = list(rows)
    with_ci = any(r.has_ci for r in rows)
    headers = list(MARKDOWN_HEADERS)
    if with_ci:
        conf = _common_confidence(rows)
        label = f"{_pct(conf):g}% CI" if conf is not None else "CI"
        headers += [f"Overall success {label} (%)", f"View success {label} (%)"]
    lines = ["| " + " | ".join(headers) + " |"]
    lines.append("|" + "|".join(["---"] + ["---:"] * 3 + ["---"] + ["---:"] * (len(headers) - 5)) + "|")
    for r in rows:
        cells = [
            _md_cell(r.network),
            _fmt_pct(r.overall_success, decimals),
            _fmt_pct(r.view_success, decimals),
            _fmt_threshold(r.threshold, threshold_digits),
            _md_cell(r.labeling),
        ]
        if with_ci:
            cells += [_fmt_ci(r.overall_success_ci, decimals), _fmt_ci(r.view_success_ci, decimals)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _num(value: float | None) -> str:
    return "" if value is None else repr(float(value))


def to_csv(rows: Sequence[Row], include_ci: bool | None = None) -> str:
    """CSV text (``csv`` module) with a header line; numbers at full precision.

    Parameters
    ----------
    rows : sequence of Row
    include_ci : bool or None
        Add the CI columns :data:`CSV_CI_FIELDS`; ``None`` -> when any row
        carries an interval.  Missing values are empty fields.

    Returns
    -------
    str
    """
    rows = list(rows)
    with_ci = any(r.has_ci for r in rows) if include_ci is None else bool(include_ci)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_FIELDS + (CSV_CI_FIELDS if with_ci else ()))
    for r in rows:
        record = [r.network, _num(_pct(r.overall_success)), _num(_pct(r.view_success)), _num(r.threshold), r.labeling]
        if with_ci:
            cis = [x for ci in (r.overall_success_ci, r.view_success_ci) for x in (ci or (None, None))]
            record += [_num(None if x is None else _pct(x)) for x in cis] + [_num(r.confidence)]
        writer.writerow(record)
    return buf.getvalue()


def to_json(rows: Sequence[Row], indent: int | None = 2) -> str:
    """JSON text: a list of :meth:`Row.to_dict` objects (order kept).

    Parameters
    ----------
    rows : sequence of Row
    indent : int or None

    Returns
    -------
    str
    """
    return json.dumps([r.to_dict() for r in rows], indent=indent, ensure_ascii=False)
