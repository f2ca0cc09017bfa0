"""The report of a study (``study.json``): tables, figures and one self-contained HTML file.

* :class:`StudyAccuracyDisplay` -- accuracy of each network x aggregation over the study's
  objects, with Wilson interval error bars.
* :class:`RingSuccessDisplay` -- view success per polar ring, one line per network.
* :func:`study_sections` -- the HTML report's sections (:mod:`viewvote.report.html`).
* :func:`write_study_report` -- writes the tables, the figures and ``report.html``.

Everything is computed from the study dict as ``run_study`` writes it; its ``summary``,
``rings``, ``confusions`` and ``failures`` lists are used when present and computed from its
``tasks`` (:mod:`viewvote.study.summary`) when not.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._files import write_bytes_atomic
from ..report import Display
from ..report.html import ImageSource, ReportSection, build_html_report
from ..settings import DEFAULT_AGGREGATION
from .summary import (
    OBJECT_COLUMNS,
    SUMMARY_COLUMNS,
    aggregations_of,
    category_summary,
    confusions,
    failures,
    object_rows,
    ring_success,
    summarize_tasks,
    summary_table,
    to_csv,
    to_markdown,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.container import BarContainer, ErrorbarContainer
    from matplotlib.lines import Line2D

__all__ = [
    "RingSuccessDisplay",
    "StudyAccuracyDisplay",
    "study_figures",
    "study_parts",
    "study_sections",
    "write_study_report",
]

CONFUSION_COLUMNS = ("object", "category", "network", "views", "render", "aggregation", "label", "accepted")
CATEGORY_COLUMNS = ("network", "views", "render", "category", "aggregation", "members", "n", "correct", "accuracy")
_YES, _NO = "\N{CHECK MARK}", "\N{BALLOT X}"
_NO_DATA = "no successful tasks"
Row = dict[str, Any]


def _percent_axis(ax: Axes) -> None:
    from matplotlib.ticker import PercentFormatter

    ax.set_ylim(0.0, 1.05)
    ax.yaxis.set_major_formatter(PercentFormatter(xmax=1.0))
    ax.grid(True, axis="y", alpha=0.3)


# ---------------------------------------------------------------------------------------------
# What the report shows, from a study dict


def _tasks(study: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    return list(study.get("tasks") or [])


def _aggregations(study: Mapping[str, Any]) -> list[str]:
    given = (study.get("study") or {}).get("aggregations")
    return list(given) if given else aggregations_of(_tasks(study))


def study_parts(study: Mapping[str, Any]) -> dict[str, list[Row]]:
    """The study's ``summary``, ``categories``, ``rings``, ``confusions``, ``failures`` and ``objects`` rows.

    The first five are taken from ``study`` where it holds them and computed from its tasks
    otherwise; ``objects`` is always :func:`~viewvote.study.summary.object_rows`.
    """
    tasks, aggregations = _tasks(study), _aggregations(study)
    computed = {
        "summary": lambda: summarize_tasks(tasks, aggregations),
        "categories": lambda: category_summary(tasks, aggregations),
        "rings": lambda: ring_success(tasks),
        "confusions": lambda: confusions(tasks, aggregations),
        "failures": lambda: failures(tasks),
    }
    parts = {key: list(study[key]) if study.get(key) is not None else make() for key, make in computed.items()}
    parts["objects"] = object_rows(tasks, aggregations)
    return parts


def _settings_of(rows: Sequence[Mapping[str, Any]]) -> list[tuple[int, int]]:
    """The distinct (views, render) of ``rows``, in order of first appearance."""
    return list(dict.fromkeys((int(r["views"]), int(r["render"])) for r in rows))


# ---------------------------------------------------------------------------------------------
# Figures


class StudyAccuracyDisplay(Display):
    """Accuracy of each network x aggregation over the study's objects, Wilson intervals as error bars.

    Parameters
    ----------
    networks : sequence of N str
    aggregations : sequence of A str
    accuracy : (N, A) float64
        Fractions; NaN where a network has no successful task (no bar drawn).
    low, high : (N, A) float64
        The interval bounds, fractions.
    n : (N,) int
        Successful tasks (objects) of each network, shown under its name.
    title : str

    Attributes
    ----------
    bars_ : dict of str to BarContainer
        Per aggregation, one bar per network that has data (in network order).
    errorbars_ : dict of str to ErrorbarContainer
        Per aggregation (with any data): the error bars at the same x as ``bars_``; each line
        segment runs from ``(x, low)`` to ``(x, high)``.
    figure_, ax_ : Figure, Axes
    """

    def __init__(
        self,
        networks: Sequence[str],
        aggregations: Sequence[str],
        accuracy: NDArray[np.float64],
        low: NDArray[np.float64],
        high: NDArray[np.float64],
        n: NDArray[np.int64],
        title: str = "",
    ) -> None:
        self.networks, self.aggregations = list(networks), list(aggregations)
        self.accuracy, self.low, self.high, self.n, self.title = accuracy, low, high, n, title

    @classmethod
    def from_summary(
        cls, summary: Sequence[Mapping[str, Any]], views: int = 0, render: int = 0, title: str = "", *, ax: Axes | None = None
    ) -> StudyAccuracyDisplay:
        """Plot the ``summary`` rows (``study.json``'s ``summary``) of one views x render setting."""
        rows = [r for r in summary if int(r["views"]) == views and int(r["render"]) == render]
        networks = list(dict.fromkeys(str(r["network"]) for r in rows))
        aggregations = list(dict.fromkeys(str(r["aggregation"]) for r in rows))
        shape = (len(networks), len(aggregations))
        accuracy, low, high = np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
        n = np.zeros(len(networks), np.int64)
        for r in rows:
            i, j = networks.index(str(r["network"])), aggregations.index(str(r["aggregation"]))
            n[i] = max(n[i], int(r["n"]))
            if r.get("accuracy") is not None and r.get("interval"):
                accuracy[i, j] = float(r["accuracy"])
                low[i, j], high[i, j] = float(r["interval"]["low"]), float(r["interval"]["high"])
        return cls(networks, aggregations, accuracy, low, high, n, title).plot(ax)

    @classmethod
    def from_study(
        cls, study: Mapping[str, Any], views: int = 0, render: int = 0, *, ax: Axes | None = None
    ) -> StudyAccuracyDisplay:
        """Plot the accuracy of the study's views setting ``views`` and render setting ``render`` (indices)."""
        name = (study.get("study") or {}).get("name") or "study"
        title = f"{name}: accuracy per network (views #{views}, render #{render})"
        return cls.from_summary(study_parts(study)["summary"], views, render, title, ax=ax)

    def plot(self, ax: Axes | None = None) -> StudyAccuracyDisplay:
        """Draw into ``ax`` (default: a new figure); returns self."""
        n_net, n_agg = len(self.networks), len(self.aggregations)
        ax = self._axes(ax, figsize=(max(7.5, 0.6 * n_net * max(n_agg, 1) + 3.5), 4.0))
        width = 0.8 / max(n_agg, 1)
        x = np.arange(n_net, dtype=np.float64)
        self.bars_: dict[str, BarContainer] = {}
        self.errorbars_: dict[str, ErrorbarContainer] = {}
        for j, aggregation in enumerate(self.aggregations):
            acc = self.accuracy[:, j]
            ok = np.isfinite(acc)
            if not ok.any():
                continue
            positions = x[ok] - 0.4 + width * (j + 0.5)
            self.bars_[aggregation] = ax.bar(positions, acc[ok], width * 0.92, color=f"C{j}", label=aggregation)
            below = np.maximum(acc[ok] - self.low[ok, j], 0.0)
            above = np.maximum(self.high[ok, j] - acc[ok], 0.0)
            self.errorbars_[aggregation] = ax.errorbar(
                positions, acc[ok], yerr=np.vstack([below, above]), fmt="none", ecolor="0.15", elinewidth=1.2, capsize=3
            )
        ax.set_xticks(x, [f"{name}\nn = {k}" for name, k in zip(self.networks, self.n, strict=True)])
        _percent_axis(ax)
        ax.set_ylabel("accuracy (objects labelled right)")
        if self.bars_:
            ax.legend(title="aggregation", loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        else:
            ax.text(0.5, 0.5, _NO_DATA, transform=ax.transAxes, ha="center", va="center", color="0.4")
        if self.title:
            ax.set_title(self.title, fontsize="medium")
        return self


def _columns_of(points: list[tuple[float, float]]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(polar angles, values), each (R,) float64, of ``points`` sorted by polar angle."""
    ordered = sorted(points)
    return np.array([p for p, _ in ordered], np.float64), np.array([v for _, v in ordered], np.float64)


class RingSuccessDisplay(Display):
    """View success (share of views whose top-1 class is accepted) per polar ring, one line per network.

    Parameters
    ----------
    curves : dict of str to ((R,) float64, (R,) float64)
        Per line label, the polar angles (degrees, ascending) and the view success (fractions).
    title : str

    Attributes
    ----------
    lines_ : dict of str to Line2D
        One line per curve, keyed as ``curves``.
    figure_, ax_ : Figure, Axes
    """

    def __init__(self, curves: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64]]], title: str = "") -> None:
        self.curves, self.title = dict(curves), title

    @classmethod
    def from_rings(
        cls,
        rings: Sequence[Mapping[str, Any]],
        title: str = "",
        views: int | None = None,
        render: int | None = None,
        *,
        ax: Axes | None = None,
    ) -> RingSuccessDisplay:
        """Plot the ``rings`` rows (``study.json``'s ``rings``), of one setting or (None) of all.

        Lines are labelled by network, with the views and render indices added when the rows
        hold several settings.
        """
        rows = [
            r for r in rings if (views is None or int(r["views"]) == views) and (render is None or int(r["render"]) == render)
        ]
        several = len(_settings_of(rows)) > 1
        points: dict[str, list[tuple[float, float]]] = {}
        for r in rows:
            label = str(r["network"]) + (f" (views #{r['views']}, render #{r['render']})" if several else "")
            points.setdefault(label, []).append((float(r["polar"]), float(r["view_success"])))
        curves = {label: _columns_of(pts) for label, pts in points.items()}
        return cls(curves, title).plot(ax)

    @classmethod
    def from_study(
        cls, study: Mapping[str, Any], views: int | None = None, render: int | None = None, *, ax: Axes | None = None
    ) -> RingSuccessDisplay:
        """Plot the study's view success per polar ring (all settings by default)."""
        name = (study.get("study") or {}).get("name") or "study"
        return cls.from_rings(study_parts(study)["rings"], f"{name}: view success per polar ring", views, render, ax=ax)

    def plot(self, ax: Axes | None = None) -> RingSuccessDisplay:
        """Draw into ``ax`` (default: a new figure); returns self."""
        ax = self._axes(ax, figsize=(8.5, 4.0))
        self.lines_: dict[str, Line2D] = {
            label: ax.plot(polar, success, marker="o", label=label)[0] for label, (polar, success) in self.curves.items()
        }
        ax.set_xlim(-5.0, 185.0)
        ax.set_xticks(np.arange(0.0, 181.0, 30.0))
        ax.set_xlabel("polar angle, degrees (0 = from above)")
        ax.set_ylabel("view success (top-1 accepted)")
        _percent_axis(ax)
        if self.lines_:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        else:
            ax.text(0.5, 0.5, _NO_DATA, transform=ax.transAxes, ha="center", va="center", color="0.4")
        if self.title:
            ax.set_title(self.title, fontsize="medium")
        return self


Figure = tuple[str, str, Display]
"""(file stem under ``figures/``, caption, display)."""


def study_figures(study: Mapping[str, Any]) -> list[Figure]:
    """The study's figures: accuracy per setting (the first is ``accuracy``), then ``rings``."""
    parts = study_parts(study)
    settings = _settings_of(parts["summary"]) or [(0, 0)]
    figures: list[Figure] = []
    for k, (views, render) in enumerate(settings):
        stem = "accuracy" if k == 0 else f"accuracy_views{views}_render{render}"
        caption = f"Accuracy per network and aggregation, Wilson 95 % intervals (views #{views}, render #{render})"
        figures.append((stem, caption, StudyAccuracyDisplay.from_study(study, views, render)))
    figures.append(("rings", "View success per polar ring, pooled over the objects", RingSuccessDisplay.from_study(study)))
    return figures


# ---------------------------------------------------------------------------------------------
# Sections


def _pct(value: Any) -> float | None:
    return None if value is None else 100.0 * float(value)


def _ci_text(interval: Mapping[str, Any] | None) -> str:
    return "" if not interval else f"[{100 * interval['low']:.1f}, {100 * interval['high']:.1f}]"


def _settings_text(settings: Mapping[str, Any]) -> str:
    return ", ".join(f"{key} {value}" for key, value in settings.items() if value is not None)


def _n_failed(tasks: Sequence[Mapping[str, Any]]) -> int:
    return sum(t.get("error") is not None for t in tasks)


def _other_failures(parts: Mapping[str, list[Row]], n_failed: int) -> str:
    """A sentence on the failures that are no task entry (``run_study`` adds those of the negatives)."""
    others = len(parts["failures"]) - n_failed
    return f" {others} other task(s) failed too (the negatives'; see Failures)." if others > 0 else ""


def _overview(study: Mapping[str, Any], parts: Mapping[str, list[Row]]) -> ReportSection:
    info = study.get("study") or {}
    tasks = _tasks(study)
    n_failed = _n_failed(tasks)
    networks = [f"{n.get('name')} ({n.get('runtime')})" for n in info.get("networks", [])]
    objects = info.get("objects") or []
    lines = [f"Study: {info.get('name') or 'unnamed'}"]
    if info.get("file"):
        lines.append(f"File: {info['file']}")
    if study.get("created"):
        lines.append(f"Created: {study['created']}")
    lines += [
        f"Objects: {len(objects) or len({t.get('object') for t in tasks})}",
        f"Networks: {', '.join(networks) or ', '.join(dict.fromkeys(str(t.get('network')) for t in tasks))}",
        f"Aggregations: {', '.join(_aggregations(study))}",
    ]
    negatives = info.get("negatives")
    if negatives:
        lines.append(
            f"Negatives: photos {', '.join(map(str, negatives.get('photos') or [])) or 'none'}; "
            f"models {', '.join(map(str, negatives.get('models') or [])) or 'none'}; "
            f"other objects {'yes' if negatives.get('other_objects') else 'no'}"
        )
    else:
        lines.append("Negatives: none (no overall success or view success of the paper's tables)")
    if not tasks:
        status = "The study has no tasks: there are no results."
    elif n_failed == len(tasks):
        status = f"All {len(tasks)} tasks failed: there are no results (see Failures)."
    else:
        status = f"Tasks: {len(tasks)}, of which {n_failed} failed (left out of every count)."
    status += _other_failures(parts, n_failed)
    text = "\n".join(lines) + "\n\n" + status
    rows: list[Row] = [{"setting": f"views #{i}", "values": _settings_text(v)} for i, v in enumerate(info.get("views") or [])]
    rows += [{"setting": f"render #{i}", "values": _settings_text(r)} for i, r in enumerate(info.get("renders") or [])]
    return ReportSection(f"Study {info.get('name') or ''}".strip(), text=text, rows=rows)


def _keys(row: Mapping[str, Any], several: bool) -> Row:
    """The object/network/setting cells of a table row (setting columns only for several settings)."""
    keys: Row = {"object": row["object"]} if "object" in row else {}
    keys["network"] = row["network"]
    if several:
        keys.update({"views #": row["views"], "render #": row["render"]})
    return keys


def _accuracy_section(parts: Mapping[str, list[Row]], images: Sequence[tuple[str, ImageSource]], several: bool) -> ReportSection:
    rows = []
    for s in parts["summary"]:
        row = {"network": s["network"], **({"views #": s["views"], "render #": s["render"]} if several else {})}
        row.update(
            {
                "aggregation": s["aggregation"],
                "objects": s["n"],
                "correct": s["correct"],
                "accuracy (%)": _pct(s.get("accuracy")),
                "95 % CI (%)": _ci_text(s.get("interval")),
                "failed": s["n_failed"],
            }
        )
        rows.append(row)
    text = (
        "Accuracy = share of the objects whose aggregated label is one of their accepted labels; "
        "intervals: Wilson score, 95 %. Failed tasks are left out of the counts."
    )
    if not any(s["n"] for s in parts["summary"]):
        text = "No task succeeded: there is no accuracy to show.\n\n" + text
    return ReportSection("Accuracy", text=text, rows=rows, images=images)


def _headline_aggregation(aggregations: Sequence[str]) -> str | None:
    """The aggregation whose labels the per-category table shows: the default one when the study has it."""
    return DEFAULT_AGGREGATION if DEFAULT_AGGREGATION in aggregations else next(iter(aggregations), None)


def _category_section(study: Mapping[str, Any], parts: Mapping[str, list[Row]], several: bool) -> ReportSection | None:
    aggregation = _headline_aggregation(_aggregations(study))
    chosen = [c for c in parts["categories"] if c["aggregation"] == aggregation]
    if not chosen:
        return None
    rows = [
        {
            "network": c["network"],
            **({"views #": c["views"], "render #": c["render"]} if several else {}),
            "category": c["category"],
            "members": c["members"],
            "with ImageNet labels": c["n"],
            "correct": c["correct"],
            "accuracy (%)": _pct(c.get("accuracy")),
            "95 % CI (%)": _ci_text(c.get("interval")),
            "wrong ones called": ", ".join(f"{label} ({n})" for label, n in list(c["called"].items())[:3]),
        }
        for c in chosen
    ]
    text = (
        f"The {aggregation} vote's accuracy over each category's objects that have accepted labels "
        "(members without an ImageNet class are counted in 'members' only)."
    )
    return ReportSection("Accuracy per category", text=text, rows=rows)


def _references_section(study: Mapping[str, Any], several: bool) -> ReportSection | None:
    rows = [
        {
            "network": r["network"],
            **({"views #": r["views"], "render #": r["render"]} if several else {}),
            "objects": r["n"],
            "right": r["right"],
            "accuracy (%)": _pct(r["accuracy"]),
            "95 % CI (%)": f"{100 * r['interval'][0]:.1f}..{100 * r['interval'][1]:.1f}",
            "marked unknown": r["unknown"],
        }
        for r in study.get("references") or []
    ]
    if not rows:
        return None
    library = (study.get("study") or {}).get("references")
    text = (
        f"Every object matched to the reference library {library} by the network's frozen features (the object itself "
        "left out when it is a reference); right when the answer is its category or one of its accepted labels."
    )
    return ReportSection("Recognition by example", text=text, rows=rows)


def _rings_section(parts: Mapping[str, list[Row]], images: Sequence[tuple[str, ImageSource]], several: bool) -> ReportSection:
    rows = [
        {
            **_keys(r, several),
            "polar (deg)": r["polar"],
            "view success (%)": _pct(r["view_success"]),
            "views classified": r["n_views"],
            "objects": r["n_objects"],
        }
        for r in parts["rings"]
    ]
    text = "View success of a ring = share of all its views, over the objects, whose top-1 class is accepted."
    if not rows:
        text = "No views were classified: there is no view success to show.\n\n" + text
    return ReportSection("View success per polar ring", text=text, rows=rows, images=images)


def _object_section(study: Mapping[str, Any], several: bool) -> ReportSection:
    """One row per task: each aggregation's label marked right or wrong, the shares, the paper's figures."""
    aggregations = _aggregations(study)
    tasks = _tasks(study)
    with_paper = any(t.get("paper") for t in tasks if t.get("error") is None)
    rows = []
    for task in tasks:
        row = _keys(task, several)
        failed = task.get("error") is not None
        for aggregation in aggregations:
            if failed:
                row[aggregation] = "failed"
            elif task.get("labelled") is False:
                row[aggregation] = (task.get("labels") or {}).get(aggregation, "")
            else:
                label = (task.get("labels") or {}).get(aggregation, "")
                row[aggregation] = f"{_YES if (task.get('correct') or {}).get(aggregation) else _NO} {label}"
        row["accepted"] = ", ".join(task.get("accepted") or [])
        row["target top-1 share (%)"] = None if failed else _pct(task.get("target_top1_share"))
        row["mean target score"] = None if failed else task.get("mean_target_score")
        if with_paper:
            paper = None if failed else task.get("paper")
            row["overall success (%)"] = _pct(paper.get("overall_success")) if paper else None
            row["view success (%)"] = _pct(paper.get("view_success")) if paper else None
        rows.append(row)
    text = (
        f"Each aggregation's label: {_YES} accepted, {_NO} not. Target top-1 share = share of the views whose top-1 "
        "class is accepted; mean target score = mean probability of the accepted classes over the views."
    )
    if with_paper:
        text += (
            "\n\nWith negatives: overall success = maximal accuracy over acceptance thresholds, "
            "view success = true-positive rate at that threshold (the paper's Tables 3-9)."
        )
    if not rows:
        text = "The study has no tasks."
    return ReportSection("Results per object", text=text, rows=rows)


def _confusion_section(parts: Mapping[str, list[Row]], several: bool) -> ReportSection:
    rows = [
        {**_keys(c, several), "aggregation": c["aggregation"], "called": c["label"], "accepted": ", ".join(c["accepted"])}
        for c in parts["confusions"]
    ]
    if rows:
        text = f"{len(rows)} wrong label(s): what each object was called instead of an accepted label."
    elif any(s["n"] for s in parts["summary"]):
        text = "No confusions: every object got an accepted label from every network and aggregation."
    else:
        text = "No task succeeded: there are no labels."
    return ReportSection("Confusions", text=text, rows=rows)


def _failure_section(parts: Mapping[str, list[Row]], several: bool) -> ReportSection:
    rows = [{**_keys(f, several), "error": f["error"]} for f in parts["failures"]]
    text = f"{len(rows)} task(s) failed." if rows else "No task failed."
    return ReportSection("Failures", text=text, rows=rows)


def _sections(study: Mapping[str, Any], images: Sequence[tuple[str, str, ImageSource]]) -> list[ReportSection]:
    parts = study_parts(study)
    several = len(_settings_of(_tasks(study))) > 1
    accuracy = [(caption, image) for stem, caption, image in images if stem.startswith("accuracy")]
    rings = [(caption, image) for stem, caption, image in images if stem == "rings"]
    by_category = _category_section(study, parts, several)
    by_example = _references_section(study, several)
    return [
        _overview(study, parts),
        _accuracy_section(parts, accuracy, several),
        *([by_category] if by_category is not None else []),
        *([by_example] if by_example is not None else []),
        _rings_section(parts, rings, several),
        _object_section(study, several),
        _confusion_section(parts, several),
        _failure_section(parts, several),
    ]


def study_sections(study: Mapping[str, Any]) -> list[ReportSection]:
    """The sections of the study's HTML report.

    The study's name and settings; the accuracy table (with Wilson 95 % intervals) and its
    figures; the view success per polar ring; one row per object x network x setting (each
    aggregation's label marked right or wrong, target top-1 share, mean target score and,
    with negatives, the paper's overall and view success); the confusions; the failures.

    Parameters
    ----------
    study : dict
        As in ``study.json``.

    Returns
    -------
    list of ReportSection
    """
    return _sections(study, [(stem, caption, display.figure_) for stem, caption, display in study_figures(study)])


def _summary_markdown(study: Mapping[str, Any], parts: Mapping[str, list[Row]]) -> str:
    info = study.get("study") or {}
    tasks = _tasks(study)
    lines = [f"# Study {info.get('name') or ''}".rstrip(), ""]
    n_failed = _n_failed(tasks)
    lines.append(f"{len(tasks)} tasks, {n_failed} failed (left out of the counts).{_other_failures(parts, n_failed)}")
    lines.append("Accuracy = share of the objects labelled with an accepted label; intervals: Wilson score, 95 %.\n")
    if not any(s["n"] for s in parts["summary"]):
        lines.append("No task succeeded: there is no accuracy to show.\n")
    rows = [
        {**r, "accuracy": _pct(r["accuracy"]), "ci_low": _pct(r["ci_low"]), "ci_high": _pct(r["ci_high"])}
        for r in summary_table(parts["summary"])
    ]
    columns = tuple(c for c in SUMMARY_COLUMNS if c != "confidence")
    headers = ["Network", "Views", "Render", "Aggregation", "Objects", "Correct", "Accuracy (%)"]
    headers += ["95 % CI low (%)", "95 % CI high (%)", "Correct but general", "Failed"]
    if rows:
        lines.append(to_markdown(rows, columns, headers, float_format="{:.1f}"))
    if parts["failures"]:
        lines += ["## Failures", "", to_markdown(parts["failures"], ("object", "network", "views", "render", "error"))]
    return "\n".join(lines).rstrip("\n") + "\n"


def write_study_report(study: Mapping[str, Any], out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the study's report into ``out_dir``, every file atomically.

    Parameters
    ----------
    study : dict
        As in ``study.json``.
    out_dir : path
        Gets ``summary.md`` (the accuracy table in percent), ``summary.csv``
        (:func:`~viewvote.study.summary.summary_table`), ``objects.csv``
        (:func:`~viewvote.study.summary.object_rows`), ``confusions.csv``, ``categories.csv``
        (with categories: :func:`~viewvote.study.summary.category_summary`), ``figures/accuracy``
        and ``figures/rings`` as ``.png`` and ``.svg`` (further settings add
        ``figures/accuracy_views<v>_render<r>``) and ``report.html``. The CSV files hold
        fractions, under the field names of ``study.json``.

    Returns
    -------
    list of Path
        The written files.
    """
    out = Path(out_dir)
    parts = study_parts(study)
    tables = {
        "summary.md": _summary_markdown(study, parts),
        "summary.csv": to_csv(summary_table(parts["summary"]), SUMMARY_COLUMNS),
        "objects.csv": to_csv(parts["objects"], OBJECT_COLUMNS),
        "confusions.csv": to_csv(parts["confusions"], CONFUSION_COLUMNS),
    }
    if parts["categories"]:
        tables["categories.csv"] = to_csv(parts["categories"], CATEGORY_COLUMNS)
    written = []
    for name, text in tables.items():
        write_bytes_atomic(out / name, text.encode("utf-8"))
        written.append(out / name)
    images: list[tuple[str, str, ImageSource]] = []
    for stem, caption, display in study_figures(study):
        png, svg = display.save(out / "figures" / stem)
        written += [png, svg]
        images.append((stem, caption, png))
    title = f"viewvote study {(study.get('study') or {}).get('name') or ''}".strip()
    written.append(build_html_report(_sections(study, images), out / "report.html", title=title))
    return written
