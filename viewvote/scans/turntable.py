"""Turntable geometry: turns about the table axis, screw axes, the axis from motions or camera circles, the upright frame.

Poses are rigid transforms (4, 4), metres: **scan i camera frame -> scan 0 camera frame**, and pair
transforms ``T[target <- source]`` as in Open3D. Everything here is numpy (and scipy for
:func:`search_turn`'s nearest neighbours); the Open3D steps are in :mod:`.register`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import RegistrationError

CostLevel = tuple[
    NDArray[np.float64], NDArray[np.float64] | None, Any, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None
]
"""A source cloud's points and colours, the target's k-d tree, points, normals and colours (:func:`search_turn`)."""


def rotation_about_axis(axis: NDArray[np.float64], point: NDArray[np.float64], angle_deg: float) -> NDArray[np.float64]:
    """Rigid transform (4, 4) rotating by ``angle_deg`` (right-handed) about the line ``point + t * axis``."""
    k = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    a = math.radians(angle_deg)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    r = np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * kx @ kx
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = np.asarray(point, np.float64) - r @ np.asarray(point, np.float64)
    return m


def turntable_poses(
    angles_deg: Sequence[float], axis: NDArray[np.float64], point: NDArray[np.float64]
) -> list[NDArray[np.float64]]:
    """Poses (scan i -> scan 0, 4x4) of scans taken at table angles ``angles_deg`` (counter-clockwise about ``axis``).

    The object turned by ``angle_i - angle_0``; in the fixed camera's frame scan ``i`` is brought back
    by the opposite rotation about the table axis (``axis``, ``point``: camera frame, metres).
    """
    return [rotation_about_axis(axis, point, -(a - angles_deg[0])) for a in angles_deg]


def rotation_angle_deg(rotation: NDArray[np.float64]) -> float:
    """Angle of a rotation matrix (3, 3) (or of a rigid motion's, (4, 4)), degrees in [0, 180], from its trace."""
    cos = (float(np.trace(rotation[:3, :3])) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def screw_axis(transform: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Rotation axis of a rigid motion (4, 4).

    Returns
    -------
    axis : (3,) unit vector (the motion is a right-handed turn by ``angle`` about it)
    point : (3,) the point of the axis nearest to the origin
    angle : float, degrees in [0, 180]
    """
    r, t = transform[:3, :3], transform[:3, 3]
    angle = rotation_angle_deg(r)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if np.linalg.norm(w) < 1e-12:  # no rotation, or a half turn: take the eigenvector of eigenvalue 1
        values, vectors = np.linalg.eigh((r + r.T) / 2)
        w = vectors[:, int(np.argmax(values))]
    axis = w / np.linalg.norm(w)
    point, *_ = np.linalg.lstsq(np.eye(3) - r, t - (t @ axis) * axis, rcond=None)
    point = point - (point @ axis) * axis
    return axis, point, angle


def estimate_table_axis(
    pair_motions: Sequence[NDArray[np.float64]], steps_deg: Sequence[float] | None, tolerance_deg: float = 4.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Table axis (camera frame) from the relative motions of neighbouring scans.

    Parameters
    ----------
    pair_motions : sequence of (4, 4)
        ``T[i <- i+1]`` for neighbouring scans: the pose of the later scan in the earlier one's frame,
        a turn by ``-step`` about the table axis.
    steps_deg : sequence of float or None
        The table step of each pair, degrees; None when unknown (the axis is then oriented so that
        the table turns by a positive angle about it, i.e. ``-w`` for the motions' screw axes ``w``).
    tolerance_deg : float
        Motions whose turn differs more from the step are ignored (a wrong global match).

    Returns
    -------
    axis : (3,) unit, oriented so that the table turns counter-clockwise (by +step) about it
    point : (3,) a point of the axis, metres
    used : int
        How many motions agreed.
    """
    axes, points = [], []
    for k, motion in enumerate(pair_motions):
        w, p, angle = screw_axis(motion)
        if steps_deg is None:
            if angle > 0.5:  # unknown steps: any real turn; the medoid below rejects the odd ones
                axes.append(w)
                points.append(p)
        elif abs(angle - abs(steps_deg[k])) <= tolerance_deg:
            axes.append(-math.copysign(1.0, steps_deg[k]) * w)  # T[i <- i+1] turns by -step about the table axis
            points.append(p)
    if not axes:
        expected = "" if steps_deg is None else f" by the expected step ({', '.join(f'{s:g}' for s in steps_deg[:3])} deg)"
        raise RegistrationError(f"cannot estimate the turntable axis: no pair of neighbouring scans turned{expected}")
    a = np.array(axes)
    reference = a[np.argmin([np.sum(np.arccos(np.clip(a @ x, -1, 1))) for x in a])]  # the medoid direction
    agree = np.degrees(np.arccos(np.clip(a @ reference, -1, 1))) < 5.0
    axis = a[agree].mean(axis=0) * (-1.0 if steps_deg is None else 1.0)
    axis /= np.linalg.norm(axis)
    pts = np.array(points)[agree]
    pts = pts - np.outer(pts @ axis, axis)
    point = np.median(pts, axis=0)
    return axis, point, int(agree.sum())


def fit_table_axis(poses: Sequence[NDArray[np.float64]]) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """Table axis from the camera centres of >= 3 poses (scan -> frame): they lie on a circle about it.

    Returns
    -------
    (axis, centre, relative residual) or None
        ``axis`` is the circle's plane normal (unit, sign not fixed), ``centre`` its centre (metres),
        and the residual the RMS deviation from the circle over its radius. None for fewer than 3
        poses or collinear centres.
    """
    centres = np.array([p[:3, 3] for p in poses])
    if len(centres) < 3:
        return None
    mean = centres.mean(axis=0)
    _, s, vt = np.linalg.svd(centres - mean)
    if s[1] < 1e-9 * max(s[0], 1e-12):
        return None
    normal, e1, e2 = vt[2], vt[0], vt[1]
    xy = np.stack([(centres - mean) @ e1, (centres - mean) @ e2], 1)
    # algebraic circle fit: x^2 + y^2 + D x + E y + F = 0
    a = np.c_[xy, np.ones(len(xy))]
    b = -(xy**2).sum(axis=1)
    (d, e, f), *_ = np.linalg.lstsq(a, b, rcond=None)
    c2 = np.array([-d / 2, -e / 2])
    radius_sq = c2 @ c2 - f
    if not radius_sq > 0:
        return None
    radius = math.sqrt(radius_sq)
    radial = np.linalg.norm(xy - c2, axis=1) - radius
    off_plane = (centres - mean) @ normal
    residual = math.sqrt(float(np.mean(radial**2 + off_plane**2))) / radius
    return normal, mean + c2[0] * e1 + c2[1] * e2, residual


def table_frame(
    poses: Sequence[NDArray[np.float64]],
    points: NDArray[np.float64],
    axis: NDArray[np.float64] | None = None,
    point: NDArray[np.float64] | None = None,
    max_residual: float = 0.05,
    source: str = "given table axis",
) -> tuple[NDArray[np.float64], str]:
    """An upright frame for the fused scans: the transform (4, 4) scan-0 camera frame -> output frame.

    The output frame's +Z is the table axis pointing up (the cameras look down on the object), its
    origin on the axis at the height of the lowest fused point (0.5 % quantile), and its +X points
    horizontally from the axis towards the first camera. The axis is ``axis``/``point`` when given,
    else fitted to the camera centres (:func:`fit_table_axis`) when they lie on a circle; otherwise
    the first camera's up direction (-y) through the points' centroid is used. ``source`` describes a
    given axis in the returned text.

    Returns
    -------
    (transform, how the up axis was found)
    """
    centroid = points.mean(axis=0)
    how = source
    if axis is None:
        fit = fit_table_axis(poses)
        if fit is not None and fit[2] <= max_residual:
            axis, point = fit[0], fit[1]
            how = f"table axis fitted to the camera circle (residual {fit[2]:.3f})"
        else:
            axis, point = np.array([0.0, -1.0, 0.0]), centroid
            how = "first camera's up direction (the cameras do not lie on a circle)"
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    point = np.asarray(point, np.float64)
    cameras = np.array([p[:3, 3] for p in poses])
    if (cameras.mean(axis=0) - centroid) @ axis < 0:  # the cameras look down on the object
        axis = -axis
    height = (points - point) @ axis
    origin = point + float(np.quantile(height, 0.005)) * axis
    x = cameras[0] - origin
    x = x - (x @ axis) * axis
    if np.linalg.norm(x) < 1e-9:  # camera on the axis: any horizontal direction
        x = np.cross(axis, [1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.cross(axis, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(axis, x)
    rotation = np.stack([x, y, axis])  # rows: the output axes in camera-0 coordinates
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = -rotation @ origin
    return m, how


def rotation_deviation_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Angle (degrees) of the rotation between two rigid transforms (4, 4)."""
    return rotation_angle_deg(a[:3, :3].T @ b[:3, :3])


def signed_angle_about(transform: NDArray[np.float64], axis: NDArray[np.float64]) -> float:
    """The turn (degrees, right-handed about ``axis``) of a rigid motion's rotation part, in (-180, 180]."""
    w, _, angle = screw_axis(transform)
    return angle if w @ axis >= 0 else -angle


def _axis_cost(level: CostLevel, transform: NDArray[np.float64], tau: float) -> float:
    """Truncated cost of a candidate ``T[target <- source]``: per source point ``min((r / tau)^2 + (dc / 60)^2, 1)``.

    ``r`` is the point-to-plane distance to the nearest target point (points without one within
    ``tau`` cost 1) and ``dc`` the RGB distance of their colours (0..441; left out without colours).
    """
    points, colors, tree, target_points, target_normals, target_colors = level
    moved = points @ transform[:3, :3].T + transform[:3, 3]
    d, idx = tree.query(moved, k=1, distance_upper_bound=tau)
    ok = np.isfinite(d)
    cost = np.ones(len(moved))
    j = idx[ok]
    e = (np.einsum("ij,ij->i", moved[ok] - target_points[j], target_normals[j]) / tau) ** 2
    if colors is not None and target_colors is not None:
        e = e + np.sum((colors[ok] - target_colors[j]) ** 2, axis=1) / 60.0**2
    cost[ok] = np.minimum(e, 1.0)
    return float(cost.mean())


def _cost_level(source: Any, target: Any, color: bool) -> CostLevel:
    from scipy.spatial import cKDTree

    tp = np.asarray(target.points)
    colors = np.asarray(source.colors) * 255.0 if color and source.has_colors() else None
    target_colors = np.asarray(target.colors) * 255.0 if color and target.has_colors() else None
    return np.asarray(source.points), colors, cKDTree(tp), tp, np.asarray(target.normals), target_colors


def search_turn(
    source: tuple[Any, Any],
    target: tuple[Any, Any],
    axis: NDArray[np.float64],
    point: NDArray[np.float64],
    angle_deg: float,
    search_deg: float,
    voxel: float,
    color: bool = False,
    step_deg: float = 0.5,
) -> NDArray[np.float64]:
    """Best turn about the table axis: ``T[target <- source]`` restricted to rotations about the line (axis, point).

    A grid over ``angle_deg +- search_deg`` (``step_deg`` steps, coarse clouds), then a golden-section
    search over +- ``step_deg`` (fine clouds), minimising :func:`_axis_cost` (geometry, and colour with
    ``color``). One degree of freedom searched exhaustively: with unknown table angles it is a global
    registration that cannot be fooled by a near-symmetric object, and a fallback when a free ICP
    ran away from its turntable prior.
    """
    coarse = _cost_level(source[0], target[0], color)
    grid = angle_deg + np.arange(-search_deg, search_deg + 1e-9, step_deg)
    costs = [_axis_cost(coarse, rotation_about_axis(axis, point, a), 3.0 * voxel) for a in grid]
    best = float(grid[int(np.argmin(costs))])
    fine = _cost_level(source[1], target[1], color)

    def cost(a: float) -> float:
        return _axis_cost(fine, rotation_about_axis(axis, point, a), 1.5 * voxel)

    lo, hi = best - step_deg, best + step_deg
    ratio = (math.sqrt(5) - 1) / 2
    c, d = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
    fc, fd = cost(c), cost(d)
    while hi - lo > 0.01:
        if fc < fd:
            hi, d, fd = d, c, fc
            c = hi - ratio * (hi - lo)
            fc = cost(c)
        else:
            lo, c, fc = c, d, fd
            d = lo + ratio * (hi - lo)
            fd = cost(d)
    return rotation_about_axis(axis, point, (lo + hi) / 2)
