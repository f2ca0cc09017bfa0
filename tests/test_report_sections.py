"""What the reports show: an evaluation's sections, figures and files, a classification's sections.

Built from synthetic predictions (no rendering, no network), so every expected value is known.
"""

from __future__ import annotations

import base64
import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from viewvote.classify.scores import Predictions
from viewvote.evaluate.evaluation import Evaluation, ImageSet, evaluate_network
from viewvote.evaluate.table import comparison_table
from viewvote.networks import display_name, get_network_spec
from viewvote.pipeline import ClassificationResult
from viewvote.report import ReportSection, classification_sections, figures_of, render_html, report_sections, write_evaluation
from viewvote.store import RunRecord

NETWORK = "efficientnet_lite0"
N_AZ, N_POLAR = 12, 3
THUMB = 16


def _run(run_id: str, kind: str, n: int) -> RunRecord:
    return RunRecord(
        id=run_id,
        kind=kind,
        created="2026-01-01T00:00:00",
        duration_s=1.0,
        cache_key=None,
        model_path=None,
        model_sha256=None,
        settings={},
        network=NETWORK,
        weights_id="w",
        versions={},
        predictions_path=None,
        n_images=n,
    )


def _predictions(mass: np.ndarray, target: int, other: int, labels: tuple[str, ...], views: bool) -> Predictions:
    """Probability ``mass`` (N,) on class ``target``, the rest on ``other``."""
    p = np.full((mass.size, len(labels)), 0.0, np.float32)
    p[:, target] = mass
    p[:, other] = 1.0 - mass
    n = mass.size
    if not views:
        return Predictions(p, labels, NETWORK, "w", np.full(n, np.nan), np.full(n, np.nan), np.full(n, -1), np.full(n, -1))
    az_index, polar_index = np.tile(np.arange(N_AZ), N_POLAR), np.repeat(np.arange(N_POLAR), N_AZ)
    return Predictions(p, labels, NETWORK, "w", az_index * 30.0, 30.0 + polar_index * 45.0, az_index, polar_index)


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory: pytest.TempPathFactory) -> Evaluation:
    folder = tmp_path_factory.mktemp("synthetic")
    labels = get_network_spec(NETWORK).labels
    mug, wok = labels.index("coffee mug"), labels.index("wok")
    rng = np.random.default_rng(0)
    view_mass = np.clip(rng.uniform(0.5, 1.0, N_AZ * N_POLAR) - (np.arange(N_AZ * N_POLAR) % N_AZ == 0) * 0.5, 0, 1)
    thumbs = rng.integers(0, 255, (N_AZ * N_POLAR, THUMB, THUMB, 3), dtype=np.uint8)
    np.savez(folder / "thumbnails.npz", thumbnails=thumbs)
    photos = []
    for i in range(4):
        photos.append(str(folder / f"photo <{i}>.png"))
        Image.fromarray(rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)).save(photos[-1])
    views = ImageSet(
        "mug.obj",
        _predictions(view_mass, mug, wok, labels, True),
        _run("views1", "views", view_mass.size),
        False,
        folder / "thumbnails.npz",
    )
    negatives = ImageSet(
        str(folder),
        _predictions(np.array([0.05, 0.2, 0.6, 0.1]), mug, wok, labels, False),
        _run("photos1", "negatives", 4),
        False,
        paths=photos,
    )
    e = evaluate_network(views, [negatives], NETWORK, "coffee mug", n_boot=50)
    return Evaluation("mug.obj", "coffee mug", [e], comparison_table([e.row]), [("bad.jpg", "truncated")], 1.5, "ev1")


def _png_size(data: bytes) -> tuple[int, int]:
    image = Image.open(io.BytesIO(data))
    assert image.format == "PNG"
    return image.size


def test_figures_of_an_evaluation(evaluation: Evaluation) -> None:
    (e,) = evaluation.networks
    stems = [stem for stem, _, _ in figures_of(e)]
    assert stems == ["accuracy", "rates", "sphere_score", "sphere_correct", "worst_views", "fooling_negatives"]
    sheets = {stem: figure for stem, _, figure in figures_of(e) if isinstance(figure, np.ndarray)}
    assert sheets["worst_views"].dtype == np.uint8 and sheets["worst_views"].shape[2] == 3
    assert set(sheets) == {"worst_views", "fooling_negatives"}


def test_report_sections_of_an_evaluation(evaluation: Evaluation) -> None:
    table, network = report_sections(evaluation)
    assert table.title == "Evaluation ev1"
    assert "Most successful network: efficientnet_lite0" in table.text and "bad.jpg" in table.text
    assert "Intervals: 95 % bootstrap" in table.text  # the intervals' own confidence
    (e,) = evaluation.networks
    assert e.interval is not None
    narrower = replace(evaluation, networks=[replace(e, interval=replace(e.interval, confidence=0.9))])
    assert "Intervals: 90 % bootstrap" in report_sections(narrower)[0].text
    assert "Intervals" not in report_sections(replace(evaluation, networks=[replace(e, interval=None)]))[0].text
    assert list(table.rows) == [r.to_dict() for r in evaluation.table]
    assert table.rows[0]["overall_success_pct"] == pytest.approx(100 * evaluation.table[0].overall_success)
    assert network.title == "EfficientNet-Lite0 (efficientnet_lite0)"
    counts = evaluation.networks[0].best.counts
    assert network.rows[0]["TP"] == counts.tp and network.rows[0]["FP"] == counts.fp
    assert network.images[0][0].startswith("Accuracy against the acceptance threshold")
    html = render_html(report_sections(evaluation))
    assert html.count('src="data:image/png;base64,') == 6
    assert "photo &lt;2&gt;.png" not in html  # names are inside the sheets' pixels, never markup


def test_write_evaluation_writes_tables_json_and_figures(evaluation: Evaluation, tmp_path: Path) -> None:
    written = write_evaluation(evaluation, tmp_path)
    names = sorted(str(p.relative_to(tmp_path)) for p in written)
    figures = [
        f"figures/{NETWORK}/{n}"
        for n in (
            "accuracy.png",
            "accuracy.svg",
            "fooling_negatives.png",
            "rates.png",
            "rates.svg",
            "sphere_correct.png",
            "sphere_correct.svg",
            "sphere_score.png",
            "sphere_score.svg",
            "worst_views.png",
        )
    ]
    assert names == sorted(["evaluation.json", "table.csv", "table.json", "table.md", *figures])
    assert all(p.is_file() for p in written)
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["table"] == json.loads((tmp_path / "table.json").read_text())
    assert saved["networks"][0]["bootstrap"]["n_boot"] == 50
    assert "| efficientnet_lite0 |" in (tmp_path / "table.md").read_text()
    assert Image.open(tmp_path / "figures" / NETWORK / "accuracy.png").size[0] > 300

    only = tmp_path / "no_figures"
    assert sorted(p.name for p in write_evaluation(evaluation, only, figures=False)) == sorted(
        ["evaluation.json", "table.csv", "table.json", "table.md"]
    )
    assert not (only / "figures").exists()
    assert [p.name for p in evaluation.save(tmp_path / "save")] == ["table.md", "table.csv", "table.json", "evaluation.json"]


def test_classification_sections(evaluation: Evaluation) -> None:
    views = evaluation.networks[0].views
    (section,) = classification_sections([views], "coffee mug", names=lambda path: f"<{path}>")
    assert isinstance(section, ReportSection)
    assert section.title == "EfficientNet-Lite0 (efficientnet_lite0)"
    result = ClassificationResult.from_predictions(views.predictions, "coffee mug")
    assert section.text == "Model: <mug.obj>\n" + result.summary()
    assert result.target is not None and result.target.text() in section.text.splitlines()
    votes = {row["label"]: row["views"] for row in section.rows}
    assert sum(votes.values()) == N_AZ * N_POLAR and set(votes) <= {"coffee mug", "wok"}
    ((caption, sheet),) = section.images
    assert caption == "Every view with its top-1 label"
    columns = int(np.ceil(np.sqrt(N_AZ * N_POLAR)))
    assert _png_size(sheet) == (columns * THUMB, int(np.ceil(N_AZ * N_POLAR / columns)) * THUMB)
    assert base64.b64encode(sheet).decode() in render_html([section])

    assert display_name("no-longer-registered") == "no-longer-registered"
    (untargeted,) = classification_sections([views], None)
    assert untargeted.text == "Model: mug.obj\n" + ClassificationResult.from_predictions(views.predictions).summary()
    assert "target" not in untargeted.text
