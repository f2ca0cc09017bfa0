"""What a robot needs to pick an object: its box standing on the support, and an approach.

The box is *upright*: one axis along the support normal (a box standing on the table, as a
gripper coming from above sees it), the other two those of the smallest-area rectangle around the
object's footprint (:func:`min_area_rectangle`, rotating calipers over the convex hull: the best
rectangle has a side on a hull edge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def min_area_rectangle(points2d: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The smallest-area rectangle enclosing 2D points (N >= 1, 2).

    Returns
    -------
    centre : (2,) float64
    axes : (2, 2) float64
        Columns: the unit directions of the long and the short side (right-handed).
    size : (2,) float64
        Side lengths along ``axes``, long first (same units as the points).
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(points2d, np.float64)
    try:
        hull = pts[ConvexHull(pts).vertices]
    except (QhullError, ValueError):  # collinear or too few points
        hull = pts
    edges = np.roll(hull, -1, axis=0) - hull
    lengths = np.linalg.norm(edges, axis=1)
    directions = edges[lengths > 0] / lengths[lengths > 0, None] if (lengths > 0).any() else np.array([[1.0, 0.0]])
    best: tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None
    for u in directions:
        axes = np.stack([u, [-u[1], u[0]]], axis=1)
        local = hull @ axes
        lo, hi = local.min(axis=0), local.max(axis=0)
        area = float(np.prod(hi - lo))
        if best is None or area < best[0] - 1e-15:
            best = (area, axes, lo, hi)
    assert best is not None
    _, axes, lo, hi = best
    size = hi - lo
    centre = axes @ ((lo + hi) / 2)
    if size[1] > size[0]:  # long side first, keep right-handed
        axes = np.stack([axes[:, 1], -axes[:, 0]], axis=1)
        size = size[::-1]
    return centre, axes, np.asarray(size, np.float64)


@dataclass(frozen=True)
class UprightBox:
    """A box standing on the support.

    Attributes
    ----------
    centre : (3,) float64
        Metres.
    axes : (3, 3) float64
        Columns: the long and short horizontal sides and the support normal (right-handed).
    size : (3,) float64
        Side lengths along ``axes``, metres.
    """

    centre: NDArray[np.float64]
    axes: NDArray[np.float64]
    size: NDArray[np.float64]

    def corners(self) -> NDArray[np.float64]:
        """The 8 corners (8, 3), metres."""
        signs = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
        return np.asarray(self.centre + (signs * self.size) @ self.axes.T, np.float64)

    def moved(self, transform: NDArray[np.float64]) -> UprightBox:
        """The box under a rigid transform (4, 4)."""
        return UprightBox(transform[:3, :3] @ self.centre + transform[:3, 3], transform[:3, :3] @ self.axes, self.size.copy())

    def to_dict(self) -> dict[str, object]:
        return {
            "centre": [float(x) for x in self.centre],
            "axes": [[float(x) for x in col] for col in self.axes.T],
            "size": [float(x) for x in self.size],
        }


def upright_box(points: NDArray[np.floating]) -> UprightBox:
    """The upright box of points (N, 3) given in the support frame (+Z = the support normal, z = 0 on the support).

    The box reaches from the support (z = 0, or the lowest point when that is below) to the highest point.
    """
    pts = np.asarray(points, np.float64)
    centre2, axes2, size2 = min_area_rectangle(pts[:, :2])
    low, high = min(0.0, float(pts[:, 2].min())), float(pts[:, 2].max())
    axes = np.zeros((3, 3))
    axes[:2, :2] = axes2
    axes[2, 2] = 1.0
    return UprightBox(np.array([centre2[0], centre2[1], (low + high) / 2]), axes, np.array([size2[0], size2[1], high - low]))


def approach(box: UprightBox) -> dict[str, object]:
    """A top-down approach to a box (input frame): move along -normal onto its top, close across its short side.

    Returns
    -------
    dict
        ``direction`` (unit, the gripper's motion), ``point`` (the centre of the box's top, metres),
        ``grasp_axis`` (unit, the short horizontal side: the fingers close along it), ``grasp_width``
        (metres), ``long_axis`` (unit).
    """
    up = box.axes[:, 2]
    top = box.centre + 0.5 * box.size[2] * up
    return {
        "direction": [float(x) for x in -up],
        "point": [float(x) for x in top],
        "grasp_axis": [float(x) for x in box.axes[:, 1]],
        "grasp_width": float(box.size[1]),
        "long_axis": [float(x) for x in box.axes[:, 0]],
    }
