"""The order in which a moving camera visits a sphere's views, so that every prefix spreads over the sphere.

:func:`view_order` is the path of :func:`~viewvote.pipeline.until_confident.classify_until_confident`:
the stopping rules of :mod:`viewvote.aggregate.stopping` treat the views seen so far as a sample
of the sphere, which a spread prefix is and a ring-by-ring one is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError
from ..views import View, camera_up, spherical_direction

VIEW_ORDERS = ("spread", "passes", "sphere")
"""Orders of visiting the views: each prefix spread over the sphere, the same in passes along short tours, or the sphere's own."""

START_POLAR = 60.0
"""Polar angle of the default first view, degrees: a three-quarter view from above, azimuth 0."""

SPREAD_POOL = 512
"""Views :func:`view_order` places as a representative sample (greedy k-median, O(N^2) each): every view of a
sphere this size or smaller, an even subsample of a larger one."""

FARTHEST_LIMIT = 1024
"""Views :func:`view_order` places one by one (the later ones farthest point, O(N) each); the rest follow by distance."""

FIRST_PASS = 8
"""Views of the first pass of the ``'passes'`` order; each later pass doubles the views visited."""

TIE_SEED = 20240612
"""Seed of the fixed pseudo-random priority that breaks the ties of the k-median order."""


def _poses(views: Sequence[View]) -> NDArray[np.float64]:
    """(N, 6) viewing direction and up vector: the 60 rotated copies of a pole view are distinct poses."""
    return np.array([np.concatenate([v.direction, v.up]) for v in views], np.float64).reshape(len(views), 6)


def _distances(poses: NDArray[np.float64], to: NDArray[np.float64]) -> NDArray[np.float64]:
    """(len(poses), len(to)) chordal pose distances, rounded so that the ties of a symmetric grid go to the lower index."""
    squared = (poses**2).sum(axis=1)[:, None] + (to**2).sum(axis=1)[None, :] - 2.0 * poses @ to.T
    return np.asarray(np.round(np.sqrt(np.maximum(squared, 0.0)), 9))


def _priority(n: int) -> NDArray[np.int64]:
    return np.random.default_rng(TIE_SEED).permutation(n)


def _best(score: NDArray[np.float64], priority: NDArray[np.int64]) -> int:
    """The position of the highest score; among ties the one of highest priority."""
    best = np.flatnonzero(score == score.max())
    return int(best[priority[best].argmax()])


def _medians(poses: NDArray[np.float64], start: int, count: int) -> list[int]:
    """Greedy k-median: after ``start``, each next pose the one that most lowers the mean distance of all to the chosen.

    Among equally good poses (a symmetric grid has many: once every ring is sampled evenly, any
    gap is as good as any other) a fixed pseudo-random priority decides, so that ties are drawn
    from all over the sphere rather than filling one region (one ring) after another.
    """
    distance = _distances(poses, poses)
    priority = _priority(len(poses))
    order, nearest = [start], distance[start].copy()
    for _ in range(count - 1):
        cost = np.round(np.minimum(distance, nearest[None, :]).sum(axis=1), 6)
        cost[order] = np.inf
        order.append(_best(-cost, priority))
        nearest = np.minimum(nearest, distance[order[-1]])
    return order


def view_order(views: Sequence[View], method: str = "spread", start: int | None = None) -> list[int]:
    """The order in which a moving camera visits ``views`` so that every prefix spreads over the sphere.

    Views are compared as camera poses: the chordal distance of their viewing directions and up
    vectors together. On the paper's grid each polar ring then spans the same length, so the
    rotated copies of the pole views count as the grid's vote counts them.

    Parameters
    ----------
    views : sequence of View
        E.g. ``ViewSphere().views()``.
    method : {'spread', 'passes', 'sphere'}
        ``'spread'``: greedy k-median, each next view the one that brings every view of the sphere
        closest, on average, to a visited one, ties broken by a fixed pseudo-random priority; so
        each prefix is a representative, stratified sample (on the paper's grid 3 views of each
        ring after 21, 12 after 84, 20-23 after 150). A sphere of more than :data:`SPREAD_POOL`
        views: so for an even subsample of that many, then each next the farthest from all
        visited up to :data:`FARTHEST_LIMIT`, then the rest by their distance to those. (Plain
        farthest point favours the sphere's extremes: 8 of its first 14 views look at a pole.)
        ``'passes'``: the same views in passes of 8, 8, 16, 32, ... (each pass doubles the views
        visited and fills in between them), each along a nearest-neighbour tour: the camera
        travels about a sixth as far, but within a pass the views lean toward the part of the
        sphere the tour has reached, which the stopping rule's assumption does not like.
        ``'sphere'``: the given order (ring by ring: not for early stopping).
    start : int, optional
        Position of the first view (default: the view nearest a three-quarter view from above,
        polar :data:`START_POLAR`, azimuth 0).

    Returns
    -------
    list of int
        A permutation of ``range(len(views))``; the same views give the same order.
    """
    if method not in VIEW_ORDERS:
        raise SettingsError(f"view order must be one of {', '.join(VIEW_ORDERS)}, got {method!r}")
    n = len(views)
    if method == "sphere" or n <= 1:
        return list(range(n))
    poses = _poses(views)
    if start is None:
        home = np.concatenate([spherical_direction(0.0, START_POLAR), camera_up(0.0, START_POLAR)])
        start = int(_distances(poses, home[None, :])[:, 0].argmin())
    if not 0 <= start < n:
        raise SettingsError(f"start view {start} is not one of the {n} views")
    pool = np.unique(np.concatenate([[start], np.linspace(0, n - 1, min(n, SPREAD_POOL)).round().astype(np.int64)]))
    picked = _medians(poses[pool], int(np.searchsorted(pool, start)), len(pool))
    order = [int(pool[i]) for i in picked]
    nearest = _distances(poses, poses[order]).min(axis=1)
    nearest[order] = -1.0
    priority = _priority(n)
    while len(order) < min(n, FARTHEST_LIMIT):
        order.append(_best(nearest, priority))
        nearest = np.minimum(nearest, _distances(poses, poses[order[-1:]])[:, 0])  # the visited ones stay at -1
        nearest[order[-1]] = -1.0
    left = np.flatnonzero(nearest >= 0)
    order += [int(i) for i in left[np.lexsort((-priority[left], -nearest[left]))]]
    return _tours(order, poses) if method == "passes" else order


def _tours(order: list[int], poses: NDArray[np.float64]) -> list[int]:
    """``order`` cut into passes of 8, 8, 16, 32, ... views, each visited along a nearest-neighbour tour."""
    out = order[:1]
    begin, end = 1, min(FIRST_PASS, len(order))
    while begin < len(order):
        todo = list(order[begin:end])
        if len(todo) > FARTHEST_LIMIT:  # too long for a tour: the fill-in order as it is
            out += todo
            todo = []
        while todo:
            distance = _distances(poses[todo], poses[out[-1:]])[:, 0]
            out.append(todo.pop(int(distance.argmin())))
        begin, end = end, min(2 * end, len(order))
    return out
