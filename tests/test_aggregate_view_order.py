"""The order a moving camera visits the views in: a permutation, deterministic, every prefix spread over the sphere."""

from __future__ import annotations

import math

import numpy as np
import pytest

from viewvote import ViewSphere
from viewvote.aggregate.view_order import view_order
from viewvote.errors import SettingsError


def _directions(views, order):
    return np.array([views[i].direction for i in order])


def min_angle(directions: np.ndarray) -> float:
    cos = directions @ directions.T
    np.fill_diagonal(cos, -1)
    return math.degrees(math.acos(min(1.0, cos.max())))


def covering_radius(views, order) -> float:
    """The largest angle from any view of the sphere to the nearest visited one, degrees."""
    cos = np.clip(_directions(views, range(len(views))) @ _directions(views, order).T, -1, 1)
    return float(np.degrees(np.arccos(cos.max(axis=1))).max())


@pytest.mark.parametrize(
    "sphere", [ViewSphere(), ViewSphere(layout="fibonacci", n_views=300), ViewSphere(azimuth_step=60, max_polar=90)]
)
@pytest.mark.parametrize("method", ["spread", "passes", "sphere"])
def test_view_order_is_a_deterministic_permutation(sphere, method):
    views = sphere.views()
    order = view_order(views, method)
    assert sorted(order) == list(range(len(views)))
    assert view_order(views, method) == order


def test_spread_order_spreads_every_prefix_over_the_sphere():
    views = ViewSphere().views()  # the paper's grid, ring by ring
    order, grid = view_order(views), list(range(420))
    assert (views[order[0]].polar, views[order[0]].azimuth) == (60, 0)  # a three-quarter view from above
    assert min_angle(_directions(views, order[:12])) >= 25 > min_angle(_directions(views, grid[:12])) == 0
    assert covering_radius(views, order[:42]) < 40 < 180 == covering_radius(views, grid[:42])
    rings = np.array([v.polar_index for v in views])
    for k in (21, 42, 84):  # a representative sample: about as many views of each ring as the grid has (60 each)
        assert np.abs(np.bincount(rings[order[:k]], minlength=7) - k // 7).max() <= 1
    for k in (150, 250, 350):
        counts = np.bincount(rings[order[:k]], minlength=7)
        assert counts.max() - counts.min() <= 0.1 * k
    assert view_order(views, start=5)[0] == 5
    with pytest.raises(SettingsError):
        view_order(views, "spiral")


def test_passes_visit_the_spread_views_along_shorter_tours():
    views = ViewSphere().views()
    spread, passes = view_order(views, "spread"), view_order(views, "passes")
    for k in (8, 16, 32, 64, 128, 256):  # each pass ends with the same views visited
        assert set(passes[:k]) == set(spread[:k])

    def travel(order):
        d = _directions(views, order)
        return float(np.degrees(np.arccos(np.clip((d[1:] * d[:-1]).sum(axis=1), -1, 1))).sum())

    assert travel(passes) < travel(spread) / 3
