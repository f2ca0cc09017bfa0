"""Pure summaries of a study's task entries (the ``tasks`` list of ``study.json``).

Every function takes the task entries as plain dicts (see the study format: one entry per
object x network x views settings x render settings) and returns plain, JSON-serialisable
rows, so ``run_study`` can store them in ``study.json`` and the report can show them:

* :func:`summarize_tasks` -- the ``summary`` list: accuracy of each network x settings x
  aggregation over the objects, with its Wilson 95 % interval.
* :func:`ring_success` -- the ``rings`` list: view success per polar ring, pooled over objects.
* :func:`category_summary` -- the ``categories`` list: accuracy per category of the objects.
* :func:`confusions` -- the ``confusions`` list: what each wrongly labelled object was called.
* :func:`failures` -- the ``failures`` list: the tasks that raised, with their errors.
* :func:`object_rows` -- the long per object x network x aggregation table.
* :func:`summary_table` -- the ``summary`` rows flattened (interval bounds as columns).
* :func:`to_csv`, :func:`to_markdown` -- any such rows as CSV or a Markdown table.

A task failed when its ``error`` is not null; failed tasks are left out of every count and
share and are counted in ``n_failed``. A task whose ``labelled`` is false (an object with a
category but no accepted class) is left out of the label accuracy, rings and confusions and is
counted in ``n_unlabelled``. Rates are fractions in ``[0, 1]``.

Groups are ordered by the network's first appearance in ``tasks``, then by the views index,
then by the render index (both ascending), then by the aggregation order given.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from ..errors import SettingsError
from ..evaluate.intervals import wilson_interval

__all__ = [
    "CONFIDENCE",
    "OBJECT_COLUMNS",
    "SUMMARY_COLUMNS",
    "Task",
    "aggregations_of",
    "category_summary",
    "confusions",
    "failures",
    "object_rows",
    "ring_success",
    "summarize_tasks",
    "summary_table",
    "to_csv",
    "to_markdown",
]

Task = Mapping[str, Any]
"""One entry of ``study.json``'s ``tasks`` list."""

CONFIDENCE = 0.95
"""Confidence level of the summary's Wilson intervals."""

OBJECT_COLUMNS: tuple[str, ...] = (
    "object",
    "category",
    "network",
    "views",
    "render",
    "aggregation",
    "label",
    "correct",
    "target_top1_share",
    "mean_target_score",
    "overall_success",
    "view_success",
    "error",
)
"""Columns of :func:`object_rows`, in order."""

SUMMARY_COLUMNS: tuple[str, ...] = (
    "network",
    "views",
    "render",
    "aggregation",
    "n",
    "correct",
    "accuracy",
    "ci_low",
    "ci_high",
    "confidence",
    "general",
    "n_failed",
)
"""Columns of :func:`summary_table`, in order."""

Setting = tuple[str, int, int]
"""(network, views index, render index)."""


def _failed(task: Task) -> bool:
    return task.get("error") is not None


def _scored(task: Task) -> bool:
    """A successful task of an object with accepted labels: what the label accuracy counts."""
    return not _failed(task) and task.get("labelled", True) is not False


def _setting(task: Task) -> Setting:
    try:
        return str(task["network"]), int(task["views"]), int(task["render"])
    except (KeyError, TypeError, ValueError) as exc:
        raise SettingsError(f"task of object {task.get('object')!r} lacks a valid network, views or render: {exc}") from exc


def _ordered_settings(tasks: Sequence[Task]) -> list[Setting]:
    """The distinct settings of ``tasks``: network by first appearance, then views, render."""
    first: dict[str, int] = {}
    for task in tasks:
        first.setdefault(_setting(task)[0], len(first))
    return sorted({_setting(t) for t in tasks}, key=lambda s: (first[s[0]], s[1], s[2]))


def _by_setting(tasks: Sequence[Task]) -> dict[Setting, list[Task]]:
    groups: dict[Setting, list[Task]] = {s: [] for s in _ordered_settings(tasks)}
    for task in tasks:
        groups[_setting(task)].append(task)
    return groups


def aggregations_of(tasks: Iterable[Task]) -> list[str]:
    """The aggregations that the successful tasks hold labels of, in order of first appearance."""
    return list(dict.fromkeys(a for t in tasks if not _failed(t) for a in t.get("correct", {})))


def _correct(task: Task, aggregation: str) -> bool:
    try:
        return bool(task["correct"][aggregation])
    except (KeyError, TypeError) as exc:
        raise SettingsError(
            f"task {task.get('object')!r} x {task.get('network')!r} has no result of aggregation {aggregation!r}"
        ) from exc


def summarize_tasks(tasks: Sequence[Task], aggregations: Sequence[str]) -> list[dict[str, Any]]:
    """The ``summary`` list: accuracy of each network x views x render x aggregation.

    Parameters
    ----------
    tasks : sequence of dict
        The task entries.
    aggregations : sequence of str
        The aggregations to summarise (e.g. ``["majority", "soft", "log"]``), in output order.

    Returns
    -------
    list of dict
        One per (network, views, render, aggregation) with any task, ordered as the module
        says: ``network``, ``views``, ``render``, ``aggregation``; ``n`` (successful tasks, i.e.
        objects), ``correct`` (of those, labelled with an accepted label), ``accuracy``
        (``correct / n``, None when ``n == 0``), ``interval`` (``{"low", "high", "confidence":
        0.95, "method": "wilson"}``, None when ``n == 0``), ``general`` (objects answered with a
        node above an accepted class: correct but general, not counted as correct; only the
        ``hierarchy`` aggregation answers above the classes) and ``n_failed`` (failed tasks).

    Raises
    ------
    SettingsError
        A successful task has no result of one of ``aggregations``.
    """
    out: list[dict[str, Any]] = []
    for (network, views, render), group in _by_setting(tasks).items():
        ok = [t for t in group if _scored(t)]
        n_failed = sum(_failed(t) for t in group)
        for aggregation in aggregations:
            out.append(
                {
                    "network": network,
                    "views": views,
                    "render": render,
                    "aggregation": aggregation,
                    **_accuracy(ok, aggregation),
                    "n_failed": n_failed,
                    "n_unlabelled": len(group) - len(ok) - n_failed,
                }
            )
    return out


def _accuracy(scored: Sequence[Task], aggregation: str) -> dict[str, Any]:
    """``n``, ``correct``, ``accuracy``, ``interval`` (Wilson) and ``general`` of ``scored`` tasks under ``aggregation``."""
    n = len(scored)
    correct = sum(_correct(t, aggregation) for t in scored)
    interval = None
    if n:
        low, high = wilson_interval(correct, n, CONFIDENCE)
        interval = {"low": low, "high": high, "confidence": CONFIDENCE, "method": "wilson"}
    return {
        "n": n,
        "correct": correct,
        "accuracy": correct / n if n else None,
        "interval": interval,
        "general": sum(bool((t.get("general") or {}).get(aggregation)) for t in scored),
    }


def category_summary(tasks: Sequence[Task], aggregations: Sequence[str]) -> list[dict[str, Any]]:
    """The ``categories`` list: the label accuracy of each category's objects.

    Parameters
    ----------
    tasks : sequence of dict
        The task entries; those without a ``category`` are left out.
    aggregations : sequence of str

    Returns
    -------
    list of dict
        One per (network, views, render, category, aggregation), categories in order of first
        appearance: the keys, ``members`` (successful tasks of the category, labelled or not),
        ``n``, ``correct``, ``accuracy``, ``interval`` and ``general`` as in
        :func:`summarize_tasks`, and ``called`` (what the wrongly labelled ones were called,
        most frequent first, as ``{label: count}``).
    """
    out: list[dict[str, Any]] = []
    for (network, views, render), group in _by_setting(tasks).items():
        categories = list(dict.fromkeys(str(t["category"]) for t in group if t.get("category")))
        for category in categories:
            members = [t for t in group if t.get("category") == category and not _failed(t)]
            scored = [t for t in members if _scored(t)]
            for aggregation in aggregations:
                called: dict[str, int] = {}
                for task in scored:
                    if not _correct(task, aggregation):
                        label = str((task.get("labels") or {}).get(aggregation))
                        called[label] = called.get(label, 0) + 1
                out.append(
                    {
                        "network": network,
                        "views": views,
                        "render": render,
                        "category": category,
                        "aggregation": aggregation,
                        "members": len(members),
                        **_accuracy(scored, aggregation),
                        "called": dict(sorted(called.items(), key=lambda kv: (-kv[1], kv[0]))),
                    }
                )
    return out


def _ring_counts(task: Task) -> list[tuple[float, float, int]]:
    """(polar degrees, top-1 share, views) of each ring of ``task`` that has views."""
    shares = task.get("top1_share_by_polar") or {}
    rings = []
    for key, count in (task.get("n_views_by_polar") or {}).items():
        n = int(count)
        if n <= 0:
            continue
        share = shares.get(key)
        if share is None or not math.isfinite(float(share)):
            raise SettingsError(
                f"task {task.get('object')!r} x {task.get('network')!r} has {n} views at polar {key} but no share"
            )
        rings.append((float(key), float(share), n))
    return rings


def ring_success(tasks: Sequence[Task]) -> list[dict[str, Any]]:
    """The ``rings`` list: the view success of each polar ring, pooled over the objects.

    The view success of a ring is the share of all views in that ring (over every successful
    task of the setting) whose top-1 class is accepted:
    ``sum(share_i * n_i) / sum(n_i)``, where ``share_i`` and ``n_i`` are task ``i``'s
    ``top1_share_by_polar`` and ``n_views_by_polar`` entries of the ring.

    Parameters
    ----------
    tasks : sequence of dict

    Returns
    -------
    list of dict
        ``network``, ``views``, ``render``, ``polar`` (degrees), ``view_success`` (fraction),
        ``n_views`` (views pooled) and ``n_objects`` (tasks that have views in the ring);
        ordered by setting as the module says, then by polar angle ascending. Rings without
        views are left out.

    Raises
    ------
    SettingsError
        A ring has views but no share.
    """
    out: list[dict[str, Any]] = []
    for (network, views, render), group in _by_setting(tasks).items():
        pooled: dict[float, list[float]] = {}  # polar -> [accepted views, views, objects]
        for task in group:
            if not _scored(task):
                continue
            for polar, share, n in _ring_counts(task):
                acc = pooled.setdefault(polar, [0.0, 0.0, 0.0])
                acc[0] += share * n
                acc[1] += n
                acc[2] += 1
        for polar in sorted(pooled):
            accepted, n_views, n_objects = pooled[polar]
            out.append(
                {
                    "network": network,
                    "views": views,
                    "render": render,
                    "polar": polar,
                    "view_success": accepted / n_views,
                    "n_views": int(n_views),
                    "n_objects": int(n_objects),
                }
            )
    return out


def confusions(tasks: Sequence[Task], aggregations: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The ``confusions`` list: each (object, network, views, render, aggregation) labelled wrongly.

    Parameters
    ----------
    tasks : sequence of dict
    aggregations : sequence of str, optional
        Only these, in this order; default: each task's own results, in their order.

    Returns
    -------
    list of dict
        ``object``, ``network``, ``views``, ``render``, ``aggregation``, ``label`` (what the
        object was called), ``accepted`` (the labels that would have been right) and
        ``category`` (None when the object has none); in task order, then aggregation order.
        Failed tasks and objects without accepted labels are left out.
    """
    out: list[dict[str, Any]] = []
    for task in tasks:
        if not _scored(task):
            continue
        network, views, render = _setting(task)
        names = list(task.get("correct", {})) if aggregations is None else list(aggregations)
        for aggregation in names:
            if not _correct(task, aggregation):
                out.append(
                    {
                        "object": task["object"],
                        "network": network,
                        "views": views,
                        "render": render,
                        "aggregation": aggregation,
                        "label": task.get("labels", {}).get(aggregation),
                        "accepted": list(task.get("accepted", [])),
                        "category": task.get("category"),
                    }
                )
    return out


def failures(tasks: Sequence[Task]) -> list[dict[str, Any]]:
    """The ``failures`` list: ``object``, ``network``, ``views``, ``render``, ``error`` of each failed task, in task order."""
    out = []
    for task in tasks:
        if _failed(task):
            network, views, render = _setting(task)
            out.append(
                {"object": task["object"], "network": network, "views": views, "render": render, "error": str(task["error"])}
            )
    return out


def _float_or_none(value: Any) -> float | None:
    return None if value is None else float(value)


def object_rows(tasks: Sequence[Task], aggregations: Sequence[str]) -> list[dict[str, Any]]:
    """The per object x network x aggregation table (columns :data:`OBJECT_COLUMNS`).

    Parameters
    ----------
    tasks : sequence of dict
    aggregations : sequence of str

    Returns
    -------
    list of dict
        One row per task and aggregation, in task order then aggregation order:
        ``object``, ``category`` (None when it has none), ``network``, ``views``, ``render``,
        ``aggregation``; ``label`` (the aggregated label) and ``correct`` (bool; None for an
        object without accepted labels); ``target_top1_share`` and
        ``mean_target_score`` (fractions, per task, so equal across its aggregations);
        ``overall_success`` and ``view_success`` (the paper's Table 3-9 figures, fractions)
        for tasks with negatives, None otherwise; ``error`` (None unless the task failed).
        A failed task's rows have None for everything but the key columns and ``error``.
    """
    rows: list[dict[str, Any]] = []
    for task in tasks:
        network, views, render = _setting(task)
        failed = _failed(task)
        scored = _scored(task)
        paper = None if failed else task.get("paper")
        for aggregation in aggregations:
            rows.append(
                {
                    "object": task["object"],
                    "category": task.get("category"),
                    "network": network,
                    "views": views,
                    "render": render,
                    "aggregation": aggregation,
                    "label": None if failed else task.get("labels", {}).get(aggregation),
                    "correct": _correct(task, aggregation) if scored else None,
                    "target_top1_share": None if failed else _float_or_none(task.get("target_top1_share")),
                    "mean_target_score": None if failed else _float_or_none(task.get("mean_target_score")),
                    "overall_success": None if paper is None else _float_or_none(paper.get("overall_success")),
                    "view_success": None if paper is None else _float_or_none(paper.get("view_success")),
                    "error": str(task["error"]) if failed else None,
                }
            )
    return rows


def summary_table(summary: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The ``summary`` rows with the interval flattened into ``ci_low``, ``ci_high``, ``confidence``.

    Columns :data:`SUMMARY_COLUMNS`; fractions as in the summary, None where ``n == 0``.
    """
    rows = []
    for s in summary:
        interval = s.get("interval") or {}
        row = {c: s.get(c) for c in SUMMARY_COLUMNS}
        row.update(ci_low=interval.get("low"), ci_high=interval.get("high"), confidence=interval.get("confidence"))
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------
# Writers


def _text(value: Any, float_format: str | None) -> str:
    """A cell: None -> empty; floats in full precision or ``float_format``; lists joined with '; '."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "NaN"
        return repr(value) if float_format is None else float_format.format(value)
    if isinstance(value, list | tuple):
        return "; ".join(_text(v, float_format) for v in value)
    return str(value)


def _columns(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None) -> list[str]:
    return list(columns) if columns is not None else list(dict.fromkeys(k for r in rows for k in r))


def to_csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> str:
    """CSV text with a header line (``csv`` module).

    Parameters
    ----------
    rows : sequence of dict
    columns : sequence of str, optional
        Columns and their order; default every key, in order of first appearance.

    Returns
    -------
    str
        Missing and None cells empty, floats at full precision, booleans ``true``/``false``,
        lists joined with ``"; "``.
    """
    cols = _columns(rows, columns)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(cols)
    for row in rows:
        writer.writerow([_text(row.get(c), None) for c in cols])
    return buffer.getvalue()


def _md_cell(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def to_markdown(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str] | None = None,
    headers: Sequence[str] | None = None,
    float_format: str = "{:.4g}",
) -> str:
    """A GitHub-flavoured Markdown table, one line per row (order kept).

    Parameters
    ----------
    rows : sequence of dict
    columns : sequence of str, optional
        Keys shown, in order; default every key, in order of first appearance.
    headers : sequence of str, optional
        Header text of each column; default the keys.
    float_format : str
        ``str.format`` pattern of float cells.

    Returns
    -------
    str
        Header, separator and row lines; ends in a newline. Numeric columns are right-aligned.
    """
    cols = _columns(rows, columns)
    names = list(headers) if headers is not None else cols
    if len(names) != len(cols):
        raise SettingsError(f"{len(names)} headers for {len(cols)} columns")

    def numeric(c: str) -> bool:
        values = [r.get(c) for r in rows if r.get(c) is not None]
        return bool(values) and all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)

    lines = ["| " + " | ".join(_md_cell(h) for h in names) + " |"]
    lines.append("|" + "|".join("---:" if numeric(c) else "---" for c in cols) + "|")
    for row in rows:
        lines.append("| " + " | ".join(_md_cell(_text(row.get(c), float_format)) for c in cols) + " |")
    return "\n".join(lines) + "\n"
