"""Registration of turntable scans into one frame (Open3D): coarse alignment, ICP, pose graph.

All poses here are **scan i camera frame -> scan 0 camera frame** (4x4, metres): the
reconstruction's working frame is the first scan's camera. Pair transforms are
``T[target <- source]``, as in Open3D.

* **Coarse alignment.** With known table angles the table is a rotation about a fixed axis: scan
  ``i`` maps into scan 0 by the rotation ``-(angle_i - angle_0)`` about the table axis (camera frame),
  :func:`~.turntable.turntable_poses`. The axis is given (a scanner's calibration) or estimated: neighbouring
  scans are registered globally (FPFH features + RANSAC, :func:`global_registration`, then ICP) and
  the screw axes (:func:`~.turntable.screw_axis`) of the motions that turned by the expected step are averaged
  (:func:`~.turntable.estimate_table_axis`). With unknown angles the axis is estimated the same way from all
  good global matches, and each neighbouring pair then starts from the best turn about it over the
  whole circle (:func:`~.turntable.search_turn`, geometry and colour), which a near-symmetric object (a pan, a
  mug whose handle is out of view) cannot fool the way a feature match can.
* **Refinement.** ICP on every neighbouring pair (odometry edges) and on loop closures
  (``i -> i + 2`` and last -> first), :func:`refine`: point-to-plane, or coloured ICP for textured
  scans (a cylinder's surface lets point-to-plane ICP slide about its own axis by 20 deg; its
  texture does not). An ICP result that leaves its turntable prior by more than a tolerance is
  replaced by the best turn near the prior. Then Open3D's pose-graph optimisation
  (Levenberg-Marquardt, line-process pruning of bad loop closures) spreads the residual errors
  around the table instead of letting them accumulate.
* **Failure.** A neighbouring pair whose fitness (share of source points with a target point
  within ``1.5 voxel``) stays below ``min_fitness`` raises :class:`~.errors.RegistrationError` naming the
  scans and the fitness. Loop closures below it are dropped with a note.

Each step is a function (:meth:`PairRegistration.of`, :func:`coarse_alignment`, :func:`odometry`,
:func:`loop_closures`, :func:`optimise_poses`) that :func:`register_scans` calls in turn, with the
options of a :class:`~.settings.RegistrationSettings`.

The turntable geometry (axes, turns, the turn search) is in :mod:`.turntable`. Open3D is imported
lazily (:func:`~viewvote.scans.o3d.open3d`); without it a
:class:`~viewvote.scans.errors.MissingOpen3DError` (a :class:`~.errors.ReconstructionError`) says how
to install it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..settings import ProgressCallback
from .errors import RegistrationError
from .o3d import open3d, single_threaded, to_o3d
from .scan import Scan
from .settings import RegistrationSettings
from .turntable import (
    estimate_table_axis,
    rotation_about_axis,
    rotation_deviation_deg,
    search_turn,
    signed_angle_about,
    turntable_poses,
)

PairFit = tuple[NDArray[np.float64], float, float, NDArray[np.float64], str]
"""A registered pair: ``T[target <- source]`` (4, 4), fitness, inlier RMSE (metres), information (6, 6), method."""


def prepare(points: NDArray[np.floating], voxel: float, colors: NDArray[np.uint8] | None = None) -> Any:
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


def fpfh(pcd: Any, voxel: float) -> Any:
    """FPFH features of a prepared cloud (radius 5 voxels)."""
    o3d = open3d()
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100)
    return o3d.pipelines.registration.compute_fpfh_feature(pcd, search)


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


def global_registration(
    source: Any, target: Any, source_features: Any, target_features: Any, voxel: float, seed: int = 0
) -> NDArray[np.float64]:
    """RANSAC over FPFH matches (mutual filter, edge-length and distance checks); ``T[target <- source]`` (4, 4)."""
    o3d = open3d()
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)
    distance = 1.5 * voxel
    result = reg.registration_ransac_based_on_feature_matching(
        source,
        target,
        source_features,
        target_features,
        True,
        distance,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
        reg.RANSACConvergenceCriteria(100_000, 0.999),
    )
    return np.asarray(result.transformation, np.float64).copy()


COLORED_ICP_GEOMETRIC_WEIGHT = 0.999
"""lambda_geometric of coloured ICP: the geometry decides every direction it constrains; the colour term
only holds the directions it leaves free. Measured on the real mug's simulated scans (24 deg steps):
median / max rotation error 0.12 / 0.25 deg at 0.999, 0.46 / 1.2 deg at Open3D's default 0.968, and a
20 deg slide for pure point-to-plane ICP where the handle is out of view."""


def refine(
    source: tuple[Any, Any], target: tuple[Any, Any], init: NDArray[np.float64], voxel: float, color: bool = False
) -> PairFit:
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
    estimation = (
        reg.TransformationEstimationForColoredICP(lambda_geometric=COLORED_ICP_GEOMETRIC_WEIGHT)
        if color
        else reg.TransformationEstimationPointToPlane()
    )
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
    information = information_matrix(source[1], target[1], transform, voxel)
    return transform, float(result.fitness), float(result.inlier_rmse), information, "colored-icp" if color else "icp"


def evaluate_pair(source: Any, target: Any, transform: NDArray[np.float64], voxel: float) -> tuple[float, float]:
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


def auto_voxel(scans: Sequence[Scan]) -> float:
    """Registration voxel (metres): 1/100 of the median diagonal of the scans' 1-99 % quantile boxes (outliers ignored)."""
    diagonals = [float(np.linalg.norm(np.diff(np.quantile(s.points, [0.01, 0.99], axis=0), axis=0))) for s in scans]
    return float(np.median(diagonals)) / 100.0


@dataclass
class PairRegistration:
    """The scans at two scales (coarse: 2 voxels, fine: 1 voxel) and how a pair of them is registered.

    Attributes
    ----------
    levels : list of (coarse, fine) Open3D point clouds
        Each scan, voxel-downsampled, with normals towards its camera.
    names : list of str
    voxel : float
        Metres.
    color : bool
        Every scan is textured: coloured ICP.
    settings : RegistrationSettings
    axis, point : (3,) float64 or None
        The table axis once known (given or estimated), scan-0 camera frame.
    """

    levels: list[tuple[Any, Any]]
    names: list[str]
    voxel: float
    color: bool
    settings: RegistrationSettings
    axis: NDArray[np.float64] | None = None
    point: NDArray[np.float64] | None = None
    features: dict[int, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def of(cls, scans: Sequence[Scan], voxel: float, settings: RegistrationSettings) -> PairRegistration:
        """Prepare the scans (camera frames, metres) at both scales."""
        o3d = open3d()
        color = all(has_texture(s.colors) for s in scans)
        levels = []
        for scan in scans:
            fine = prepare(scan.points, voxel, scan.colors)
            coarse = fine.voxel_down_sample(2 * voxel)
            coarse.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=30))
            coarse.orient_normals_towards_camera_location(np.zeros(3))
            levels.append((coarse, fine))
        return cls(levels, [s.name for s in scans], voxel, color, settings)

    def global_pair(self, source: int, target: int) -> NDArray[np.float64]:
        """``T[target <- source]`` from FPFH features + RANSAC on the coarse clouds."""
        for i in (source, target):
            if i not in self.features:
                self.features[i] = fpfh(self.levels[i][0], 2 * self.voxel)
        return global_registration(
            self.levels[source][0],
            self.levels[target][0],
            self.features[source],
            self.features[target],
            2 * self.voxel,
            self.settings.seed + source,
        )

    def check(self, source: int, target: int, fitness: float) -> None:
        """Raise :class:`RegistrationError` when neighbouring scans do not overlap enough."""
        threshold = self.settings.min_fitness
        if fitness < threshold:
            raise RegistrationError(
                f"scan {self.names[source]!r} does not overlap scan {self.names[target]!r}: registration fitness {fitness:.3f} "
                f"is below {threshold:g} (share of points within {1.5 * self.voxel * 1000:.3g} mm after ICP); the scans do "
                "not show the same object from neighbouring angles",
                self.names[source],
                self.names[target],
                fitness,
                threshold,
            )

    def register(self, source: int, target: int, init: NDArray[np.float64], method: str, anchored: bool) -> PairFit:
        """ICP from ``init``; with ``anchored`` (a turntable prior) a result far from it is replaced by the best turn."""
        src, dst = self.levels[source], self.levels[target]
        transform, fitness, rmse, info, kind = refine(src, dst, init, self.voxel, self.color)
        tolerance = self.settings.prior_tolerance_deg
        if anchored and self.axis is not None and self.point is not None and rotation_deviation_deg(init, transform) > tolerance:
            transform = search_turn(
                src, dst, self.axis, self.point, signed_angle_about(init, self.axis), 2 * tolerance, self.voxel, self.color
            )
            fitness, rmse = evaluate_pair(src[1], dst[1], transform, self.voxel)
            info = information_matrix(src[1], dst[1], transform, self.voxel)
            kind = f"turn (ICP left the prior by > {tolerance:g} deg)"
        return transform, fitness, rmse, info, f"{method}+{kind}"


def information_matrix(source: Any, target: Any, transform: NDArray[np.float64], voxel: float) -> NDArray[np.float64]:
    """Open3D's information matrix (6, 6) of a pair at ``1.5 voxel``."""
    reg = open3d().pipelines.registration
    return np.asarray(reg.get_information_matrix_from_point_clouds(source, target, 1.5 * voxel, transform))


def coarse_alignment(
    pairs: PairRegistration, angles: list[float] | None, progress: ProgressCallback | None = None
) -> tuple[str, dict[tuple[int, int], PairFit], list[str]]:
    """Find the table axis (given, or estimated from global registrations of neighbouring pairs).

    Sets ``pairs.axis`` and ``pairs.point`` when an axis is known or estimated.

    Returns
    -------
    mode : str
    free : dict
        ``(i + 1, i)`` -> the ICP-refined global registration (empty with a given axis).
    notes : list of str
    """
    settings, n = pairs.settings, len(pairs.levels)
    if angles is not None and settings.table_axis is not None and settings.table_point is not None:
        axis = np.asarray(settings.table_axis, np.float64)
        pairs.axis, pairs.point = axis / np.linalg.norm(axis), np.asarray(settings.table_point, np.float64)
        return "turntable (given axis)", {}, []
    free: dict[tuple[int, int], PairFit] = {}
    for i in range(n - 1):  # neighbouring pairs without a prior: global registration, then ICP
        free[(i + 1, i)] = refine(pairs.levels[i + 1], pairs.levels[i], pairs.global_pair(i + 1, i), pairs.voxel, pairs.color)
        if progress:
            progress("global registration", i + 1, n - 1)
    good = [(k, v) for k, v in free.items() if v[1] >= settings.min_fitness]
    if angles is not None:
        if not good:
            k, v = max(free.items(), key=lambda kv: kv[1][1])
            pairs.check(*k, v[1])
        pairs.axis, pairs.point, used = estimate_table_axis(
            [v[0] for _, v in good], [angles[k[0]] - angles[k[1]] for k, _ in good]
        )
        return "turntable (estimated axis)", free, [f"table axis estimated from {used} of {n - 1} neighbouring pairs"]
    if settings.turntable and good:
        pairs.axis, pairs.point, used = estimate_table_axis([v[0] for _, v in good], None)
        return (
            "turntable (unknown angles)",
            free,
            [f"table axis estimated from {used} of {n - 1} neighbouring pairs (unknown angles)"],
        )
    return "global (unknown angles)", free, []


def _odometry_pair(
    pairs: PairRegistration, angles: list[float] | None, free: dict[tuple[int, int], PairFit], s: int, t: int
) -> PairFit:
    axis, point = pairs.axis, pairs.point
    if angles is not None and axis is not None and point is not None:  # known angles: ICP from the turntable prior
        result = pairs.register(s, t, rotation_about_axis(axis, point, -(angles[s] - angles[t])), "turntable", True)
        if result[1] < pairs.settings.min_fitness:  # a slipped object or a bad axis: try without the prior
            alt = pairs.register(s, t, pairs.global_pair(s, t), "fpfh+ransac", False)
            result = alt if alt[1] > result[1] else result
        return result
    if axis is not None and point is not None:  # turntable, unknown angles: the best turn about the axis, then ICP
        turn = search_turn(pairs.levels[s], pairs.levels[t], axis, point, 0.0, 180.0, pairs.voxel, pairs.color, step_deg=2.0)
        return pairs.register(s, t, turn, "turn search", True)
    transform, fitness, rmse, info, kind = free[(s, t)]
    return transform, fitness, rmse, info, f"fpfh+ransac+{kind}"


def odometry(
    pairs: PairRegistration,
    angles: list[float] | None,
    free: dict[tuple[int, int], PairFit],
    progress: ProgressCallback | None = None,
) -> tuple[list[NDArray[np.float64]], list[PairResult]]:
    """Register every scan onto the previous one; the initial poses (scan i -> scan 0) and the odometry pairs.

    With known angles the poses are the table's turns; otherwise they are chained from the pairs.
    """
    n, axis, point = len(pairs.levels), pairs.axis, pairs.point
    known = angles is not None
    poses = turntable_poses(angles, axis, point) if angles is not None and axis is not None and point is not None else [np.eye(4)]
    results: list[PairResult] = []
    for i in range(n - 1):
        transform, fitness, rmse, info, method = _odometry_pair(pairs, angles, free, i + 1, i)
        pairs.check(i + 1, i, fitness)
        results.append(PairResult(i + 1, i, transform, fitness, rmse, "odometry", method, info))
        if not known:
            poses.append(poses[i] @ transform)
        if progress:
            progress("register", i + 1, n - 1)
    return poses, results


def loop_closures(
    pairs: PairRegistration, poses: Sequence[NDArray[np.float64]], anchored: bool
) -> tuple[list[PairResult], list[str]]:
    """ICP on ``i -> i + 2`` and last -> first from the chained poses; those below ``min_fitness`` are not accepted."""
    n, threshold = len(poses), pairs.settings.min_fitness
    loops = [(i + 2, i) for i in range(n - 2)] + ([(n - 1, 0)] if n >= 4 else []) if n >= 3 else []
    results, notes = [], []
    for source, target in loops:
        init = np.linalg.inv(poses[target]) @ poses[source]
        transform, fitness, rmse, info, method = pairs.register(source, target, init, "chained", anchored)
        accepted = fitness >= threshold
        if not accepted:
            notes.append(
                f"loop closure {pairs.names[source]} -> {pairs.names[target]} dropped (fitness {fitness:.3f} < {threshold:g})"
            )
        results.append(PairResult(source, target, transform, fitness, rmse, "loop", method, info, accepted))
    return results, notes


def optimise_poses(poses: Sequence[NDArray[np.float64]], pairs: Sequence[PairResult], voxel: float) -> list[NDArray[np.float64]]:
    """Open3D's pose-graph optimisation (when a loop closure was accepted); poses scan i -> scan 0 (4, 4)."""
    reg = open3d().pipelines.registration
    graph = reg.PoseGraph()
    for pose in poses:
        graph.nodes.append(reg.PoseGraphNode(pose))
    for pair in pairs:
        if pair.accepted:
            graph.edges.append(
                reg.PoseGraphEdge(pair.source, pair.target, pair.transformation, pair.information, uncertain=pair.kind == "loop")
            )
    if any(p.kind == "loop" and p.accepted for p in pairs):
        option = reg.GlobalOptimizationOption(
            max_correspondence_distance=1.5 * voxel, edge_prune_threshold=0.25, preference_loop_closure=1.0, reference_node=0
        )
        reg.global_optimization(
            graph, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(), option
        )
    reference = np.linalg.inv(np.asarray(graph.nodes[0].pose))
    return [reference @ np.asarray(node.pose, np.float64) for node in graph.nodes]


def register_scans(
    scans: Sequence[Scan], settings: RegistrationSettings | None = None, *, progress: ProgressCallback | None = None
) -> Registration:
    """Register turntable scans (in table order) into scan 0's camera frame.

    Steps: :meth:`PairRegistration.of` (both scales), :func:`coarse_alignment` (the table axis),
    :func:`odometry` (neighbouring pairs), :func:`loop_closures`, :func:`optimise_poses`, and the
    fitness of every pair re-evaluated at the final poses.

    Parameters
    ----------
    scans : sequence of Scan
        Each scan's points (N_i, 3) in its own camera frame (metres) and colours (N_i, 3) uint8; when
        every scan is textured, coloured ICP guards against sliding.
    settings : RegistrationSettings, optional
        Table angles and axis when known, voxel (default :func:`auto_voxel`), fitness threshold.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Raises
    ------
    RegistrationError
        Neighbouring scans that do not overlap (fitness below ``settings.min_fitness``).
    SettingsError
        Table angles that do not match the number of scans.

    Notes
    -----
    Deterministic: the same scans and settings give the same poses, bit for bit, in one process
    and from run to run. The RANSAC of global registration is seeded (``settings.seed``, plus the
    source scan's index for each pair), and Open3D runs on one thread meanwhile
    (:func:`~.o3d.single_threaded`): its threads share the seeded generator and sum partial results
    in the order they finish. Measured on 2 busy cores, the mug's 15 scans with unknown angles: no
    loss on a turntable (9-10 s), about 10 % for global registration (4.4 s -> 5.0 s). Registrations
    in other threads of the process wait meanwhile.
    """
    settings = settings or RegistrationSettings()
    open3d()
    if len(scans) == 1:
        return Registration([np.eye(4)], [], "single scan", None, None, ["one scan: nothing to register"])
    angles = settings.table_angles(len(scans))
    with single_threaded():  # seeded RANSAC and ICP give the same bits only on one thread
        pairs = PairRegistration.of(scans, settings.voxel_size or auto_voxel(scans), settings)
        mode, free, notes = coarse_alignment(pairs, angles, progress)
        poses, odometry_pairs = odometry(pairs, angles, free, progress)
        loops, dropped = loop_closures(pairs, poses, angles is not None) if settings.loop_closures else ([], [])
        results = odometry_pairs + loops
        final = optimise_poses(poses, results, pairs.voxel)
        for pair in results:  # the quality of the final alignment, pair by pair
            relative = np.linalg.inv(final[pair.target]) @ final[pair.source]
            pair.fitness, pair.rmse = evaluate_pair(
                pairs.levels[pair.source][1], pairs.levels[pair.target][1], relative, pairs.voxel
            )
            if pair.kind == "odometry":
                pairs.check(pair.source, pair.target, pair.fitness)
    return Registration(final, results, mode, pairs.axis, pairs.point, notes + dropped)
