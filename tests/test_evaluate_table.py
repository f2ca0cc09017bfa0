"""Tests of viewvote.evaluate.table: the paper's comparison table."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from viewvote.errors import SettingsError
from viewvote.evaluate.bootstrap import bootstrap_interval
from viewvote.evaluate.sweep import best_threshold, sweep_exact
from viewvote.evaluate.table import (
    CSV_CI_FIELDS,
    CSV_FIELDS,
    Row,
    comparison_table,
    row_from_best,
    row_from_scores,
    to_csv,
    to_json,
    to_markdown,
)


def _paper_scores() -> tuple[np.ndarray, np.ndarray]:
    """420 views / 350 negatives realising TP=416, FN=4, TN=277, FP=73 (Table 3, YOLO)."""
    rng = np.random.default_rng(42)
    pos = np.r_[rng.uniform(0.0, 0.04, 4), rng.uniform(0.52, 0.85, 416)]
    neg = np.r_[rng.uniform(0.05, 0.48, 277), rng.uniform(0.86, 1.0, 73)]
    return pos, neg


def _rows() -> list[Row]:
    return [
        Row("ResNet50", 0.7125, 0.6, 0.08, "coffee mug"),
        Row("YOLO", 0.9, 416 / 420, 0.52, "cup"),
        Row("VGG16", 0.855, 0.8, 0.123456, "espresso"),
        Row("MobileNet", 0.855, 0.825, 0.002, "cup | mug"),
    ]


def test_row_from_scores_gives_the_papers_rates() -> None:
    pos, neg = _paper_scores()
    row = row_from_scores("YOLO", pos, neg, "cup")
    assert row.overall_success == pytest.approx(0.9)  # fractions in the API ...
    assert row.view_success == pytest.approx(416 / 420)
    assert row.to_dict()["overall_success_pct"] == pytest.approx(90.0)  # ... percent in what is written
    assert row.threshold == pos[4:].min()
    md = to_markdown([row])
    assert "| YOLO | 90.0 | 99.0 |" in md
    assert row.overall_success_ci is None and not row.has_ci


def test_ranking_by_overall_success() -> None:
    ranked = comparison_table(_rows())
    assert [r.network for r in ranked] == ["YOLO", "MobileNet", "VGG16", "ResNet50"]
    # ties on overall success are broken by view success, descending
    assert ranked[1].view_success > ranked[2].view_success
    assert [r.network for r in comparison_table(reversed(_rows()))] == [r.network for r in ranked]


def test_markdown_has_header_and_one_row_per_network() -> None:
    rows = comparison_table(_rows())
    lines = to_markdown(rows).splitlines()
    assert len(lines) == 2 + len(rows)
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == [
        "Network",
        "Overall success rate (%)",
        "Classification success of generated views (%)",
        "Acceptance threshold at max. success",
        "Most common labeling",
    ]
    assert set(lines[1].replace("|", "").replace(":", "")) == {"-"}
    for line, row in zip(lines[2:], rows, strict=True):
        assert line.startswith(f"| {row.network} |")
        assert f"| {100 * row.overall_success:.1f} |" in line
    assert "| 0.1235 |" in lines[4]  # 4 significant digits for the threshold
    assert "| 0.002 |" in lines[3]
    assert "cup \\| mug" in lines[3]  # a pipe in a label is escaped
    # every line has the same number of unescaped cell separators
    counts = {line.replace("\\|", "").count("|") for line in lines}
    assert counts == {6}


def test_csv_round_trips_via_csv_reader() -> None:
    rows = comparison_table(_rows())
    records = list(csv.reader(io.StringIO(to_csv(rows))))
    assert tuple(records[0]) == CSV_FIELDS
    assert len(records) == 1 + len(rows)
    for rec, row in zip(records[1:], rows, strict=True):
        network, overall, view, threshold, labeling = rec
        assert network == row.network and labeling == row.labeling
        assert float(overall) == 100 * row.overall_success
        assert float(view) == 100 * row.view_success
        assert float(threshold) == row.threshold


def test_json_parses() -> None:
    rows = comparison_table(_rows())
    data = json.loads(to_json(rows))
    assert [d["network"] for d in data] == [r.network for r in rows]
    assert data[0]["overall_success_pct"] == pytest.approx(90.0)
    assert data[0]["overall_success_ci_pct"] is None
    assert set(data[0]) == {
        "network",
        "overall_success_pct",
        "view_success_pct",
        "threshold",
        "labeling",
        "overall_success_ci_pct",
        "view_success_ci_pct",
        "confidence",
    }


def test_ci_columns_from_bootstrap() -> None:
    pos, neg = _paper_scores()
    az = np.tile(np.arange(60), 7)
    interval = bootstrap_interval(pos, neg, az, n_boot=200, seed=0)
    best = best_threshold(sweep_exact(pos, neg))
    with_ci = row_from_best("YOLO", best, "cup", interval)
    plain = Row("VGG16", 0.8, 0.7, 0.1, "espresso")
    rows = comparison_table([plain, with_ci])
    assert with_ci.overall_success_ci == (interval.success_rate.low, interval.success_rate.high)
    assert with_ci.overall_success_ci[0] <= with_ci.overall_success <= with_ci.overall_success_ci[1]
    assert with_ci.confidence == 0.95

    md = to_markdown(rows).splitlines()
    assert "Overall success 95% CI (%)" in md[0] and "View success 95% CI (%)" in md[0]
    assert md[2].count("[") == 2  # YOLO carries both intervals
    assert "\N{EN DASH}" in md[3]  # VGG16 has none

    records = list(csv.reader(io.StringIO(to_csv(rows))))
    assert tuple(records[0]) == CSV_FIELDS + CSV_CI_FIELDS
    yolo = dict(zip(records[0], records[1], strict=True))
    assert float(yolo["overall_success_ci_low_pct"]) == 100 * with_ci.overall_success_ci[0]
    assert float(yolo["confidence"]) == 0.95
    vgg = dict(zip(records[0], records[2], strict=True))
    assert vgg["overall_success_ci_low_pct"] == "" and vgg["confidence"] == ""

    data = json.loads(to_json(rows))
    assert data[0]["view_success_ci_pct"] == [100 * x for x in with_ci.view_success_ci]
    assert to_csv(rows, include_ci=False).splitlines()[0] == ",".join(CSV_FIELDS)


def test_mixed_confidence_levels_are_rejected() -> None:
    a = Row("A", 0.9, 0.9, 0.1, "x", (0.85, 0.95), (0.8, 0.99), 0.95)
    b = Row("B", 0.8, 0.8, 0.1, "y", (0.75, 0.85), (0.7, 0.9), 0.90)
    with pytest.raises(SettingsError, match="confidence"):
        to_markdown([a, b])


def test_row_validation() -> None:
    with pytest.raises(SettingsError):
        Row("", 0.9, 0.9, 0.1, "x")
    with pytest.raises(SettingsError, match="fraction"):
        Row("A", 90.0, 0.9, 0.1, "x")  # a percentage is not a fraction
    with pytest.raises(SettingsError):
        Row("A", 0.9, 0.9, float("nan"), "x")
    with pytest.raises(SettingsError):
        Row("A", 0.9, 0.9, 0.1, "x", (0.95, 0.85))
    row = Row("A", np.float32(0.9), 1, np.float64(0.25), "x")
    assert type(row.overall_success) is float and type(row.threshold) is float
    json.dumps(row.to_dict())


def test_empty_table() -> None:
    assert comparison_table([]) == []
    assert len(to_markdown([]).splitlines()) == 2
    assert json.loads(to_json([])) == []
    assert len(list(csv.reader(io.StringIO(to_csv([]))))) == 1
