"""Close the unseen bottom of a turntable reconstruction on the table plane (numpy + scipy).

An object on a turntable stands on the table: no scan sees its bottom, and the table cut removes
the last millimetres of its sides, so a trimmed Poisson surface stays open there (a mug becomes a
tube, which the networks take for a paper towel). The table plane is known: it is perpendicular to
the table axis, at the height of the lowest fused points (the origin of the upright output frame,
:func:`~viewvote.scans.turntable.table_frame`). :func:`bottom_cap` fills the object's
*footprint* on that plane with oriented points before the surface is meshed, so that Poisson
closes the bottom where the object touches the table and nowhere else:

1. the fused points within ``band`` metres of the plane (the lowest ring of the sides) are
   projected onto it and rasterised in cells of ``spacing``;
2. the raster is closed morphologically (gaps of up to ``2 * close_cells`` cells in the ring are
   bridged) and its holes are filled (:func:`scipy.ndimage.binary_fill_holes`): a ring becomes a
   disc, but separate feet (a desk's legs) stay separate, and nothing is added between them;
3. every filled cell gets a point on the plane with normal ``-axis`` (the bottom, facing the
   table) and the colour of the nearest low point. Where nothing was measured above a cell, the
   cameras looked down onto the table there, so what the table cut removed faced up (the floor of
   a pan lower than the cut, the unseen centre of a deep mug or bowl): such a cell also gets a
   point :data:`FLOOR_THICKNESS` spacings above the plane with normal ``+axis``, the top of a
   thin floor, so that Poisson closes it as a slab instead of a membrane that sags into the table.

Nothing is added when fewer than :data:`MIN_FOOTPRINT_POINTS` points lie in the band.

The footprint closes only what touches the table: where the sides flare out above it (a pan, a
bowl, a plate), their underside is unseen too, and the Poisson membrane that spans it is far from
every point, so the surface's trimming would open it again. :class:`ScanVisibility` tells the
trimming which vertices no scan could have seen (the line from every camera to the vertex is
blocked by a surface the camera measured, nearer than the vertex): those are kept, as the only
surface consistent with the scans there. Vertices that a scan saw through (the camera measured a
surface behind them, or nothing: background, or the table that was cut away) are trimmed as
before. Nothing below the table plane can be seen (the table is opaque): a membrane that sags
below it on the footprint (grown by :data:`FOOTPRINT_MARGIN` cells) is kept, and the
reconstruction lifts it onto the plane (the object cannot reach into the table it stands on);
elsewhere below the plane there is only the table, and such vertices are trimmed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..scans.scan import transform_points

MIN_FOOTPRINT_POINTS = 10
"""Fewer fused points than this near the table plane: no footprint, nothing is added."""

FLOOR_THICKNESS = 2.0
"""A floor seen from above (see :func:`bottom_cap`) is this many cap spacings thick."""

FOOTPRINT_MARGIN = 3
"""Cells by which the footprint grows where :class:`ScanVisibility` lets a surface below the table plane stay."""

MAX_CAP_CELLS = 2_000_000
"""A footprint raster larger than this (cells) is coarsened: a huge object with a tiny spacing."""


@dataclass(frozen=True)
class BottomCap:
    """The points that close the bottom, in the fused cloud's frame.

    Attributes
    ----------
    points : (M, 3) float64
        One per footprint cell on the table plane, then the floor's top points, metres.
    normals : (M, 3) float64
        ``-axis`` (the bottom, pointing down out of the object) or ``+axis`` (the top of a floor seen from above).
    colors : (M, 3) uint8
        The colour of the nearest low point.
    nearest : (M,) int
        Index of the nearest low point in the fused cloud (its scan label is the cap point's).
    area_m2 : float
        The footprint's area.
    up : int
        Points whose normal is ``+axis`` (the floor's top; they follow the bottom's points).
    band_m, spacing_m : float
        The height band and the raster cell that were used.
    mask : (H, W) bool or None
        The footprint raster (:func:`footprint_mask`; rows: y of the output frame).
    origin : (2,) float64 or None
        Output-frame ``(x, y)`` of the raster cell (0, 0)'s centre.
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    colors: NDArray[np.uint8]
    nearest: NDArray[np.intp]
    area_m2: float
    band_m: float
    spacing_m: float
    up: int = 0
    mask: NDArray[np.bool_] | None = None
    origin: NDArray[np.float64] | None = None

    def __len__(self) -> int:
        return len(self.points)

    def covers(self, xy: NDArray[np.float64], margin_cells: int = 0) -> NDArray[np.bool_]:
        """(N,) bool: the output-frame points ``xy`` (N, 2) lie on the footprint (grown by ``margin_cells``)."""
        from scipy import ndimage

        if self.mask is None or self.origin is None:
            return np.zeros(len(xy), bool)
        pad = max(0, int(margin_cells))
        mask = np.pad(self.mask, pad)
        mask = ndimage.binary_dilation(mask, iterations=pad) if pad else mask
        ij = np.round((np.asarray(xy, np.float64) - self.origin) / self.spacing_m).astype(int) + pad
        h, w = mask.shape
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < w) & (ij[:, 1] < h)
        out = np.zeros(len(xy), bool)
        out[ok] = mask[ij[ok, 1], ij[ok, 0]]
        return out

    def summary(self) -> dict[str, float | int]:
        """Plain JSON types for the report."""
        return {"points": len(self), "up": self.up, "area_m2": self.area_m2, "band_m": self.band_m, "spacing_m": self.spacing_m}


def _cells(xy: NDArray[np.float64], origin: NDArray[np.float64], spacing: float, shape: tuple[int, ...]) -> NDArray[np.bool_]:
    """The raster of ``shape`` (rows: y) with the cells that hold a point of ``xy`` set (``origin``: cell (0, 0)'s centre)."""
    ij = np.round((xy - origin) / spacing).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < shape[1]) & (ij[:, 1] < shape[0])
    out = np.zeros(shape, bool)
    out[ij[ok, 1], ij[ok, 0]] = True
    return out


def footprint_mask(
    xy: NDArray[np.float64], spacing: float, close_cells: int = 2
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The filled footprint of points projected onto the table plane.

    Parameters
    ----------
    xy : (N, 2) float
        Plane coordinates, metres.
    spacing : float
        Raster cell side, metres.
    close_cells : int
        Radius (cells) of the morphological closing that bridges gaps between the points.

    Returns
    -------
    mask : (H, W) bool
        Filled cells (rows: y, columns: x).
    origin : (2,) float64
        Plane coordinates of cell (0, 0)'s centre.
    """
    from scipy import ndimage

    pad = close_cells + 2
    lo = xy.min(axis=0) - pad * spacing
    shape = np.ceil((xy.max(axis=0) + pad * spacing - lo) / spacing).astype(int) + 1
    cells = np.floor((xy - lo) / spacing).astype(int)
    occupied = np.zeros((int(shape[1]), int(shape[0])), bool)
    occupied[cells[:, 1], cells[:, 0]] = True
    r = np.arange(-close_cells, close_cells + 1)
    disk = (r[:, None] ** 2 + r[None, :] ** 2) <= close_cells**2
    closed = ndimage.binary_closing(occupied, structure=disk) | occupied
    return ndimage.binary_fill_holes(closed), lo + spacing / 2


def bottom_cap(
    points: NDArray[np.floating],
    colors: NDArray[np.uint8],
    frame: NDArray[np.float64],
    spacing: float,
    band: float | None = None,
    close_cells: int = 2,
) -> BottomCap | None:
    """Points that close the bottom of a fused cloud on the table plane (see the module docstring).

    Parameters
    ----------
    points : (N, 3) float
        The fused cloud (any frame; ``frame`` maps it to the upright output frame), metres.
    colors : (N, 3) uint8
    frame : (4, 4) float64
        Cloud frame -> output frame: +Z the table axis up, origin on the table plane.
    spacing : float
        Cap point spacing (the fused voxel), metres.
    band : float, optional
        Points up to this height above the plane make the footprint (default ``3 * spacing``).
    close_cells : int
        See :func:`footprint_mask`.

    Returns
    -------
    BottomCap or None
        None when too few points lie in the band.
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    band = 3.0 * spacing if band is None else float(band)
    upright = transform_points(np.asarray(points, np.float64), frame)
    low = np.flatnonzero(upright[:, 2] <= band)
    if len(low) < MIN_FOOTPRINT_POINTS:
        return None
    xy = upright[low, :2]
    extent = np.ptp(xy, axis=0) / spacing + 2 * (close_cells + 3)
    if float(np.prod(extent)) > MAX_CAP_CELLS:
        spacing *= float(np.sqrt(np.prod(extent) / MAX_CAP_CELLS))
    mask, origin = footprint_mask(xy, spacing, close_cells)
    above = _cells(upright[upright[:, 2] > band, :2], origin, spacing, mask.shape)
    covered = ndimage.binary_dilation(above, iterations=close_cells) if close_cells > 0 else above
    rows, cols = np.nonzero(mask)
    floor = ~covered[rows, cols]  # nothing measured above: a floor seen from above, FLOOR_THICKNESS above the bottom
    bottom_xy = origin + np.stack([cols, rows], 1) * spacing
    cap_xy = np.vstack([bottom_xy, bottom_xy[floor]])
    height = np.r_[np.zeros(len(bottom_xy)), np.full(int(floor.sum()), FLOOR_THICKNESS * spacing)]
    facing_up = np.r_[np.zeros(len(bottom_xy), bool), np.ones(int(floor.sum()), bool)]
    _, idx = cKDTree(xy).query(cap_xy, k=1)
    nearest = low[np.asarray(idx, np.intp)]
    cap = transform_points(np.c_[cap_xy, height], np.asarray(np.linalg.inv(frame), np.float64))
    axis = frame[2, :3] / np.linalg.norm(frame[2, :3])  # the output frame's +Z (the table axis) in the cloud's frame
    normals = np.where(facing_up[:, None], axis, -axis)
    colours = np.asarray(colors, np.uint8)[nearest, :3].copy()
    area = float(len(bottom_xy) * spacing**2)
    return BottomCap(cap, normals, colours, nearest, area, band, spacing, int(floor.sum()), mask, origin)


class ScanVisibility:
    """Which points no scan could have seen: the ``keep`` of :func:`~viewvote.reconstruct.surface.poisson_mesh`.

    Every scan is turned into a depth buffer over the directions of its points (tangent-plane
    coordinates about their mean direction, cells of 1.5 times the points' median angular spacing,
    small gaps closed by a 3 x 3 minimum filter). A point is *seen through* by a scan when its cell
    is empty or holds a surface more than ``tolerance`` farther along the view than the point.

    Parameters
    ----------
    scans : sequence of (N_i, 3) float
        Each scan's points in its camera frame (the camera at the origin), metres.
    poses : sequence of (4, 4)
        Scan camera frame -> the frame of the points to test.
    frame : (4, 4)
        That frame -> the upright output frame (+Z up, the table plane at Z = 0).
    tolerance : float
        Metres (the noise, and the depth buffer's cell).
    footprint : BottomCap, optional
        Below the table plane no camera sees anything (the table is opaque), but the object stands
        only on its footprint: points below the plane count as unseen on the footprint (grown by
        :data:`FOOTPRINT_MARGIN` cells), as seen through elsewhere (everywhere without a footprint).
    """

    def __init__(
        self,
        scans: Sequence[NDArray[np.floating]],
        poses: Sequence[NDArray[np.float64]],
        frame: NDArray[np.float64],
        tolerance: float,
        footprint: BottomCap | None = None,
    ) -> None:
        self.tolerance = float(tolerance)
        self.frame = np.asarray(frame, np.float64)
        self.footprint = footprint
        pairs = zip(scans, poses, strict=True)
        self.buffers = [_DepthBuffer(np.asarray(p, np.float64), np.asarray(pose, np.float64)) for p, pose in pairs]

    def seen_through(self, points: NDArray[np.floating]) -> NDArray[np.bool_]:
        """(N,) bool: some scan saw past each point (below the table plane: outside the footprint)."""
        pts = np.asarray(points, np.float64)
        out = np.zeros(len(pts), bool)
        for buffer in self.buffers:
            out |= buffer.seen_through(pts, self.tolerance)
        upright = transform_points(pts, self.frame)
        below = upright[:, 2] < 0
        out[below] = True if self.footprint is None else ~self.footprint.covers(upright[below, :2], FOOTPRINT_MARGIN)
        return out

    def __call__(self, points: NDArray[np.floating]) -> NDArray[np.bool_]:
        """(N,) bool: no scan could have seen the point (keep it: it closes an unseen part of the surface)."""
        return ~self.seen_through(points)


class _DepthBuffer:
    """One scan's nearest measured depth per viewing direction (see :class:`ScanVisibility`)."""

    def __init__(self, points: NDArray[np.float64], pose: NDArray[np.float64]) -> None:
        from scipy import ndimage
        from scipy.spatial import cKDTree

        self.to_camera = np.asarray(np.linalg.inv(pose), np.float64)
        rays = points / np.linalg.norm(points, axis=1, keepdims=True)
        axis = rays.mean(axis=0)
        axis /= np.linalg.norm(axis)
        helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(axis, helper)
        e1 /= np.linalg.norm(e1)
        self.basis = np.stack([e1, np.cross(axis, e1), axis])
        ab, depth = self._project(points)
        ok = depth > 0
        ab, depth = ab[ok], depth[ok]
        spacing = np.median(cKDTree(ab).query(ab, k=2)[0][:, 1]) if len(ab) > 1 else 1e-3
        self.cell = 1.5 * max(float(spacing), 1e-9)
        self.lo = ab.min(axis=0) - 2 * self.cell
        shape = np.floor((ab.max(axis=0) + 2 * self.cell - self.lo) / self.cell).astype(int) + 1
        buffer = np.full((int(shape[0]), int(shape[1])), np.inf)
        i, j = self._cells(ab)
        np.minimum.at(buffer, (i, j), depth)
        self.depth = ndimage.minimum_filter(buffer, size=3, mode="constant", cval=np.inf)

    def _project(self, points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        local = points @ self.basis.T
        depth = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            ab = local[:, :2] / depth[:, None]
        return ab, depth

    def _cells(self, ab: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        ij = np.floor((ab - self.lo) / self.cell).astype(np.intp)
        return ij[:, 0], ij[:, 1]

    def seen_through(self, points: NDArray[np.float64], tolerance: float) -> NDArray[np.bool_]:
        ab, depth = self._project(transform_points(points, self.to_camera))
        out = np.zeros(len(points), bool)
        front = depth > 0
        i, j = self._cells(np.where(front[:, None], ab, 0.0))
        inside = front & (i >= 0) & (j >= 0) & (i < self.depth.shape[0]) & (j < self.depth.shape[1])
        out[front & ~inside] = True  # outside every direction the scan measured: it saw past the object there
        observed = self.depth[i[inside], j[inside]]
        out[inside] = depth[inside] < observed - tolerance  # an empty cell is infinitely far: seen through
        return out
