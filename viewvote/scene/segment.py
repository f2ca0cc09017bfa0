"""Segment the points above the support into objects: DBSCAN, footprint merging, splitting touching objects.

1. **Clusters.** The points above the support are clustered by DBSCAN (Open3D ``cluster_dbscan``,
   neighbourhood ``cluster_eps``); clusters of fewer than ``min_points`` points are noise.
2. **Footprints.** Each cluster is seen from above the support (its points projected onto the plane,
   rasterised into cells of side ``grid``, closed and hole-filled: its *footprint*). Clusters whose
   footprints overlap by ``merge_overlap`` of the smaller one are one object that an occlusion cut in two.
3. **Splitting.** Touching objects meet at a neck of their common footprint. The footprint's distance
   map (distance to the outline, metres) has a peak inside every object; peaks of at least
   ``min_object_radius`` seed a watershed of the footprint (:func:`watershed_regions`). Two
   neighbouring regions stay apart when their **split score** ``1 - neck / width`` is at least
   ``split_threshold``, where ``neck`` is the length of their common border and ``width`` the
   diameter of the largest disc inside the smaller region, or when their tops' heights differ
   enough (a tall bottle beside a flat pan: the step score ``1 - lower / higher``); otherwise the
   weakest neck is merged first, until every neck left is clear (:func:`merge_regions`). Objects of
   one height that touch along a whole face (two boxes side by side) have no neck and stay one
   segment: the geometry does not allow it.
4. **Confidence.** An object split from its neighbours gets the lowest split score of its necks; an
   object that was not split gets ``1 -`` the highest split score that was merged back inside it
   (1 when its footprint had a single peak), both in [0, 1].
5. **Leftovers.** Points above the support in no segment (DBSCAN noise, clusters too small to be
   objects: a handle or rim that the scans saw sparsely) join the segment nearest to them within
   ``attach`` x the DBSCAN neighbourhood (:func:`attach_leftovers`); farther ones stay noise.

:func:`segment_iou` and :func:`match_segments` compare a segmentation with the truth (per-point IoU).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..scans.o3d import to_o3d
from .settings import SceneSettings
from .support import Support

SUPPORT = -1
"""The label of the support's points."""

NOISE = -2
"""The label of points above the support that belong to no object (DBSCAN noise, small clusters)."""


def dbscan(points: NDArray[np.floating], eps: float, min_points: int) -> NDArray[np.int64]:
    """DBSCAN cluster labels (N,) of points (N, 3) (Open3D): 0, 1, ... per cluster, -1 for noise."""

    if len(points) == 0:
        return np.zeros(0, np.int64)
    return np.asarray(to_o3d(points).cluster_dbscan(float(eps), int(min_points)), np.int64)


@dataclass(frozen=True)
class Grid:
    """Square cells of side ``cell`` (metres) over 2D points, with ``pad`` empty cells around them.

    Attributes
    ----------
    origin : (2,) float64
        The corner of cell (0, 0), metres.
    cell : float
        Metres.
    shape : tuple of int
        (rows, columns): rows along the second coordinate, columns along the first.
    """

    origin: NDArray[np.float64]
    cell: float
    shape: tuple[int, int]

    @classmethod
    def around(cls, points2d: NDArray[np.floating], cell: float, pad: int = 3) -> Grid:
        pts = np.asarray(points2d, np.float64)
        lo, hi = pts.min(axis=0) - pad * cell, pts.max(axis=0) + pad * cell
        cols, rows = (np.ceil((hi - lo) / cell).astype(int) + 1).tolist()
        return cls(lo, float(cell), (int(rows), int(cols)))

    def cells(self, points2d: NDArray[np.floating]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(rows, columns) of the cell of each 2D point."""
        ij = np.floor((np.asarray(points2d, np.float64) - self.origin) / self.cell).astype(np.int64)
        return np.clip(ij[:, 1], 0, self.shape[0] - 1), np.clip(ij[:, 0], 0, self.shape[1] - 1)

    def footprint(self, points2d: NDArray[np.floating]) -> NDArray[np.bool_]:
        """The cells holding a point, closed (one cell) and with holes filled: (rows, columns) bool."""
        from scipy import ndimage

        image = np.zeros(self.shape, bool)
        if len(points2d):
            r, c = self.cells(points2d)
            image[r, c] = True
        image = ndimage.binary_closing(image, np.ones((3, 3), bool), border_value=0)
        return np.asarray(ndimage.binary_fill_holes(image), bool)


def _peaks(mask: NDArray[np.bool_], cell: float, min_radius: float) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The cells of ``mask`` where its distance map (metres) peaks at ``min_radius`` or more, and the map."""
    from scipy import ndimage

    distance = np.asarray(ndimage.distance_transform_edt(mask), np.float64) * cell
    size = 2 * max(1, round(min_radius / cell)) + 1
    return mask & (distance >= min_radius) & (distance >= ndimage.maximum_filter(distance, size=size) - 1e-9), distance


def watershed_regions(mask: NDArray[np.bool_], cell: float, min_radius: float) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Split a footprint at the basins of its distance map (seeded at its peaks, flooded from the deepest).

    Parameters
    ----------
    mask : (H, W) bool
        The footprint.
    cell : float
        Cell side, metres.
    min_radius : float
        Peaks of the distance map below this (metres) seed no region; peaks closer than it merge.

    Returns
    -------
    regions : (H, W) int64
        0 outside the footprint, 1..R inside (one region per peak; 1 everywhere when there is none).
    distance : (H, W) float64
        Distance of each cell to the outside, metres.
    """
    from scipy import ndimage

    peaks, distance = _peaks(mask, cell, min_radius)
    markers, n = ndimage.label(peaks, np.ones((3, 3), bool))
    if n <= 1:
        return mask.astype(np.int64), distance
    return flood(markers.astype(np.int64), -distance, mask), distance


def flood(markers: NDArray[np.int64], cost: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Meyer's watershed: grow the labelled ``markers`` (> 0) over ``mask``, the cell of least ``cost`` first.

    Each cell takes the label of the neighbour (8-connected) that reached it first; ties of cost go
    to the earlier reached. Returns (H, W) int64 labels, 0 outside ``mask``.
    """
    import heapq

    labels = np.where(mask, markers, 0).astype(np.int64)
    h, w = labels.shape
    heap: list[tuple[float, int, int, int]] = []  # (cost, arrival, cell, label)
    order = 0
    steps = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]

    def push_neighbours(r: int, c: int, label: int) -> None:
        nonlocal order
        for dr, dc in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and mask[rr, cc] and labels[rr, cc] == 0:
                order += 1
                heapq.heappush(heap, (float(cost[rr, cc]), order, rr * w + cc, label))

    for r, c in zip(*np.nonzero(labels > 0), strict=True):
        push_neighbours(int(r), int(c), int(labels[r, c]))
    while heap:
        _, _, flat, label = heapq.heappop(heap)
        r, c = divmod(flat, w)
        if labels[r, c]:
            continue
        labels[r, c] = label
        push_neighbours(r, c, label)
    return labels


def neck_lengths(regions: NDArray[np.int64], cell: float) -> dict[tuple[int, int], float]:
    """Length (metres) of the border between every pair of neighbouring regions (labels > 0) of a label image.

    The border is counted in cells: cells of ``a`` with a 4-neighbour in ``b`` plus cells of ``b``
    with one in ``a``, halved, times the cell side.
    """
    counts: dict[tuple[int, int], set[tuple[int, int, int]]] = {}
    for dr, dc in ((0, 1), (1, 0)):
        a = regions[: regions.shape[0] - dr, : regions.shape[1] - dc]
        b = regions[dr:, dc:]
        rows, cols = np.nonzero((a > 0) & (b > 0) & (a != b))
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            la, lb = int(a[r, c]), int(b[r, c])
            key = (min(la, lb), max(la, lb))
            cells = counts.setdefault(key, set())
            cells.add((la, r, c))
            cells.add((lb, r + dr, c + dc))
    return {key: 0.5 * len(cells) * cell for key, cells in counts.items()}


def split_score(neck: float, radius_a: float, radius_b: float, height_a: float = 0.0, height_b: float = 0.0) -> float:
    """How clearly two neighbouring footprint regions are two objects, in [0, 1].

    The larger of the *neck score* ``1 - neck / width`` (``width``: the diameter ``2 min(radius_a,
    radius_b)`` of the largest disc inside the smaller region) and the *step score*
    ``1 - min(height) / max(height)`` (a tall object beside a flat one), each clipped to [0, 1].

    Parameters
    ----------
    neck : float
        Length of the common border, metres.
    radius_a, radius_b : float
        Radius of the largest disc inside each region, metres.
    height_a, height_b : float
        Height of each region's top above the support, metres (0: unknown, no step score).
    """
    width = 2.0 * min(radius_a, radius_b)
    neck_score = float(np.clip(1.0 - neck / width, 0.0, 1.0)) if width > 0 else 0.0
    tall = max(height_a, height_b)
    step_score = float(np.clip(1.0 - min(height_a, height_b) / tall, 0.0, 1.0)) if min(height_a, height_b) > 0 else 0.0
    return max(neck_score, step_score)


def merge_regions(
    regions: NDArray[np.int64],
    distance: NDArray[np.float64],
    cell: float,
    threshold: float,
    top: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.int64], dict[int, float], dict[int, float]]:
    """Merge neighbouring regions whose split score (:func:`split_score`) is below ``threshold``, the weakest first.

    Parameters
    ----------
    regions : (H, W) int64
        Labels > 0 inside the footprint (:func:`watershed_regions`).
    distance : (H, W) float64
        Distance to the outline, metres.
    cell : float
        Cell side, metres.
    threshold : float
        Split score that keeps two regions apart.
    top : (H, W) float64, optional
        Height of the highest point in each cell above the support, metres (0 where none); a
        region's height is the 90th percentile over its cells with points.

    Returns
    -------
    regions : (H, W) int64
        Relabelled 1..K (0 outside).
    kept : dict
        Region -> the lowest split score of its borders with the regions kept apart (absent: none).
    merged : dict
        Region -> the highest split score merged back inside it (absent: none).
    """
    regions = regions.copy()
    merged_inside: dict[int, float] = {}
    scores: dict[tuple[int, int], float] = {}

    def height(label: int) -> float:
        if top is None:
            return 0.0
        values = top[(regions == label) & (top > 0)]
        return float(np.percentile(values, 90)) if len(values) else 0.0

    while True:
        labels = [int(v) for v in np.unique(regions) if v > 0]
        radius = {lab: float(distance[regions == lab].max()) for lab in labels}
        tops = {lab: height(lab) for lab in labels}
        necks = neck_lengths(regions, cell)
        scores = {(a, b): split_score(length, radius[a], radius[b], tops[a], tops[b]) for (a, b), length in necks.items()}
        weak = [(s, key) for key, s in scores.items() if s < threshold]
        if not weak:
            break
        s, (a, b) = min(weak)
        regions[regions == b] = a
        merged_inside[a] = max(s, merged_inside.get(a, 0.0), merged_inside.pop(b, 0.0))
    kept: dict[int, float] = {}
    for (a, b), s in scores.items():
        kept[a] = min(s, kept.get(a, 1.0))
        kept[b] = min(s, kept.get(b, 1.0))
    out = np.zeros_like(regions)
    relabel = {lab: i + 1 for i, lab in enumerate(int(v) for v in np.unique(regions) if v > 0)}
    for lab, new in relabel.items():
        out[regions == lab] = new
    return (
        out,
        {relabel[k]: v for k, v in kept.items() if k in relabel},
        {relabel[k]: v for k, v in merged_inside.items() if k in relabel},
    )


@dataclass
class Segment:
    """One object's points.

    Attributes
    ----------
    index : (M,) int64
        Indices of its points in the scene.
    confidence : float
        How sure the segmentation is that these points are one whole object, in [0, 1] (module docstring).
    split : bool
        Whether it was split from a cluster of touching objects.
    """

    index: NDArray[np.int64]
    confidence: float
    split: bool = False

    def __len__(self) -> int:
        return len(self.index)


@dataclass
class Segmentation:
    """The objects of a scene.

    Attributes
    ----------
    labels : (N,) int64
        Per point: the object (0..K-1), :data:`SUPPORT` or :data:`NOISE`.
    segments : list of Segment
        Largest first.
    eps, grid : float
        The DBSCAN neighbourhood and footprint cell used, metres.
    notes : list of str
    """

    labels: NDArray[np.int64]
    segments: list[Segment]
    eps: float
    grid: float
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.segments)


def _merge_overlapping(
    groups: list[NDArray[np.int64]], flat: NDArray[np.float64], grid: Grid, overlap: float
) -> list[NDArray[np.int64]]:
    """Clusters whose footprints overlap by ``overlap`` of the smaller footprint, merged."""
    prints = [grid.footprint(flat[g]) for g in groups]
    parent = list(range(len(groups)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(len(groups)):
        for j in range(i + 1, len(groups)):
            common = np.logical_and(prints[i], prints[j]).sum()
            smaller = min(prints[i].sum(), prints[j].sum())
            if smaller and common >= overlap * smaller:
                parent[root(j)] = root(i)
    merged: dict[int, list[NDArray[np.int64]]] = {}
    for i, g in enumerate(groups):
        merged.setdefault(root(i), []).append(g)
    return [np.sort(np.concatenate(parts)) for parts in merged.values()]


def segment_objects(points: NDArray[np.floating], support: Support, settings: SceneSettings | None = None) -> Segmentation:
    """Segment the points above ``support`` into objects (module docstring).

    Parameters
    ----------
    points : (N, 3) float
        The scene (input frame), metres.
    support : Support
        From :func:`~viewvote.scene.support.find_support` on the same points.
    settings : SceneSettings, optional

    Returns
    -------
    Segmentation
    """
    settings = settings or SceneSettings()
    pts = np.asarray(points, np.float64)
    labels = np.full(len(pts), SUPPORT, np.int64)
    above = np.flatnonzero(~support.mask)
    eps = settings.cluster_eps or max(4.0 * support.spacing, 0.008)
    cell = settings.grid or max(support.spacing, 0.002)
    notes: list[str] = []
    labels[above] = NOISE
    if len(above) < settings.min_points:
        notes.append("no objects on the support" if len(above) == 0 else f"no objects: {len(above)} points above the support")
        return Segmentation(labels, [], eps, cell, notes)
    local = support.to_support_frame(pts[above])
    flat = local[:, :2]
    cluster = dbscan(local, eps, settings.cluster_min_points)
    groups = [np.flatnonzero(cluster == c) for c in range(int(cluster.max()) + 1)]
    groups = [g for g in groups if len(g) >= settings.min_points]
    grid = Grid.around(flat, cell)
    if len(groups) > 1 and settings.merge_overlap > 0:
        before = len(groups)
        groups = _merge_overlapping(groups, flat, grid, settings.merge_overlap)
        if len(groups) < before:
            notes.append(f"{before - len(groups)} cluster(s) merged with another whose footprint they overlap")
    segments: list[Segment] = []
    for group in groups:
        if not settings.split:
            segments.append(Segment(above[group], 1.0))
            continue
        segments.extend(_split(above[group], local[group], cell, settings))
    segments = [s for s in segments if len(s) >= settings.min_points]
    segments = attach_leftovers(segments, above, local, settings.attach * eps)
    segments.sort(key=lambda s: -len(s))
    for i, s in enumerate(segments):
        labels[s.index] = i
    if not segments:
        notes.append(f"no objects: no cluster of at least {settings.min_points} points above the support")
    return Segmentation(labels, segments, float(eps), float(cell), notes)


ATTACH_ROUNDS = 8
"""Rounds of :func:`attach_leftovers`: points join a segment through at most this many others."""


def attach_leftovers(
    segments: list[Segment], above: NDArray[np.int64], local: NDArray[np.float64], radius: float
) -> list[Segment]:
    """Segments with the points above the support that are in none (DBSCAN noise, small clusters) added to the nearest.

    Parameters
    ----------
    segments : list of Segment
        Their ``index`` are scene indices, all among ``above``.
    above : (M,) int64
        Scene indices of the points above the support.
    local : (M, 3) float64
        Their coordinates, metres.
    radius : float
        A point farther than this from every segment's points stays in none, metres; points that
        joined a segment attract others in the next round (:data:`ATTACH_ROUNDS`).
    """
    from scipy.spatial import cKDTree

    if not segments or radius <= 0:
        return segments
    position = np.full(int(above.max()) + 1, -1, np.int64)
    position[above] = np.arange(len(above))
    owner = np.full(len(above), -1, np.int64)
    for k, s in enumerate(segments):
        owner[position[s.index]] = k
    for _ in range(ATTACH_ROUNDS):  # a chain of sparse points joins link by link
        free, taken = np.flatnonzero(owner < 0), np.flatnonzero(owner >= 0)
        if len(free) == 0:
            break
        distance, nearest = cKDTree(local[taken]).query(local[free], distance_upper_bound=radius)
        near = np.isfinite(distance)
        if not near.any():
            break
        owner[free[near]] = owner[taken[nearest[near]]]
    return [Segment(np.sort(above[owner == k]), s.confidence, s.split) for k, s in enumerate(segments)]


def _split(index: NDArray[np.int64], local_points: NDArray[np.float64], cell: float, settings: SceneSettings) -> list[Segment]:
    """One cluster's points (scene indices, support-frame coordinates) split at the necks of its footprint."""
    flat = local_points[:, :2]
    local = Grid.around(flat, cell)
    mask = local.footprint(flat)
    r, c = local.cells(flat)
    top = np.zeros(mask.shape)
    np.maximum.at(top, (r, c), np.maximum(local_points[:, 2], 1e-6))
    regions, distance = watershed_regions(mask, local.cell, settings.min_object_radius)
    regions, kept, merged = merge_regions(regions, distance, local.cell, settings.split_threshold, top)
    point_region = regions[r, c]
    n = int(regions.max())
    if n <= 1:
        return [Segment(index, 1.0 - merged.get(1, 0.0))]
    out = []
    for lab in range(1, n + 1):
        members = index[point_region == lab]
        if len(members):
            out.append(Segment(members, kept.get(lab, 1.0), split=True))
    return out


def segment_iou(predicted: NDArray[np.integer], truth: NDArray[np.integer]) -> NDArray[np.float64]:
    """Per-point IoU of every true object with every predicted segment.

    Parameters
    ----------
    predicted, truth : (N,) int
        Per-point labels; objects are >= 0, anything negative is no object.

    Returns
    -------
    (T, P) float64
        ``|truth == t and predicted == p| / |truth == t or predicted == p|`` for objects t = 0..T-1, p = 0..P-1.
    """
    pred, true = np.asarray(predicted, np.int64), np.asarray(truth, np.int64)
    n_true, n_pred = int(true.max(initial=-1)) + 1, int(pred.max(initial=-1)) + 1
    iou = np.zeros((n_true, n_pred))
    if n_true == 0 or n_pred == 0:
        return iou
    both = (pred >= 0) & (true >= 0)
    inter = np.zeros((n_true, n_pred))
    np.add.at(inter, (true[both], pred[both]), 1.0)
    size_true = np.bincount(true[true >= 0], minlength=n_true).astype(np.float64)
    size_pred = np.bincount(pred[pred >= 0], minlength=n_pred).astype(np.float64)
    union = size_true[:, None] + size_pred[None, :] - inter
    np.divide(inter, union, out=iou, where=union > 0)
    return iou


def match_segments(predicted: NDArray[np.integer], truth: NDArray[np.integer]) -> list[tuple[int, int, float]]:
    """The one-to-one matching of true objects to segments that maximises the summed IoU (Hungarian).

    Returns
    -------
    list of (true object, segment, IoU)
        One entry per true object; the segment is -1 (IoU 0) for an object left without one.
    """
    from scipy.optimize import linear_sum_assignment

    iou = segment_iou(predicted, truth)
    out = [(t, -1, 0.0) for t in range(iou.shape[0])]
    if iou.size:
        rows, cols = linear_sum_assignment(-iou)
        for t, p in zip(rows.tolist(), cols.tolist(), strict=True):
            if iou[t, p] > 0:
                out[t] = (t, p, float(iou[t, p]))
    return out
