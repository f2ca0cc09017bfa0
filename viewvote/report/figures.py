"""Figures of an evaluation, as display objects in the style of ``sklearn.metrics.RocCurveDisplay``.

Each display's ``from_...`` classmethod computes what to plot and draws it; ``plot`` draws
(again) into a given or new axes and sets ``figure_`` and ``ax_``; ``save`` writes
``<stem>.png`` and ``<stem>.svg`` atomically. Figures are :class:`matplotlib.figure.Figure`
objects rendered by the Agg and SVG backends, never pyplot's global figure manager, so
nothing leaks between figures.

* :class:`AccuracyCurveDisplay` -- accuracy against the threshold, the maximum marked (the
  paper's Fig. 10).
* :class:`RatesCurveDisplay` -- TPR, FPR, TNR and FNR against the threshold (Fig. 11).
* :class:`ViewSphereHeatmap` -- a per-view value (target score, correctness) on the
  polar x azimuth grid of the view sphere.
* :func:`worst_views_sheet`, :func:`fooling_negatives_sheet` -- contact sheets of the views
  that the network misses most and of the negatives that fool it most.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict, Unpack

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageOps

from .._files import write_atomic
from ..classify.scores import Predictions
from ..errors import SettingsError
from ..evaluate.sweep import BestThreshold, ThresholdSweep, best_threshold
from ..render import contact_sheet

if TYPE_CHECKING:  # matplotlib itself is imported where a figure is drawn: importing viewvote stays light
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

_DPI = 150
_MAX_AZIMUTH_TICKS = 12
# Rates of Fig. 11: (label, ThresholdSweep attribute).
RATES = (("TPR", "tpr"), ("FPR", "fpr"), ("TNR", "tnr"), ("FNR", "fnr"))


class Display(ABC):
    """Shared parts of the displays: axes creation and saving."""

    figure_: Figure
    ax_: Axes

    def _axes(self, ax: Axes | None, figsize: tuple[float, float] = (6.0, 4.0)) -> Axes:
        """Use ``ax`` or a new figure's single axes; set ``figure_`` and ``ax_``."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if ax is None:
            figure = Figure(figsize=figsize, layout="constrained")
            FigureCanvasAgg(figure)
            ax = figure.add_subplot()
        parent = ax.figure
        self.figure_ = parent if isinstance(parent, Figure) else parent.figure  # a subfigure's root figure
        self.ax_ = ax
        return ax

    @abstractmethod
    def plot(self, ax: Axes | None = None) -> Display:
        """Draw into ``ax`` (default: a new figure); returns self."""

    def save(self, path_stem: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write the figure as ``<path_stem>.png`` and ``<path_stem>.svg``, atomically.

        Plots into a new figure first when :meth:`plot` has not run yet.

        Returns
        -------
        (Path, Path)
            The PNG and SVG files.
        """
        if not hasattr(self, "figure_"):
            self.plot()
        stem = Path(path_stem)
        png, svg = stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".svg")
        write_atomic(png, lambda f: self.figure_.savefig(f, format="png", dpi=_DPI))
        write_atomic(svg, lambda f: self.figure_.savefig(f, format="svg", metadata={"Date": None}))
        return png, svg


def _threshold_axes(ax: Axes, thresholds: NDArray[np.float64], ylabel: str, name: str) -> None:
    """Limits, labels and grid shared by the curves against the threshold."""
    from matplotlib.ticker import PercentFormatter

    ax.set_xlim(0.0, max(1.0, float(thresholds.max())))
    ax.set_ylim(0.0, 1.02)
    ax.yaxis.set_major_formatter(PercentFormatter(xmax=1.0))
    ax.set_xlabel("threshold (target score)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if name:
        ax.set_title(name)


class AccuracyCurveDisplay(Display):
    """Accuracy (Eq. 3) against the threshold, the best threshold marked (the paper's Fig. 10).

    Curves are drawn as steps: at a threshold between two swept ones the counts are those of
    the next swept threshold above, exactly so for :func:`~viewvote.evaluate.sweep.sweep_exact`.

    Parameters
    ----------
    thresholds, accuracy : (T,) float64
    best : BestThreshold
    name : str
        Title (network, object).

    Attributes
    ----------
    line_ : Line2D
        The accuracy curve.
    best_marker_ : Line2D
        One point at ``(best.threshold, best.accuracy)``.
    annotation_ : Annotation
        Text with the best threshold and accuracy (in %).
    figure_, ax_ : Figure, Axes
    """

    def __init__(
        self, thresholds: NDArray[np.float64], accuracy: NDArray[np.float64], best: BestThreshold, name: str = ""
    ) -> None:
        self.thresholds, self.accuracy, self.best, self.name = thresholds, accuracy, best, name

    @classmethod
    def from_sweep(
        cls, sweep: ThresholdSweep, best: BestThreshold | None = None, name: str = "", *, ax: Axes | None = None
    ) -> AccuracyCurveDisplay:
        """Plot the accuracy of ``sweep``.

        Parameters
        ----------
        sweep : ThresholdSweep
        best : BestThreshold, optional
            The point to mark; default :func:`~viewvote.evaluate.sweep.best_threshold`.
        name : str
        ax : Axes, optional
            Draw here instead of into a new figure.
        """
        display = cls(sweep.thresholds, sweep.accuracy, best or best_threshold(sweep), name)
        return display.plot(ax)

    def plot(self, ax: Axes | None = None) -> AccuracyCurveDisplay:
        """Draw into ``ax`` (default: a new figure); returns self."""
        ax = self._axes(ax)
        (self.line_,) = ax.plot(self.thresholds, self.accuracy, drawstyle="steps-pre", color="C0", label="accuracy")
        t, acc = self.best.threshold, self.best.accuracy
        (self.best_marker_,) = ax.plot([t], [acc], "o", color="C3", label="maximum")
        right = t > 0.6  # keep the text inside the axes
        self.annotation_ = ax.annotate(
            f"threshold {t:.3f}\naccuracy {acc:.1%}",
            (t, acc),
            xytext=(-14 if right else 14, -34),
            textcoords="offset points",
            ha="right" if right else "left",
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.85},
            arrowprops={"arrowstyle": "->", "color": "C3"},
        )
        _threshold_axes(ax, self.thresholds, "accuracy", self.name)
        return self


class RatesCurveDisplay(Display):
    """TPR, FPR, TNR and FNR (Eqs. 4-7) against the threshold in one axes (the paper's Fig. 11).

    Parameters
    ----------
    thresholds : (T,) float64
    rates : dict of str to (T,) float64
        ``{'TPR': ..., 'FPR': ..., 'TNR': ..., 'FNR': ...}``.
    best : BestThreshold
    name : str

    Attributes
    ----------
    lines_ : dict of str to Line2D
        One curve per rate, keyed as ``rates``.
    best_line_ : Line2D
        Vertical line at ``best.threshold``.
    figure_, ax_ : Figure, Axes
    """

    def __init__(
        self, thresholds: NDArray[np.float64], rates: dict[str, NDArray[np.float64]], best: BestThreshold, name: str = ""
    ) -> None:
        self.thresholds, self.rates, self.best, self.name = thresholds, rates, best, name

    @classmethod
    def from_sweep(
        cls, sweep: ThresholdSweep, best: BestThreshold | None = None, name: str = "", *, ax: Axes | None = None
    ) -> RatesCurveDisplay:
        """Plot the four rates of ``sweep``; ``best`` defaults to :func:`~viewvote.evaluate.sweep.best_threshold`."""
        rates = {label: getattr(sweep, attr) for label, attr in RATES}
        return cls(sweep.thresholds, rates, best or best_threshold(sweep), name).plot(ax)

    def plot(self, ax: Axes | None = None) -> RatesCurveDisplay:
        """Draw into ``ax`` (default: a new figure); returns self."""
        ax = self._axes(ax)
        self.lines_ = {
            label: ax.plot(self.thresholds, y, drawstyle="steps-pre", label=label)[0] for label, y in self.rates.items()
        }
        self.best_line_ = ax.axvline(
            self.best.threshold, color="0.3", linestyle="--", label=f"best threshold {self.best.threshold:.3f}"
        )
        _threshold_axes(ax, self.thresholds, "rate", self.name)
        ax.legend(loc="best")
        return self


def _degree_labels(angles: NDArray[np.float64]) -> list[str]:
    return [f"{a:g}\N{DEGREE SIGN}" for a in angles]


class HeatmapStyle(TypedDict, total=False):
    """The display options of :class:`ViewSphereHeatmap` (see its parameters)."""

    title: str
    vmin: float
    vmax: float
    cmap: str


class ViewSphereHeatmap(Display):
    """A per-view value on the view sphere's polar x azimuth grid.

    Parameters
    ----------
    grid : (P, A) float64
        ``grid[p, a]``: the value of the view at polar angle ``polars[p]`` and azimuth
        ``azimuths[a]``; NaN where there is no view (drawn grey).
    azimuths : (A,) float64
        Degrees, one per column.
    polars : (P,) float64
        Degrees, one per row; the first row is drawn on top.
    title : str
    vmin, vmax : float
        Colour range.
    cmap : str
        Matplotlib colour map.

    Attributes
    ----------
    image_ : AxesImage
        Its array is ``grid`` (masked where NaN).
    colorbar_ : Colorbar
    figure_, ax_ : Figure, Axes
    """

    def __init__(
        self,
        grid: NDArray[np.float64],
        azimuths: NDArray[np.float64],
        polars: NDArray[np.float64],
        title: str = "",
        vmin: float = 0.0,
        vmax: float = 1.0,
        cmap: str = "viridis",
    ) -> None:
        self.grid, self.azimuths, self.polars = grid, azimuths, polars
        self.title, self.vmin, self.vmax, self.cmap = title, vmin, vmax, cmap

    @classmethod
    def from_predictions(
        cls,
        azimuth_index: ArrayLike,
        polar_index: ArrayLike,
        values: ArrayLike,
        azimuths: ArrayLike,
        polars: ArrayLike,
        title: str = "",
        vmin: float = 0.0,
        vmax: float = 1.0,
        cmap: str = "viridis",
        *,
        ax: Axes | None = None,
    ) -> ViewSphereHeatmap:
        """Place one value per view on the grid and plot it.

        Parameters
        ----------
        azimuth_index, polar_index : (N,) int
            Grid coordinates of each view (as :class:`~viewvote.views.View` has them).
        values : (N,) float
            E.g. the target score or the correctness (0/1) of each view.
        azimuths : (A,) float
            Degrees of each azimuth index.
        polars : (P,) float
            Degrees of each polar index.
        title : str
        vmin, vmax : float
        cmap : str
        ax : Axes, optional

        Raises
        ------
        SettingsError
            Arrays of different lengths, indices outside the grid, or two views in one cell.
        """
        az, po = np.asarray(azimuths, np.float64), np.asarray(polars, np.float64)
        grid = _grid_of(np.asarray(polar_index), np.asarray(azimuth_index), np.asarray(values, np.float64), (po.size, az.size))
        return cls(grid, az, po, title, vmin, vmax, cmap).plot(ax)

    @classmethod
    def from_scores(
        cls, predictions: Predictions, values: ArrayLike, *, ax: Axes | None = None, **style: Unpack[HeatmapStyle]
    ) -> ViewSphereHeatmap:
        """Plot ``values`` (N,) of the views in ``predictions``, on the grid of their angles.

        The columns are the sorted distinct azimuths of ``predictions``, the rows its sorted
        distinct polar angles. ``style`` takes ``title``, ``vmin``, ``vmax`` and ``cmap``, as
        :meth:`from_predictions` does.

        Raises
        ------
        SettingsError
            Some prediction is not of a view (NaN angles), or two views share both angles.
        """
        if np.isnan(predictions.azimuth).any() or np.isnan(predictions.polar).any():
            raise SettingsError("the predictions hold images that are not views (no view angles)")
        azimuths, azimuth_index = np.unique(predictions.azimuth, return_inverse=True)
        polars, polar_index = np.unique(predictions.polar, return_inverse=True)
        return cls.from_predictions(azimuth_index, polar_index, values, azimuths, polars, ax=ax, **style)

    def plot(self, ax: Axes | None = None) -> ViewSphereHeatmap:
        """Draw into ``ax`` (default: a new figure); returns self."""
        from matplotlib import colormaps

        ax = self._axes(ax, figsize=(10.0, 3.0))
        cmap = colormaps[self.cmap].with_extremes(bad="0.85")
        self.image_ = ax.imshow(
            np.ma.masked_invalid(self.grid),
            cmap=cmap,
            vmin=self.vmin,
            vmax=self.vmax,
            aspect="auto",
            interpolation="nearest",
            origin="upper",
        )
        self.colorbar_ = self.figure_.colorbar(self.image_, ax=ax)
        step = max(1, int(np.ceil(self.azimuths.size / _MAX_AZIMUTH_TICKS)))
        columns = np.arange(0, self.azimuths.size, step)
        ax.set_xticks(columns, _degree_labels(self.azimuths[columns]))
        ax.set_yticks(np.arange(self.polars.size), _degree_labels(self.polars))
        ax.set_xlabel("azimuth")
        ax.set_ylabel("polar angle")
        if self.title:
            ax.set_title(self.title)
        return self


def _grid_of(
    rows: NDArray[np.integer], columns: NDArray[np.integer], values: NDArray[np.float64], shape: tuple[int, int]
) -> NDArray[np.float64]:
    """(P, A) float64 grid with ``values`` (N,) at ``(rows, columns)`` (N,); NaN elsewhere."""
    if not rows.shape == columns.shape == values.shape or rows.ndim != 1:
        raise SettingsError(
            f"indices and values must be 1-D of one length, got shapes {rows.shape}, {columns.shape}, {values.shape}"
        )
    if rows.size and (rows.min() < 0 or rows.max() >= shape[0] or columns.min() < 0 or columns.max() >= shape[1]):
        raise SettingsError(f"view indices outside the {shape[0]} x {shape[1]} polar x azimuth grid")
    cells = rows.astype(np.int64) * shape[1] + columns
    if np.unique(cells).size != cells.size:
        raise SettingsError("two views fall into one cell of the polar x azimuth grid")
    grid = np.full(shape, np.nan)
    grid[rows, columns] = values
    return grid


def _square_tile(image: NDArray[np.uint8], side: int) -> NDArray[np.uint8]:
    """The central square of ``image`` (H, W, 3), resized to (side, side, 3) uint8."""
    return np.asarray(ImageOps.fit(Image.fromarray(np.ascontiguousarray(image)), (side, side), Image.Resampling.LANCZOS))


def _ranked(
    scores: ArrayLike, names: Sequence[str], n_items: int, k: int, highest: bool, what: tuple[str, str]
) -> tuple[NDArray[np.int64], list[str]]:
    """Indices (k,) of the ``k`` lowest (or highest) ``scores`` (N,), in that order, and their captions.

    Ties keep the input order; a caption is ``"<score> <name>"``. ``what`` names a name and an
    item in errors, e.g. ``("label", "view")``.
    """
    s = np.asarray(scores, np.float64)
    if len(names) != n_items:
        raise SettingsError(f"need one {what[0]} per {what[1]}: {n_items} images, {len(names)} {what[0]}s")
    if s.shape != (n_items,):
        raise SettingsError(f"need one score per image: {n_items} images, scores of shape {s.shape}")
    if k < 1:
        raise SettingsError(f"k must be at least 1, got {k}")
    order = np.argsort(-s if highest else s, kind="stable")[:k]
    return order, [f"{s[i]:.3g} {names[i]}" for i in order]


def worst_views_sheet(
    images: NDArray[np.uint8], scores: ArrayLike, labels: Sequence[str], k: int = 24, tile: int | None = None
) -> NDArray[np.uint8]:
    """Contact sheet of the ``k`` views with the lowest target score, lowest first.

    Parameters
    ----------
    images : (N, H, W, 3) uint8
        The rendered views.
    scores : (N,) float
        Target score of each view.
    labels : sequence of N str
        Top-1 class of each view.
    k : int
        Views shown (all when fewer).
    tile : int, optional
        Downscale each tile to this height, pixels.

    Returns
    -------
    (rows * h, columns * w, 3) uint8
        Tiles in row-major order, captioned ``"<score> <top-1 label>"``.
    """
    order, captions = _ranked(scores, labels, len(images), k, highest=False, what=("label", "view"))
    return contact_sheet(np.asarray(images)[order], labels=captions, tile=tile)


def fooling_negatives_sheet(
    images: Sequence[NDArray[np.uint8]], scores: ArrayLike, names: Sequence[str], k: int = 24, tile: int = 160
) -> NDArray[np.uint8]:
    """Contact sheet of the ``k`` negatives with the highest target score, highest first.

    Parameters
    ----------
    images : sequence of N (H_i, W_i, 3) uint8
        Negative images of any size; each tile shows the central square (about what the
        network's centre crop sees).
    scores, names : (N,) float and sequence of N str
        Target score and name (e.g. the file name) of each negative.
    k, tile : int
        Negatives shown (all when fewer), and the side of the square tiles in pixels.

    Returns
    -------
    (rows * tile, columns * tile, 3) uint8
        Tiles in row-major order, captioned ``"<score> <name>"``.
    """
    order, captions = _ranked(scores, names, len(images), k, highest=True, what=("name", "negative"))
    return contact_sheet(np.stack([_square_tile(images[i], tile) for i in order]), labels=captions)
