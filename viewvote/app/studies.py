"""Past studies (``viewvote study``) as the app lists them, and where their reports lie.

A finished study is a run of kind ``'study'`` in the result store
(:meth:`viewvote.store.ResultStore.add_study`); its ``result`` names the study, its folder
(``out_dir``) and its self-contained ``report.html``, and summarises the accuracy of each
network, view sphere, render setting and aggregation. Clients name a study only by its run id:
the report's path is always read from the record, never taken from a request, and is served
only when it is a regular ``.html`` file inside the study's own folder.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..settings import AggregationName
from ..store import ResultStore, RunRecord, UnknownRunError
from .catalogue import NotFoundError, check_id
from .results import clean

STUDY = "study"
"""The store's run kind of a study."""
LISTED_AGGREGATION = AggregationName.MAJORITY
"""The aggregation whose accuracy the list shows (one vote per view, the paper's)."""


def _accuracy_key(row: dict[str, Any]) -> float:
    value = _number(row.get("accuracy"))
    return -math.inf if value is None else value


def best_by_network(summary: Any, aggregation: str = LISTED_AGGREGATION) -> list[dict[str, Any]]:
    """The most accurate row of each network among the rows of ``aggregation``, best first.

    Parameters
    ----------
    summary : list of dict
        A study's ``summary`` rows: ``network``, ``views``, ``render``, ``aggregation``, ``n``,
        ``correct``, ``accuracy`` and ``interval`` (``low``, ``high``). Anything else is skipped.
    aggregation : str

    Returns
    -------
    list of dict
        One row per network (``network``, ``accuracy``, ``interval``, ``correct``, ``n``, ``views``,
        ``render``), by falling accuracy, then by network name.
    """
    best: dict[str, dict[str, Any]] = {}
    for row in summary if isinstance(summary, list) else []:
        if not isinstance(row, dict) or row.get("aggregation") != aggregation or not isinstance(row.get("network"), str):
            continue
        network = row["network"]
        if network not in best or _accuracy_key(row) > _accuracy_key(best[network]):
            best[network] = row
    rows = sorted(best.values(), key=lambda r: (-_accuracy_key(r), r["network"]))
    return [
        clean(
            {
                "network": r["network"],
                "accuracy": _number(r.get("accuracy")),
                "interval": _interval(r.get("interval")),
                "correct": _int(r.get("correct")),
                "n": _int(r.get("n")),
                "views": r.get("views"),
                "render": r.get("render"),
            }
        )
        for r in rows
    ]


def _number(value: Any) -> float | None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return float(value) if ok else None


def _int(value: Any) -> int | None:
    number = _number(value)
    return None if number is None else int(number)


def _interval(value: Any) -> dict[str, float | None] | None:
    if not isinstance(value, dict):
        return None
    return {"low": _number(value.get("low")), "high": _number(value.get("high"))}


def report_path(record: RunRecord) -> Path | None:
    """The study's ``report.html`` when it is still there (a regular file inside ``out_dir``), else None."""
    result = record.result if isinstance(record.result, dict) else {}
    report, out_dir = result.get("report"), result.get("out_dir")
    if not isinstance(report, str) or not isinstance(out_dir, str) or not report or not out_dir:
        return None
    path, folder = Path(report), Path(out_dir)
    if not (path.is_absolute() and folder.is_absolute()) or path.suffix.lower() not in (".html", ".htm"):
        return None
    try:
        resolved = path.resolve(strict=True)
        inside = resolved.is_relative_to(folder.resolve(strict=True))
    except (OSError, RuntimeError):  # gone, unreadable or a loop of links
        return None
    return resolved if inside and resolved.is_file() else None


def study_summary(record: RunRecord) -> dict[str, Any]:
    """A study's row in the app's list (see :class:`viewvote.app.schemas.StudySummary`)."""
    result = record.result if isinstance(record.result, dict) else {}
    return clean(
        {
            "id": record.id,
            "name": _name(record),
            "created": record.created,
            "duration_s": record.duration_s,
            "n_tasks": _int(result.get("n_tasks")) or 0,
            "n_failed": _int(result.get("n_failed")) or 0,
            "best": best_by_network(result.get("summary")),
            "report_exists": report_path(record) is not None,
            "report_url": f"/api/studies/{record.id}/report",
        }
    )


def _name(record: RunRecord) -> str:
    name = record.result.get("name") if isinstance(record.result, dict) else None
    return str(name) if name else f"study {record.id}"


def list_studies(store_path: Path, limit: int = 200) -> list[dict[str, Any]]:
    """The studies in the store, newest first."""
    with ResultStore(store_path) as store:
        records = store.list_runs(STUDY)[:limit]
    return [study_summary(r) for r in records]


def study_record(store_path: Path, study_id: str) -> RunRecord:
    """The study ``study_id``; :class:`NotFoundError` (404) for an unknown id or a run of another kind."""
    check_id(study_id, "study")
    try:
        with ResultStore(store_path) as store:
            record = store.get_run(study_id)
    except UnknownRunError:
        raise NotFoundError(f"unknown study id {study_id!r}") from None
    if record.kind != STUDY:
        raise NotFoundError(f"run {study_id} is a {record.kind} run, not a study")
    return record


def study_report(store_path: Path, study_id: str) -> Path:
    """The path of study ``study_id``'s report, read from its record; :class:`NotFoundError` (404) when it is gone."""
    record = study_record(store_path, study_id)
    path = report_path(record)
    if path is None:
        name = _name(record)
        raise NotFoundError(f"the report of study {study_id} ({name}) is missing from its folder (moved or deleted?)")
    return path
