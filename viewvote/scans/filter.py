"""Point filters for registered scans (numpy + scipy KD-trees; no Open3D needed).

Each filter returns a boolean mask (True = keep) so the stages can be counted and combined:

* :func:`statistical_inliers`: points whose mean distance to their ``k`` nearest neighbours is at
  most ``mean + std_ratio * std`` of that statistic over the cloud (Open3D's
  ``remove_statistical_outlier``);
* :func:`radius_inliers`: points with at least ``min_neighbors`` others within ``radius``
  (``remove_radius_outlier``);
* :func:`cross_scan_support` / :func:`consistent_masks`: a point of one scan is kept when at least
  ``min_scans`` *other* scans have a point within ``radius`` of it. Surfaces are seen from several
  table angles, flying pixels and noise specks by one scan only.

:func:`voxel_fuse` averages points (and colours) of all scans in cubic voxels.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError


def statistical_inliers(points: NDArray[np.floating], k: int = 20, std_ratio: float = 2.0) -> NDArray[np.bool_]:
    """Mask (N,) of points whose mean distance to their ``k`` nearest neighbours is not unusually large.

    Parameters
    ----------
    points : (N, 3) float, metres
    k : int
        Neighbours (the point itself excluded).
    std_ratio : float
        Threshold in standard deviations above the mean of the per-point mean distances.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    if k < 1 or not std_ratio > 0:
        raise SettingsError(f"statistical filter needs k >= 1 and std_ratio > 0, got k={k}, std_ratio={std_ratio}")
    if len(pts) <= k:
        return np.ones(len(pts), bool)
    distances, _ = cKDTree(pts).query(pts, k=k + 1)
    mean = distances[:, 1:].mean(axis=1)
    return mean <= mean.mean() + std_ratio * mean.std()


def radius_inliers(points: NDArray[np.floating], radius: float, min_neighbors: int = 4) -> NDArray[np.bool_]:
    """Mask (N,) of points with at least ``min_neighbors`` other points within ``radius`` (metres)."""
    from scipy.spatial import cKDTree

    if not radius > 0:
        raise SettingsError(f"radius filter needs a positive radius, got {radius}")
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return np.zeros(0, bool)
    counts = cKDTree(pts).query_ball_point(pts, radius, return_length=True)
    return np.asarray(counts) - 1 >= min_neighbors


def cross_scan_support(clouds: Sequence[NDArray[np.floating]], radius: float) -> list[NDArray[np.int64]]:
    """For every point of every cloud, the number of *other* clouds with a point within ``radius``.

    Parameters
    ----------
    clouds : sequence of (N_i, 3) arrays
        Registered scans in one frame, metres.
    radius : float
        Metres.

    Returns
    -------
    list of (N_i,) int64
    """
    from scipy.spatial import cKDTree

    if not radius > 0:
        raise SettingsError(f"consistency radius must be positive, got {radius}")
    pts = [np.asarray(c, np.float64) for c in clouds]
    trees = [cKDTree(p) if len(p) else None for p in pts]
    boxes = [(p.min(axis=0) - radius, p.max(axis=0) + radius) if len(p) else None for p in pts]
    support = [np.zeros(len(p), np.int64) for p in pts]
    for i, p in enumerate(pts):
        if not len(p):
            continue
        for j, tree in enumerate(trees):
            box = boxes[j]
            if j == i or tree is None or box is None:
                continue
            lo, hi = box
            inside = np.all((p >= lo) & (p <= hi), axis=1)  # skip the KD-tree for points far from scan j
            if not inside.any():
                continue
            d, _ = tree.query(p[inside], k=1, distance_upper_bound=radius)
            support[i][np.flatnonzero(inside)[np.isfinite(d)]] += 1
    return support


def consistent_masks(clouds: Sequence[NDArray[np.floating]], radius: float, min_scans: int = 1) -> list[NDArray[np.bool_]]:
    """Masks keeping the points confirmed by at least ``min_scans`` other scans within ``radius``."""
    if min_scans < 0:
        raise SettingsError(f"min_scans must be >= 0, got {min_scans}")
    return [s >= min_scans for s in cross_scan_support(clouds, radius)]


def voxel_fuse(
    points: NDArray[np.floating], colors: NDArray[np.uint8], voxel: float, labels: NDArray[np.integer] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.uint8], NDArray[np.int64] | None]:
    """Average points and colours in cubic voxels of side ``voxel`` (metres).

    Parameters
    ----------
    points : (N, 3) float
    colors : (N, 3) uint8
    voxel : float
    labels : (N,) int, optional
        A label per point (e.g. its scan); each voxel gets the label of its member nearest to the
        voxel's mean.

    Returns
    -------
    points (M, 3) float64, colours (M, 3) uint8, labels (M,) int64 or None
    """
    if not voxel > 0:
        raise SettingsError(f"voxel size must be positive, got {voxel}")
    pts = np.asarray(points, np.float64)
    if len(pts) == 0:
        return pts.reshape(0, 3), np.zeros((0, 3), np.uint8), None if labels is None else np.zeros(0, np.int64)
    keys = np.floor((pts - pts.min(axis=0)) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    m = len(counts)

    def mean(values: NDArray) -> NDArray[np.float64]:
        return np.stack([np.bincount(inverse, values[:, j], m) for j in range(values.shape[1])], 1) / counts[:, None]

    fused = mean(pts)
    fused_colors = np.clip(mean(np.asarray(colors, np.float64)[:, :3]).round(), 0, 255).astype(np.uint8)
    fused_labels = None
    if labels is not None:
        distance = np.linalg.norm(pts - fused[inverse], axis=1)
        order = np.lexsort((distance, inverse))  # per voxel, nearest member first
        first = order[np.r_[0, np.flatnonzero(np.diff(inverse[order])) + 1]]
        fused_labels = np.asarray(labels, np.int64)[first]
    return fused, fused_colors, fused_labels
