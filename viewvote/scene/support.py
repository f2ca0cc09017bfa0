"""Find what the objects stand on: a table plane (RANSAC) or a bin (floor and walls).

The support plane is ``n . x + d = 0`` with a unit normal ``n`` pointing up, into the half-space
of the objects; a point's *height* is ``n . x + d`` (metres). RANSAC (:func:`ransac_plane`, Open3D's
``segment_plane`` algorithm in seeded numpy, so that it repeats itself) finds the plane's inliers,
which are then refitted by least squares (:func:`fit_plane`, the SVD of the centred inliers). The
*support frame* (:func:`support_frame`) has its origin on the plane under the objects' centre and
+Z along the normal: the frame in which each object is viewed from the hemisphere above it.

A bin is a floor plane with walls: planes among the points above the floor whose normals are
perpendicular to the floor's (within ``wall_angle``), that hold ``wall_min_share`` of the points,
span ``wall_min_length`` of the floor along them and have the floor on one side. The walls'
points, and anything beyond a wall, belong to the support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..model.pointcloud import point_spacing
from .errors import NoSupportError
from .settings import SceneSettings

MIN_SCENE_POINTS = 50
"""A scene needs at least this many points to fit a plane."""


RANSAC_SAMPLE = 10_000
"""RANSAC hypotheses are scored on at most this many points (a random, seeded sample)."""


def fit_plane(points: NDArray[np.floating]) -> tuple[NDArray[np.float64], float]:
    """The least-squares plane of points (N >= 3, 3): the normal is the centred points' smallest singular vector.

    Returns
    -------
    normal : (3,) float64
        Unit normal, its sign chosen so that its largest component is positive (callers orient it).
    d : float
        Offset, metres: the plane is ``normal . x + d = 0``.
    """
    pts = np.asarray(points, np.float64)
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    normal = vt[-1] / np.linalg.norm(vt[-1])
    if normal[np.argmax(np.abs(normal))] < 0:
        normal = -normal
    return normal, float(-normal @ centre)


def heights(points: NDArray[np.floating], normal: NDArray[np.float64], d: float) -> NDArray[np.float64]:
    """Signed distances (N,) of points (N, 3) from the plane ``normal . x + d = 0``, metres (positive on the normal's side)."""
    return np.asarray(points, np.float64) @ normal + d


def orthonormal_axes(normal: NDArray[np.floating]) -> NDArray[np.float64]:
    """A right-handed rotation (3, 3) whose columns are x, y, z with z = ``normal`` (unit).

    x is the input frame's axis least aligned with the normal, made perpendicular to it.
    """
    z = np.asarray(normal, np.float64) / np.linalg.norm(normal)
    seed = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = seed - (seed @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def support_frame(normal: NDArray[np.floating], origin: NDArray[np.floating]) -> NDArray[np.float64]:
    """The support frame -> input frame transform (4, 4): +Z along ``normal``, origin at ``origin`` (metres)."""
    m = np.eye(4)
    m[:3, :3] = orthonormal_axes(normal)
    m[:3, 3] = np.asarray(origin, np.float64)
    return m


def ransac_plane(
    points: NDArray[np.floating], distance: float, iterations: int, seed: int = 0
) -> tuple[NDArray[np.float64], float, NDArray[np.bool_]]:
    """The plane with the most points within ``distance`` (RANSAC), refitted to its inliers by least squares.

    RANSAC (as Open3D's ``segment_plane``: planes through 3 random points, scored by their inliers)
    runs here in numpy with a seeded generator, so that a scene always gives the same support
    (Open3D's parallel RANSAC does not repeat itself from a seed). Hypotheses are scored on at most
    :data:`RANSAC_SAMPLE` points drawn at random; the refit and the inliers returned use every point.

    Parameters
    ----------
    points : (N, 3) float
        Metres.
    distance : float
        Inlier distance, metres.
    iterations : int
        RANSAC iterations.
    seed : int
        Seed of the sampling.

    Returns
    -------
    normal : (3,) float64
        Unit normal (sign as :func:`fit_plane`).
    d : float
        Offset, metres.
    inliers : (N,) bool
        Points within ``distance`` of the refitted plane.
    """
    pts = np.asarray(points, np.float64)
    rng = np.random.default_rng(seed)
    sample = pts if len(pts) <= RANSAC_SAMPLE else pts[rng.choice(len(pts), RANSAC_SAMPLE, replace=False)]
    if len(sample) < 3:
        raise NoSupportError("no plane found (fewer than 3 points)")
    triples = sample[rng.integers(0, len(sample), (int(iterations), 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    normals, triples = normals[lengths > 1e-12] / lengths[lengths > 1e-12, None], triples[lengths > 1e-12]
    if len(normals) == 0:
        raise NoSupportError("no plane found (the points are collinear)")
    offsets = -np.einsum("ij,ij->i", normals, triples[:, 0])
    counts = np.concatenate(
        [
            (np.abs(sample @ normals[i : i + 64].T + offsets[i : i + 64]) <= distance).sum(axis=0)
            for i in range(0, len(normals), 64)
        ]
    )
    best = int(np.argmax(counts))
    inliers = np.abs(heights(pts, normals[best], float(offsets[best]))) <= distance
    for _ in range(2):  # least squares on the inliers, then the inliers of the refitted plane
        if inliers.sum() < 3:
            raise NoSupportError("no plane found (fewer than 3 inliers)")
        normal, d = fit_plane(pts[inliers])
        inliers = np.abs(heights(pts, normal, d)) <= distance
    return normal, d, inliers


def inside_outline(outline: NDArray[np.floating], points: NDArray[np.floating]) -> NDArray[np.bool_]:
    """Whether 2D points (M, 2) lie within the convex hull of the 2D points ``outline`` (K, 2); all False if it is flat."""
    from scipy.spatial import Delaunay, QhullError

    try:
        hull = Delaunay(np.asarray(outline, np.float64)[_hull_index(outline)])
    except (QhullError, ValueError):
        return np.zeros(len(points), bool)
    return np.asarray(hull.find_simplex(np.asarray(points, np.float64)) >= 0, bool)


def _hull_index(points2d: NDArray[np.floating]) -> NDArray[np.int64]:
    from scipy.spatial import ConvexHull

    return np.asarray(ConvexHull(np.asarray(points2d, np.float64)).vertices, np.int64)


@dataclass(frozen=True)
class Wall:
    """One wall of a bin: the plane ``normal . x + d = 0`` (normal pointing into the bin).

    Attributes
    ----------
    normal : (3,) float64
    d : float
        Metres.
    n_points : int
        Points on the wall.
    """

    normal: NDArray[np.float64]
    d: float
    n_points: int

    def to_dict(self) -> dict[str, object]:
        return {"normal": [float(x) for x in self.normal], "d": self.d, "n_points": self.n_points}


@dataclass
class Support:
    """What the objects stand on.

    Attributes
    ----------
    kind : {'table', 'bin'}
    normal : (3,) float64
        Unit normal of the floor plane (input frame), pointing towards the objects.
    d : float
        Plane offset, metres: the plane is ``normal . x + d = 0``.
    frame : (4, 4) float64
        Support frame -> input frame (origin on the plane under the objects, +Z = ``normal``).
    mask : (N,) bool
        The support's points (floor, walls, and what lies below the floor or beyond a wall).
    floor : (N,) bool
        The floor plane's inliers.
    walls : list of Wall
    plane_distance : float
        The RANSAC inlier distance used, metres.
    spacing : float
        Median distance between neighbouring points, metres.
    notes : list of str
    """

    kind: str
    normal: NDArray[np.float64]
    d: float
    frame: NDArray[np.float64]
    mask: NDArray[np.bool_]
    floor: NDArray[np.bool_]
    walls: list[Wall]
    plane_distance: float
    spacing: float
    notes: list[str] = field(default_factory=list)

    def heights(self, points: NDArray[np.floating]) -> NDArray[np.float64]:
        """Height of points (N, 3) above the floor plane, metres."""
        return heights(points, self.normal, self.d)

    def to_support_frame(self, points: NDArray[np.floating]) -> NDArray[np.float64]:
        """Points (N, 3) from the input frame into the support frame (+Z up, metres)."""
        inverse = np.linalg.inv(self.frame)
        return np.asarray(points, np.float64) @ inverse[:3, :3].T + inverse[:3, 3]

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "plane": {"normal": [float(x) for x in self.normal], "d": self.d},
            "frame": np.asarray(self.frame).tolist(),
            "n_points": int(self.mask.sum()),
            "floor_points": int(self.floor.sum()),
            "walls": [w.to_dict() for w in self.walls],
            "plane_distance": self.plane_distance,
            "point_spacing": self.spacing,
            "notes": list(self.notes),
        }


def _oriented(
    normal: NDArray[np.float64],
    d: float,
    points: NDArray[np.float64],
    others: NDArray[np.bool_],
    viewpoint: NDArray[np.float64] | None,
    margin: float,
) -> tuple[NDArray[np.float64], float]:
    """The plane's normal turned towards the objects.

    Towards the scanner's viewpoint when it is known (a scanner sees the support from the objects'
    side); otherwise to the side where the points off the plane reach farther (objects stand higher
    than a table top is thick); with nothing off the plane, +Z of the input frame.
    """
    if viewpoint is not None and abs(float(normal @ viewpoint + d)) > margin:
        flip = float(normal @ viewpoint + d) < 0
    else:
        h = heights(points[others], normal, d)
        up, down = h[h > margin], -h[h < -margin]
        reach_up = float(np.percentile(up, 99)) if len(up) else 0.0
        reach_down = float(np.percentile(down, 99)) if len(down) else 0.0
        flip = reach_down > reach_up if reach_up != reach_down else bool(normal[2] < 0)
    return (-normal, -d) if flip else (normal, d)


def find_support(
    points: NDArray[np.floating],
    settings: SceneSettings | None = None,
    *,
    viewpoint: NDArray[np.floating] | None = None,
    name: str = "scene",
) -> Support:
    """Find the table plane or the bin (floor and walls) under the objects.

    Parameters
    ----------
    points : (N, 3) float
        The scene, metres.
    settings : SceneSettings, optional
    viewpoint : (3,) float, optional
        The scanner's position (input frame, metres); orients the normal of an empty support.
    name : str
        The scene's name in messages (its file).

    Returns
    -------
    Support

    Raises
    ------
    NoSupportError
        Fewer than :data:`MIN_SCENE_POINTS` points, no plane holding ``min_support_share`` of the
        points with the others standing on it, or no wall where a bin was asked for.
    """
    settings = settings or SceneSettings()
    pts = np.asarray(points, np.float64)
    n = len(pts)
    if n < MIN_SCENE_POINTS:
        raise NoSupportError(f"{name}: {n} points are too few to find a support plane (need {MIN_SCENE_POINTS})")
    spacing = point_spacing(pts, seed=settings.seed)
    distance = settings.plane_distance
    normal, d, floor = ransac_plane(pts, distance, settings.ransac_iterations, settings.seed)
    vp = None if viewpoint is None else np.asarray(viewpoint, np.float64)
    normal, d = _oriented(normal, d, pts, ~floor, vp, settings.min_height)
    notes: list[str] = []
    # a thick support (a table top over its underside, a sampled mesh): take the highest large parallel plane
    for _ in range(2):
        upper = heights(pts, normal, d) > max(settings.min_height, 2 * distance)
        if upper.sum() < 3 * MIN_SCENE_POINTS:
            break
        n2, d2, in2 = ransac_plane(pts[upper], distance, settings.ransac_iterations, settings.seed + 1)
        if abs(float(n2 @ normal)) < math.cos(math.radians(settings.wall_angle)) or in2.sum() < 0.5 * floor.sum():
            break
        n2, d2 = (n2, d2) if n2 @ normal > 0 else (-n2, -d2)
        notes.append(f"a second plane {float(-d2 - (-d)):.3f} m above the first holds {int(in2.sum())} points: it is the support")
        normal, d = n2, d2
        floor = np.abs(heights(pts, normal, d)) <= distance
    share = floor.sum() / n
    if share < settings.min_support_share:
        raise NoSupportError(
            f"{name}: no support plane: the largest plane holds {100 * share:.1f}% of the points "
            f"(need {100 * settings.min_support_share:g}%); is there a table or bin in the scan?"
        )
    h = heights(pts, normal, d)
    objects = h >= settings.min_height
    mask = ~objects
    walls: list[Wall] = []
    kind = "table"
    if settings.support in ("auto", "bin"):
        walls, wall_mask = _find_walls(pts, normal, d, floor, objects, distance, settings)
        if walls:
            kind = "bin"
            mask |= wall_mask
        elif settings.support == "bin":
            raise NoSupportError(f"{name}: no bin walls found standing on the floor plane (support='bin')")
    rest = ~mask
    if rest.any():  # the objects stand on the support: within its outline seen from above
        axes = orthonormal_axes(normal)
        flat = pts @ axes[:, :2]
        inside = inside_outline(flat[floor], flat[rest])
        if inside.mean() < settings.min_inside_share:
            raise NoSupportError(
                f"{name}: no support plane: the largest plane ({100 * share:.1f}% of the points) lies under only "
                f"{100 * inside.mean():.0f}% of the other points (need {100 * settings.min_inside_share:g}%); "
                "is there a table or bin in the scan?"
            )
    centre = pts[rest].mean(axis=0) if rest.any() else pts[floor].mean(axis=0)
    origin = centre - heights(centre[None], normal, d)[0] * normal
    return Support(kind, normal, d, support_frame(normal, origin), mask, floor, walls, float(distance), float(spacing), notes)


def _find_walls(
    pts: NDArray[np.float64],
    normal: NDArray[np.float64],
    d: float,
    floor: NDArray[np.bool_],
    above: NDArray[np.bool_],
    distance: float,
    settings: SceneSettings,
    max_walls: int = 4,
) -> tuple[list[Wall], NDArray[np.bool_]]:
    """Walls standing on the floor: their planes and the points they remove (on or beyond a wall)."""
    walls: list[Wall] = []
    removed = np.zeros(len(pts), bool)
    floor_pts = pts[floor]
    floor_centre = floor_pts.mean(axis=0)
    candidates = above.copy()
    for attempt in range(max_walls + 2):
        if len(walls) >= max_walls or candidates.sum() < settings.wall_min_share * len(pts):
            break
        index = np.flatnonzero(candidates)
        wn, wd, win = ransac_plane(pts[index], distance, settings.ransac_iterations, settings.seed + 10 + attempt)
        on = index[win]
        candidates[on] = False  # tried, wall or not
        if abs(float(wn @ normal)) > math.sin(math.radians(settings.wall_angle)):
            continue
        if len(on) < settings.wall_min_share * len(pts):
            continue
        wn, wd = (wn, wd) if float(wn @ floor_centre + wd) > 0 else (-wn, -wd)  # normal into the bin
        along = np.cross(normal, wn)
        along /= np.linalg.norm(along)
        span = np.ptp(pts[on] @ along)
        floor_span = np.ptp(floor_pts @ along)
        if floor_span <= 0 or span < settings.wall_min_length * floor_span:
            continue
        if (heights(floor_pts, wn, wd) > -distance).mean() < 0.9:  # the floor lies on the wall's inner side
            continue
        walls.append(Wall(wn, wd, len(on)))
        removed[on] = True
        removed |= heights(pts, wn, wd) < distance  # on or beyond the wall
        candidates &= ~removed
    return walls, removed
