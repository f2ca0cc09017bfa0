"""Figures: Figs. 10 and 11 from real sweeps, the view-sphere heatmap, worst-view and fooling-negative sheets."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from viewvote import Predictions, ViewSphere
from viewvote.evaluate.sweep import ThresholdSweep, best_threshold, sweep_exact, sweep_grid
from viewvote.report.figures import (
    AccuracyCurveDisplay,
    RatesCurveDisplay,
    ViewSphereHeatmap,
    fooling_negatives_sheet,
    worst_views_sheet,
)


@pytest.fixture(scope="module")
def sweep() -> ThresholdSweep:
    rng = np.random.default_rng(7)
    return sweep_exact(rng.beta(4, 2, 420), rng.beta(2, 4, 120))


def _colours(n: int) -> list[tuple[int, int, int]]:
    """``n`` distinct saturated colours, none of them white or black."""
    return [(20 + 23 * i, 230 - 19 * i, (60 + 97 * i) % 200 + 20) for i in range(n)]


def _solid(colour: tuple[int, int, int], height: int, width: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(colour, np.uint8), (height, width, 3)).copy()


def _tile_colours(sheet: np.ndarray, side_h: int, side_w: int, count: int, columns: int) -> list[tuple[int, ...]]:
    """Colour of each tile, sampled in its lower half (below the caption)."""
    out = []
    for i in range(count):
        y, x = (i // columns) * side_h, (i % columns) * side_w
        out.append(tuple(int(c) for c in sheet[y + 3 * side_h // 4, x + side_w // 2]))
    return out


# ---------------------------------------------------------------------------
# Fig. 10 and Fig. 11
# ---------------------------------------------------------------------------


def test_accuracy_curve_marks_the_maximum(sweep):
    best = best_threshold(sweep)
    display = AccuracyCurveDisplay.from_sweep(sweep, name="lite0 / mug")
    np.testing.assert_array_equal(display.line_.get_xdata(), sweep.thresholds)
    np.testing.assert_array_equal(display.line_.get_ydata(), sweep.accuracy)
    np.testing.assert_array_equal(display.best_marker_.get_xdata(), [best.threshold])
    np.testing.assert_array_equal(display.best_marker_.get_ydata(), [best.accuracy])
    assert best.accuracy == sweep.accuracy.max() and 0.0 < best.threshold < 1.0
    assert f"{best.accuracy:.1%}" in display.annotation_.get_text()
    assert f"{best.threshold:.3f}" in display.annotation_.get_text()
    assert display.ax_.get_title() == "lite0 / mug" and display.ax_.figure is display.figure_


def test_accuracy_curve_marks_a_given_point_on_a_given_axes(sweep):
    grid = sweep_grid(np.asarray([0.9, 0.8, 0.3]), np.asarray([0.1, 0.5]))
    given = best_threshold(grid)
    figure = Figure()
    ax = figure.add_subplot()
    display = AccuracyCurveDisplay.from_sweep(sweep, best=given, ax=ax)
    assert display.ax_ is ax and display.figure_ is figure
    np.testing.assert_array_equal(display.best_marker_.get_xdata(), [given.threshold])


def test_rates_curves_hold_the_sweep(sweep):
    best = best_threshold(sweep)
    display = RatesCurveDisplay.from_sweep(sweep)
    assert list(display.lines_) == ["TPR", "FPR", "TNR", "FNR"]
    for label, line in display.lines_.items():
        np.testing.assert_array_equal(line.get_xdata(), sweep.thresholds)
        np.testing.assert_array_equal(line.get_ydata(), getattr(sweep, label.lower()))
    np.testing.assert_array_equal(display.best_line_.get_xdata(), [best.threshold, best.threshold])
    legend = [t.get_text() for t in display.ax_.get_legend().get_texts()]
    assert legend[:4] == ["TPR", "FPR", "TNR", "FNR"]


def test_save_writes_png_and_svg(tmp_path, sweep):
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    display = RatesCurveDisplay.from_sweep(sweep, name="rates")
    png, svg = display.save(tmp_path / "out" / "fig11.lite0")
    assert (png.name, svg.name) == ("fig11.lite0.png", "fig11.lite0.svg")
    with Image.open(png) as im:
        assert im.format == "PNG" and im.width > 300
        im.verify()
    text = svg.read_text(encoding="utf-8")
    assert text.startswith("<?xml") and "<svg" in text
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["fig11.lite0.png", "fig11.lite0.svg"]
    assert plt.get_fignums() == before  # no figure left in pyplot's global state


# ---------------------------------------------------------------------------
# view-sphere heatmap
# ---------------------------------------------------------------------------


def test_heatmap_puts_each_view_in_its_cell():
    sphere = ViewSphere()
    views = [v for v in sphere.views() if (v.polar_index, v.azimuth_index) != (2, 5)]  # one cell left empty
    values = np.array([1000 * v.polar_index + v.azimuth_index for v in views], float)
    display = ViewSphereHeatmap.from_predictions(
        [v.azimuth_index for v in views],
        [v.polar_index for v in views],
        values,
        sphere.azimuths,
        sphere.polars,
        vmin=0,
        vmax=7000,
    )
    grid = display.image_.get_array()
    assert grid.shape == (7, 60)
    assert grid[0, 0] == 0 and grid[1, 59] == 1059 and grid[6, 17] == 6017 and grid[2, 6] == 2006
    assert grid.mask[2, 5] and grid.mask.sum() == 1
    assert [t.get_text() for t in display.ax_.get_yticklabels()] == ["0°", "30°", "60°", "90°", "120°", "150°", "180°"]
    assert [t.get_text() for t in display.ax_.get_xticklabels()][:2] == ["0°", "30°"]
    assert display.colorbar_.mappable is display.image_


def test_heatmap_from_predictions_uses_their_angles():
    views = ViewSphere(azimuth_step=90).views()  # 4 azimuths x 7 polars
    order = np.random.default_rng(3).permutation(len(views))
    shuffled = [views[i] for i in order]
    n = len(shuffled)
    preds = Predictions(
        np.full((n, 2), 0.5, np.float32),
        ("a", "b"),
        "net",
        azimuth=np.array([v.azimuth for v in shuffled]),
        polar=np.array([v.polar for v in shuffled]),
        azimuth_index=np.zeros(n, np.int64),
        polar_index=np.zeros(n, np.int64),
    )
    values = np.array([v.polar / 180 * 0.5 + v.azimuth / 360 * 0.1 for v in shuffled])
    grid = ViewSphereHeatmap.from_scores(preds, values).image_.get_array()
    assert grid.shape == (7, 4) and not grid.mask.any()
    np.testing.assert_allclose(grid[3, 1], 90 / 180 * 0.5 + 90 / 360 * 0.1)
    np.testing.assert_allclose(grid[6, 3], 0.5 + 270 / 360 * 0.1)


def test_heatmap_rejects_photos_and_clashing_cells():
    photos = Predictions(
        np.full((2, 2), 0.5, np.float32),
        ("a", "b"),
        "net",
        azimuth=np.full(2, np.nan),
        polar=np.full(2, np.nan),
        azimuth_index=np.full(2, -1),
        polar_index=np.full(2, -1),
    )
    with pytest.raises(ValueError, match="not views"):
        ViewSphereHeatmap.from_scores(photos, [0.1, 0.2])
    with pytest.raises(ValueError, match="one cell"):
        ViewSphereHeatmap.from_predictions([0, 0], [1, 1], [0.1, 0.2], [0, 90], [0, 90])
    with pytest.raises(ValueError, match="outside"):
        ViewSphereHeatmap.from_predictions([2], [0], [0.1], [0, 90], [0, 90])


# ---------------------------------------------------------------------------
# contact sheets
# ---------------------------------------------------------------------------


def test_worst_views_sheet_shows_the_lowest_scores_lowest_first():
    colours = _colours(10)
    images = np.stack([_solid(c, 64, 64) for c in colours])
    scores = np.array([0.9, 0.05, 0.7, 0.3, 0.01, 0.8, 0.2, 0.6, 0.4, 0.99])
    labels = [f"class{i}" for i in range(10)]
    sheet = worst_views_sheet(images, scores, labels, k=4)
    assert sheet.shape == (128, 128, 3)
    assert _tile_colours(sheet, 64, 64, 4, columns=2) == [colours[i] for i in (4, 1, 6, 3)]
    caption = sheet[:14, :64]
    assert (caption.sum(axis=2) < 100).any()  # black caption text on the first tile
    assert worst_views_sheet(images, scores, labels, k=50).shape == (3 * 64, 4 * 64, 3)  # all 10, in 3 rows of 4


def test_fooling_negatives_sheet_shows_the_highest_scores_as_square_tiles():
    colours = _colours(5)
    sizes = [(40, 80), (100, 50), (64, 64), (30, 90), (120, 120)]
    images = [_solid(c, h, w) for c, (h, w) in zip(colours, sizes, strict=True)]
    striped = np.concatenate(
        [_solid((255, 0, 0), 30, 30), _solid((0, 200, 0), 30, 30), _solid((0, 0, 255), 30, 30)], axis=1
    )  # wide: red | green | blue
    images.append(striped)
    scores = [0.2, 0.7, 0.1, 0.4, 0.05, 0.9]
    sheet = fooling_negatives_sheet(images, scores, [f"n{i}.jpg" for i in range(6)], k=3, tile=48)
    assert sheet.shape == (96, 96, 3)
    assert _tile_colours(sheet, 48, 48, 3, columns=2) == [(0, 200, 0), colours[1], colours[3]]
    first = sheet[24:48, :48].astype(int)  # the first tile below its caption
    assert (np.abs(first[:, 6:-6] - [0, 200, 0]).max(axis=2) <= 2).all()  # the central square ...
    assert first[..., 0].max() < 64 and first[..., 2].max() < 64  # ... not the squashed red | green | blue
    assert (sheet[64:, 48:] == 255).all()  # the unused fourth tile stays white (below the captions)


def test_sheets_reject_mismatched_inputs():
    images = np.zeros((3, 8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="one score"):
        worst_views_sheet(images, [0.1, 0.2], ["a", "b", "c"])
    with pytest.raises(ValueError, match="one label"):
        worst_views_sheet(images, [0.1, 0.2, 0.3], ["a"])
    with pytest.raises(ValueError, match="one name"):
        fooling_negatives_sheet(list(images), [0.1, 0.2, 0.3], ["a"])
