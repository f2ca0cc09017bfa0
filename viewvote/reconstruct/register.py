"""Registration of turntable scans into one frame (Open3D): coarse alignment, ICP, pose graph.

All poses here are **scan i camera frame -> scan 0 camera frame** (4x4, metres): the
reconstruction's working frame is the first scan's camera. Pair transforms are
``T[target <- source]``, as in Open3D.

* **Coarse alignment.** With known table angles the table is a rotation about a fixed axis: scan
  ``i`` maps into scan 0 by the rotation ``-(angle_i - angle_0)`` about the table axis (camera frame),
  :func:`turntable_poses`. The axis is given (a scanner's calibration) or estimated: neighbouring
  scans are registered globally (FPFH features + RANSAC, :func:`global_registration`, then ICP) and
  the screw axes (:func:`screw_axis`) of the motions that turned by the expected step are averaged
  (:func:`estimate_table_axis`). With unknown angles the axis is estimated the same way from all
  good global matches, and each neighbouring pair then starts from the best turn about it over the
  whole circle (:func:`search_turn`, geometry and colour), which a near-symmetric object (a pan, a
  mug whose handle is out of view) cannot fool the way a feature match can.
* **Refinement.** ICP on every neighbouring pair (odometry edges) and on loop closures
  (``i -> i + 2`` and last -> first), :func:`refine`: point-to-plane, or coloured ICP for textured
  scans (a cylinder's surface lets point-to-plane ICP slide about its own axis by 20 deg; its
  texture does not). An ICP result that leaves its turntable prior by more than a tolerance is
  replaced by the best turn near the prior. Then Open3D's pose-graph optimisation
  (Levenberg-Marquardt, line-process pruning of bad loop closures) spreads the residual errors
  around the table instead of letting them accumulate.
* **Failure.** A neighbouring pair whose fitness (share of source points with a target point
  within ``1.5 voxel``) stays below ``min_fitness`` raises :class:`RegistrationError` naming the
  scans and the fitness. Loop closures below it are dropped with a note.

Open3D is imported lazily (:func:`open3d`); without it a :class:`ReconstructionError` says how to
install it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import ViewvoteError

ProgressCallback = Callable[[str, int, int], None]


class ReconstructionError(ViewvoteError):
    """Scans that cannot be turned into a mesh (missing Open3D, bad scans, failed registration)."""


class ScanError(ReconstructionError):
    """A scan that cannot be used: empty, too few points, planar or collinear."""


class RegistrationError(ReconstructionError):
    """Two scans that should overlap could not be aligned (fitness below the threshold).

    Attributes
    ----------
    scan : str
        The scan that failed to register.
    target : str
        The scan it was registered onto.
    fitness : float
        Share of the scan's points that found a partner within the correspondence distance.
    threshold : float
        The minimal fitness required.
    """

    def __init__(self, message: str, scan: str = "", target: str = "", fitness: float = float("nan"),
                 threshold: float = float("nan")) -> None:
        super().__init__(message)
        self.scan, self.target, self.fitness, self.threshold = scan, target, fitness, threshold


def open3d() -> object:
    """Import Open3D (quietly) or raise a one-line :class:`ReconstructionError` telling how to install it."""
    try:
        import open3d as o3d
    except (ImportError, OSError) as exc:  # OSError: a missing system library such as libusb-1.0
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ReconstructionError(f"reconstruction needs Open3D, which cannot be imported ({detail}); install it with "
                                  "pip install 'viewvote[reconstruct]' (Debian also needs apt-get install libusb-1.0-0)") from exc
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d


# ------------------------------------------------------------------------------------- geometry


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


def turntable_poses(angles_deg: Sequence[float], axis: NDArray[np.float64], point: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Poses (scan i -> scan 0, 4x4) of scans taken at table angles ``angles_deg`` (counter-clockwise about ``axis``).

    The object turned by ``angle_i - angle_0``; in the fixed camera's frame scan ``i`` is brought back
    by the opposite rotation about the table axis (``axis``, ``point``: camera frame, metres).
    """
    return [rotation_about_axis(axis, point, -(a - angles_deg[0])) for a in angles_deg]


def screw_axis(transform: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Rotation axis of a rigid motion (4, 4).

    Returns
    -------
    axis : (3,) unit vector (the motion is a right-handed turn by ``angle`` about it)
    point : (3,) the point of the axis nearest to the origin
    angle : float, degrees in [0, 180]
    """
    r, t = transform[:3, :3], transform[:3, 3]
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1) / 2))))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if np.linalg.norm(w) < 1e-12:  # no rotation, or a half turn: take the eigenvector of eigenvalue 1
        values, vectors = np.linalg.eigh((r + r.T) / 2)
        w = vectors[:, int(np.argmax(values))]
    axis = w / np.linalg.norm(w)
    point, *_ = np.linalg.lstsq(np.eye(3) - r, t - (t @ axis) * axis, rcond=None)
    point = point - (point @ axis) * axis
    return axis, point, angle


def estimate_table_axis(pair_motions: Sequence[NDArray[np.float64]], steps_deg: Sequence[float] | None,
                        tolerance_deg: float = 4.0) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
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
    b = -(xy ** 2).sum(axis=1)
    (d, e, f), *_ = np.linalg.lstsq(a, b, rcond=None)
    c2 = np.array([-d / 2, -e / 2])
    radius_sq = c2 @ c2 - f
    if not radius_sq > 0:
        return None
    radius = math.sqrt(radius_sq)
    radial = np.linalg.norm(xy - c2, axis=1) - radius
    off_plane = (centres - mean) @ normal
    residual = math.sqrt(float(np.mean(radial ** 2 + off_plane ** 2))) / radius
    return normal, mean + c2[0] * e1 + c2[1] * e2, residual


def table_frame(poses: Sequence[NDArray[np.float64]], points: NDArray[np.float64], axis: NDArray[np.float64] | None = None,
                point: NDArray[np.float64] | None = None, max_residual: float = 0.05,
                source: str = "given table axis") -> tuple[NDArray[np.float64], str]:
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


# ------------------------------------------------------------------------------------- Open3D steps


def to_o3d(points: NDArray[np.floating], colors: NDArray[np.uint8] | None = None,
           normals: NDArray[np.floating] | None = None) -> object:
    """An ``open3d.geometry.PointCloud`` from points (N, 3), RGB(A) uint8 colours and normals."""
    o3d = open3d()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if colors is not None:
        pcd.colors = o3d.utility.Vector3dVector(np.asarray(colors, np.float64)[:, :3] / 255.0)
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    return pcd


def prepare(points: NDArray[np.floating], voxel: float, colors: NDArray[np.uint8] | None = None) -> object:
    """Voxel-downsampled copy of a camera-frame scan (colours averaged) with normals oriented towards its camera (the origin)."""
    o3d = open3d()
    pcd = to_o3d(points, colors).voxel_down_sample(voxel)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    return pcd


def has_texture(colors: NDArray[np.uint8] | None, min_std: float = 8.0) -> bool:
    """True when the colours vary enough (luminance std >= ``min_std`` of 255) to guide registration."""
    if colors is None or len(colors) == 0:
        return False
    luminance = np.asarray(colors, np.float64)[:, :3] @ np.array([0.299, 0.587, 0.114])
    return float(luminance.std()) >= min_std


def fpfh(pcd: object, voxel: float) -> object:
    """FPFH features of a prepared cloud (radius 5 voxels)."""
    o3d = open3d()
    return o3d.pipelines.registration.compute_fpfh_feature(pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))


@dataclass
class PairResult:
    """One registered pair of scans.

    Attributes
    ----------
    source, target : int
        Scan indices; ``transformation`` maps the source's frame into the target's.
    transformation : (4, 4) float64
    fitness : float
        Share of source points with a target point within ``1.5 voxel`` (after refinement).
    rmse : float
        RMS distance of those correspondences, metres.
    kind : {'odometry', 'loop'}
    method : str
        How the initial guess was found ('turntable', 'fpfh+ransac', 'chained').
    information : (6, 6) float64
    accepted : bool
        Used in the pose graph.
    """

    source: int
    target: int
    transformation: NDArray[np.float64]
    fitness: float
    rmse: float
    kind: str
    method: str
    information: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.eye(6))
    accepted: bool = True


def global_registration(source: object, target: object, source_features: object, target_features: object, voxel: float,
                        seed: int = 0) -> NDArray[np.float64]:
    """RANSAC over FPFH matches (mutual filter, edge-length and distance checks); ``T[target <- source]`` (4, 4)."""
    o3d = open3d()
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    distance = 1.5 * voxel
    result = reg.registration_ransac_based_on_feature_matching(
        source, target, source_features, target_features, True, distance,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
        reg.RANSACConvergenceCriteria(100_000, 0.999))
    return np.asarray(result.transformation, np.float64).copy()


def rotation_deviation_deg(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Angle (degrees) of the rotation between two rigid transforms (4, 4)."""
    r = a[:3, :3].T @ b[:3, :3]
    return math.degrees(math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1) / 2))))


COLORED_ICP_GEOMETRIC_WEIGHT = 0.999
"""lambda_geometric of coloured ICP: the geometry decides every direction it constrains; the colour term
only holds the directions it leaves free. Measured on the real mug's simulated scans (24 deg steps):
median / max rotation error 0.12 / 0.25 deg at 0.999, 0.46 / 1.2 deg at Open3D's default 0.968, and a
20 deg slide for pure point-to-plane ICP where the handle is out of view."""


def refine(source: tuple[object, object], target: tuple[object, object], init: NDArray[np.float64], voxel: float,
           color: bool = False) -> tuple[NDArray[np.float64], float, float, NDArray[np.float64], str]:
    """ICP of (coarse, fine) cloud pairs from an initial ``T[target <- source]``.

    Two stages: a correspondence distance of 4 voxels on the coarse clouds (2 voxels), then 1.5 voxels
    on the fine ones (1 voxel). Point-to-plane ICP, or with ``color`` (textured scans), on the fine
    clouds both times, coloured ICP (Park et al. 2017, :data:`COLORED_ICP_GEOMETRIC_WEIGHT`), which cannot slide along
    a symmetry of the shape (a cylinder turning about its own axis) when the texture is not symmetric.

    Returns
    -------
    transformation (4, 4), fitness, inlier RMSE (metres), information matrix (6, 6) at the fine scale,
    and which ICP ran ('icp' or 'colored-icp')
    """
    o3d = open3d()
    reg = o3d.pipelines.registration
    criteria = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=50)
    estimation = (reg.TransformationEstimationForColoredICP(lambda_geometric=COLORED_ICP_GEOMETRIC_WEIGHT) if color
                  else reg.TransformationEstimationPointToPlane())
    transform = np.asarray(init, np.float64)
    # coloured ICP on the fine clouds only: the coarse clouds' averaged colours are too blurred to hold a slide
    stages = ((1, 4.0 * voxel), (1, 1.5 * voxel)) if color else ((0, 4.0 * voxel), (1, 1.5 * voxel))
    for level, distance in stages:
        try:
            if color:
                result = reg.registration_colored_icp(source[level], target[level], distance, transform, estimation, criteria)
            else:
                result = reg.registration_icp(source[level], target[level], distance, transform, estimation, criteria)
        except RuntimeError:  # coloured ICP without any correspondence: the scans do not overlap
            return transform, 0.0, 0.0, np.eye(6), "colored-icp" if color else "icp"
        transform = np.asarray(result.transformation, np.float64).copy()
    information = np.asarray(reg.get_information_matrix_from_point_clouds(source[1], target[1], 1.5 * voxel, transform))
    return transform, float(result.fitness), float(result.inlier_rmse), information, "colored-icp" if color else "icp"


def evaluate_pair(source: object, target: object, transform: NDArray[np.float64], voxel: float) -> tuple[float, float]:
    """Fitness and inlier RMSE of ``transform`` (``T[target <- source]``) at ``1.5 voxel``."""
    o3d = open3d()
    result = o3d.pipelines.registration.evaluate_registration(source, target, 1.5 * voxel, transform)
    return float(result.fitness), float(result.inlier_rmse)


@dataclass
class Registration:
    """Scans registered into the frame of scan 0.

    Attributes
    ----------
    poses : list of (4, 4) float64
        Scan i camera frame -> scan 0 camera frame, after the pose graph.
    pairs : list of PairResult
        Every pair tried (odometry and loop closures), with fitness and RMSE re-evaluated at the
        final poses.
    mode : str
        'turntable (given axis)', 'turntable (estimated axis)' or 'global (unknown angles)'.
    table_axis, table_point : (3,) float64 or None
        The table axis used for the coarse alignment (scan-0 camera frame), if any.
    notes : list of str
    """

    poses: list[NDArray[np.float64]]
    pairs: list[PairResult]
    mode: str
    table_axis: NDArray[np.float64] | None = None
    table_point: NDArray[np.float64] | None = None
    notes: list[str] = field(default_factory=list)


def signed_angle_about(transform: NDArray[np.float64], axis: NDArray[np.float64]) -> float:
    """The turn (degrees, right-handed about ``axis``) of a rigid motion's rotation part, in (-180, 180]."""
    w, _, angle = screw_axis(transform)
    return angle if w @ axis >= 0 else -angle


def _axis_cost(level: tuple, transform: NDArray[np.float64], tau: float) -> float:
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
        e = e + np.sum((colors[ok] - target_colors[j]) ** 2, axis=1) / 60.0 ** 2
    cost[ok] = np.minimum(e, 1.0)
    return float(cost.mean())


def _cost_level(source: object, target: object, color: bool) -> tuple:
    from scipy.spatial import cKDTree

    tp = np.asarray(target.points)
    colors = np.asarray(source.colors) * 255.0 if color and source.has_colors() else None
    target_colors = np.asarray(target.colors) * 255.0 if color and target.has_colors() else None
    return np.asarray(source.points), colors, cKDTree(tp), tp, np.asarray(target.normals), target_colors


def search_turn(source: tuple[object, object], target: tuple[object, object], axis: NDArray[np.float64],
                point: NDArray[np.float64], angle_deg: float, search_deg: float, voxel: float,
                color: bool = False, step_deg: float = 0.5) -> NDArray[np.float64]:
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


def register_scans(clouds: Sequence[NDArray[np.floating]], names: Sequence[str], voxel: float, *,
                   colors: Sequence[NDArray[np.uint8]] | None = None, angles_deg: Sequence[float] | None = None,
                   table_axis: NDArray[np.float64] | None = None, table_point: NDArray[np.float64] | None = None,
                   turntable: bool = True, min_fitness: float = 0.3, loop_closures: bool = True,
                   prior_tolerance_deg: float = 5.0, seed: int = 0,
                   progress: ProgressCallback | None = None) -> Registration:
    """Register turntable scans (in table order) into scan 0's camera frame.

    Parameters
    ----------
    clouds : sequence of (N_i, 3) arrays
        Each scan in its own camera frame, metres.
    names : sequence of str
        For messages.
    voxel : float
        Registration voxel size, metres (ICP at 2 voxels, then 1).
    colors : sequence of (N_i, 3) uint8, optional
        Scan colours; when every scan is textured, coloured ICP guards against sliding.
    angles_deg : sequence of float, optional
        Table angle of each scan; None: unknown (global registration of neighbouring scans).
    table_axis, table_point : (3,) arrays, optional
        The table's up axis and a point on it in the camera frame (the scanner's calibration);
        estimated when not given.
    turntable : bool
        The scans differ by turns about one fixed axis (a rotary table). With unknown angles the axis
        is estimated from global registrations of neighbouring pairs, and each pair then starts from
        the best turn about it over the whole circle (:func:`search_turn`); False: free 6-DOF
        registration from the global matches only (hand-held scans).
    min_fitness : float
        Minimal ICP fitness of neighbouring scans.
    loop_closures : bool
        Add ``i -> i + 2`` and last -> first edges to the pose graph.
    prior_tolerance_deg : float
        An ICP result that turns more than this away from its turntable prior (the known angles, or
        the turn search) slid along a symmetry of the object; the best turn about the axis within
        twice the tolerance of the prior is used instead.

    Raises
    ------
    RegistrationError
        Neighbouring scans that do not overlap (fitness below ``min_fitness``).
    """
    o3d = open3d()
    reg = o3d.pipelines.registration
    n = len(clouds)
    if n == 1:
        return Registration([np.eye(4)], [], "single scan", None, None, ["one scan: nothing to register"])
    notes: list[str] = []
    color = colors is not None and all(has_texture(c) for c in colors)
    fine = [prepare(c, voxel, colors[i] if colors is not None else None) for i, c in enumerate(clouds)]
    coarse = []
    for pcd in fine:
        c = pcd.voxel_down_sample(2 * voxel)
        c.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=30))
        c.orient_normals_towards_camera_location(np.zeros(3))
        coarse.append(c)
    levels = list(zip(coarse, fine))
    features: list[object | None] = [None] * n

    def feature(i: int) -> object:
        if features[i] is None:
            features[i] = fpfh(coarse[i], 2 * voxel)
        return features[i]

    def global_pair(source: int, target: int) -> NDArray[np.float64]:
        return global_registration(coarse[source], coarse[target], feature(source), feature(target), 2 * voxel, seed + source)

    def check(source: int, target: int, fitness: float) -> None:
        if fitness < min_fitness:
            raise RegistrationError(
                f"scan {names[source]!r} does not overlap scan {names[target]!r}: registration fitness {fitness:.3f} is below "
                f"{min_fitness:g} (share of points within {1.5 * voxel * 1000:.3g} mm after ICP); the scans do not show the "
                "same object from neighbouring angles", names[source], names[target], fitness, min_fitness)

    known = angles_deg is not None
    angles = [float(a) for a in angles_deg] if known else None
    axis = point = None
    free: dict[tuple[int, int], tuple] = {}
    if known and table_axis is not None and table_point is not None:
        axis = np.asarray(table_axis, np.float64) / np.linalg.norm(table_axis)
        point = np.asarray(table_point, np.float64)
        mode = "turntable (given axis)"
    else:
        for i in range(n - 1):  # neighbouring pairs without a prior: global registration, then ICP
            free[(i + 1, i)] = refine(levels[i + 1], levels[i], global_pair(i + 1, i), voxel, color)
            if progress:
                progress("global registration", i + 1, n - 1)
        good = [(k, v) for k, v in free.items() if v[1] >= min_fitness]
        if known:
            if not good:
                k, v = max(free.items(), key=lambda kv: kv[1][1])
                check(*k, v[1])
            axis, point, used = estimate_table_axis([v[0] for _, v in good], [angles[k[0]] - angles[k[1]] for k, _ in good])
            notes.append(f"table axis estimated from {used} of {n - 1} neighbouring pairs")
            mode = "turntable (estimated axis)"
        elif turntable and good:
            axis, point, used = estimate_table_axis([v[0] for _, v in good], None)
            notes.append(f"table axis estimated from {used} of {n - 1} neighbouring pairs (unknown angles)")
            mode = "turntable (unknown angles)"
        else:
            mode = "global (unknown angles)"

    def register_pair(source: int, target: int, init: NDArray[np.float64], method: str,
                      anchored: bool) -> tuple[NDArray[np.float64], float, float, NDArray[np.float64], str]:
        """ICP from ``init``; with ``anchored`` (a turntable prior) a result far from it is replaced by the best turn."""
        transform, fitness, rmse, info, kind = refine(levels[source], levels[target], init, voxel, color)
        if anchored and axis is not None and rotation_deviation_deg(init, transform) > prior_tolerance_deg:
            transform = search_turn(levels[source], levels[target], axis, point, signed_angle_about(init, axis),
                                    2 * prior_tolerance_deg, voxel, color)
            fitness, rmse = evaluate_pair(levels[source][1], levels[target][1], transform, voxel)
            info = np.asarray(reg.get_information_matrix_from_point_clouds(levels[source][1], levels[target][1],
                                                                           1.5 * voxel, transform))
            kind = f"turn (ICP left the prior by > {prior_tolerance_deg:g} deg)"
        return transform, fitness, rmse, info, f"{method}+{kind}"

    poses: list[NDArray[np.float64]] = turntable_poses(angles, axis, point) if known else [np.eye(4)]
    pairs: list[PairResult] = []
    for i in range(n - 1):
        s, t = i + 1, i
        if known:
            result = register_pair(s, t, rotation_about_axis(axis, point, -(angles[s] - angles[t])), "turntable", True)
            if result[1] < min_fitness:  # a slipped object or a bad axis: try without the prior
                alt = register_pair(s, t, global_pair(s, t), "fpfh+ransac", False)
                result = alt if alt[1] > result[1] else result
        elif axis is not None:  # turntable, unknown angles: the best turn about the estimated axis, then ICP
            turn = search_turn(levels[s], levels[t], axis, point, 0.0, 180.0, voxel, color, step_deg=2.0)
            result = register_pair(s, t, turn, "turn search", True)
        else:
            result = (*free[(s, t)][:4], f"fpfh+ransac+{free[(s, t)][4]}")
        transform, fitness, rmse, info, method = result
        check(s, t, fitness)
        pairs.append(PairResult(s, t, transform, fitness, rmse, "odometry", method, info))
        if not known:
            poses.append(poses[i] @ transform)
        if progress:
            progress("register", i + 1, n - 1)

    loops: list[tuple[int, int]] = []
    if loop_closures and n >= 3:
        loops = [(i + 2, i) for i in range(n - 2)] + ([(n - 1, 0)] if n >= 4 else [])
    for source, target in loops:
        init = np.linalg.inv(poses[target]) @ poses[source]
        transform, fitness, rmse, info, method = register_pair(source, target, init, "chained", known)
        accepted = fitness >= min_fitness
        if not accepted:
            notes.append(f"loop closure {names[source]} -> {names[target]} dropped (fitness {fitness:.3f} < {min_fitness:g})")
        pairs.append(PairResult(source, target, transform, fitness, rmse, "loop", method, info, accepted))

    graph = reg.PoseGraph()
    for pose in poses:
        graph.nodes.append(reg.PoseGraphNode(pose))
    for pair in pairs:
        if pair.accepted:
            graph.edges.append(reg.PoseGraphEdge(pair.source, pair.target, pair.transformation, pair.information,
                                                 uncertain=pair.kind == "loop"))
    if any(p.kind == "loop" and p.accepted for p in pairs):
        option = reg.GlobalOptimizationOption(max_correspondence_distance=1.5 * voxel, edge_prune_threshold=0.25,
                                              preference_loop_closure=1.0, reference_node=0)
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(),
                                option)
    reference = np.linalg.inv(np.asarray(graph.nodes[0].pose))
    final = [reference @ np.asarray(node.pose, np.float64) for node in graph.nodes]
    for pair in pairs:  # the quality of the final alignment, pair by pair
        relative = np.linalg.inv(final[pair.target]) @ final[pair.source]
        pair.fitness, pair.rmse = evaluate_pair(fine[pair.source], fine[pair.target], relative, voxel)
        if pair.kind == "odometry":
            check(pair.source, pair.target, pair.fitness)
    return Registration(final, pairs, mode, axis, point, notes)
