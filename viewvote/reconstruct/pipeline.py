"""Turntable scans -> one coloured triangle mesh, with a report; and the command-line entry points.

:func:`reconstruct` runs the paper's section 2 on a list of scans (files or :class:`Scan`):

1. **check** every scan (empty, too few points, planar or collinear -> :class:`ScanError`); scans
   above ``max_points_per_scan`` are voxel-downsampled with a note; non-finite points are dropped;
2. **filter** each scan alone: statistical outlier removal (k = 20 neighbours, 2.5 std);
3. **register** (:mod:`.register`): coarse alignment from the table angles (axis given or
   estimated) or global registration and a turn search (unknown angles), point-to-plane or coloured
   ICP, pose graph;
4. **cross-scan consistency**: keep points confirmed by at least ``min_support`` other scans within
   ``consistency_radius``;
5. **fuse** in voxels of ``fuse_voxel`` (points and colours averaged), radius outlier removal,
   normals oriented towards the scans' cameras;
6. **mesh**: Poisson (density- and distance-trimmed) or ball pivoting; vertex colours from the points;
7. **frame**: the result is turned upright (+Z = the table axis, origin on the axis at the lowest
   point, +X towards the first camera) so that ``viewvote classify`` sees it the right way up.

Nothing is written unless every step succeeded: a failed registration raises
:class:`RegistrationError` (naming the scan and its fitness) before any file exists.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError
from .._files import write_json_atomic
from ..model.pointcloud import PointCloud, PointCloudNoteWarning, point_spacing, voxel_downsample
from .filter import consistent_masks, radius_inliers, statistical_inliers, voxel_fuse
from .register import ProgressCallback, ReconstructionError, Registration, ScanError, open3d, register_scans, table_frame
from .simulate import Scan, ScanSettings, read_calibration, read_scans, simulate_scans, transform_points, write_scans
from .surface import ORIENTATIONS, ball_pivot_mesh, estimate_normals, poisson_mesh, to_trimesh, transfer_colors, write_mesh

METHODS = ("poisson", "ball-pivoting")
DEFAULT_MAX_POINTS_PER_SCAN = 300_000
MIN_POINTS = 100
FLATNESS = 0.01  # a scan whose thickness (3rd principal std) is below 1 % of its extent is planar


class ReconstructionNoteWarning(PointCloudNoteWarning):
    """The reconstruction changed its input (downsampled a huge scan, dropped non-finite points)."""


@dataclass
class StageCounts:
    """Points kept after each stage, all scans together."""

    input: int = 0
    downsampled: int = 0
    statistical: int = 0
    consistent: int = 0
    fused: int = 0
    radius: int = 0


@dataclass
class ReconstructionReport:
    """What :func:`reconstruct` did.

    Attributes
    ----------
    scans : list of dict
        Per scan: ``name``, ``points`` (input), ``used`` (after downsampling), ``statistical``,
        ``consistent``, ``fitness`` and ``rmse_m`` of its registration onto the previous scan
        (at the final poses; None for the first scan).
    pairs : list of dict
        Every registered pair: ``source``, ``target``, ``kind``, ``method``, ``fitness``, ``rmse_m``, ``accepted``.
    stages : StageCounts
    mode : str
        How the scans were aligned.
    up : str
        How the output's up axis was found.
    settings : dict
    mesh : dict
        ``vertices``, ``faces``, ``method``, ``area_m2``, ``extent_m``.
    frame : (4, 4) list
        Scan 0's camera frame -> output frame.
    poses : list of (4, 4) lists
        Each scan's camera frame -> output frame.
    timings : dict
        Seconds per stage and ``total_s``.
    notes : list of str
    output : str or None
        The written mesh file.
    """

    scans: list[dict[str, object]] = field(default_factory=list)
    pairs: list[dict[str, object]] = field(default_factory=list)
    stages: StageCounts = field(default_factory=StageCounts)
    mode: str = ""
    up: str = ""
    settings: dict[str, object] = field(default_factory=dict)
    mesh: dict[str, object] = field(default_factory=dict)
    frame: list[list[float]] = field(default_factory=list)
    poses: list[list[list[float]]] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    output: str | None = None

    def to_dict(self) -> dict[str, object]:
        """Plain JSON types."""
        return asdict(self)

    def text(self) -> str:
        """A printable summary."""
        s = self.stages
        lines = [f"reconstructed {len(self.scans)} scans ({self.mode}); up: {self.up}",
                 (f"points: {s.input} input -> {s.downsampled} used -> {s.statistical} after statistical filter -> "
                  f"{s.consistent} confirmed by other scans -> {s.fused} fused -> {s.radius} after radius filter")]
        fit = [scan["fitness"] for scan in self.scans if scan["fitness"] is not None]
        rmse = [scan["rmse_m"] for scan in self.scans if scan["rmse_m"] is not None]
        if fit:
            lines.append(f"registration: fitness min {min(fit):.3f} / mean {np.mean(fit):.3f}, inlier RMSE max "
                         f"{max(rmse) * 1000:.3g} mm; {sum(p['kind'] == 'loop' and p['accepted'] for p in self.pairs)} loop closures")
        for scan in self.scans:
            f = "-" if scan["fitness"] is None else f"{scan['fitness']:.3f}"
            r = "-" if scan["rmse_m"] is None else f"{scan['rmse_m'] * 1000:.3g} mm"
            lines.append(f"  {scan['name']}: {scan['points']} points, {scan['used']} used, {scan['consistent']} kept; "
                         f"fitness {f}, RMSE {r}")
        m = self.mesh
        if m:
            lines.append(f"mesh ({m['method']}): {m['vertices']} vertices, {m['faces']} faces, "
                         f"extent {' x '.join(f'{e * 1000:.0f}' for e in m['extent_m'])} mm")
        lines.append("time: " + ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in self.timings.items()))
        lines += [f"note: {n}" for n in self.notes]
        if self.output:
            lines.append(f"wrote {self.output}")
        return "\n".join(lines)


@dataclass
class Reconstruction:
    """The result of :func:`reconstruct_scans`.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Output frame (upright), metres, RGBA vertex colours.
    cloud : PointCloud
        The fused, filtered cloud with oriented normals, output frame, metres.
    poses : list of (4, 4) float64
        Scan camera frame -> output frame.
    frame : (4, 4) float64
        Scan 0's camera frame -> output frame.
    registration : Registration
    report : ReconstructionReport
    """

    mesh: object
    cloud: PointCloud
    poses: list[NDArray[np.float64]]
    frame: NDArray[np.float64]
    registration: Registration
    report: ReconstructionReport


def check_scan(scan: Scan, min_points: int = MIN_POINTS) -> None:
    """Raise :class:`ScanError` for a scan that is empty, too small, planar or collinear."""
    n = len(scan.points)
    if n == 0:
        raise ScanError(f"scan {scan.name!r} is empty (no points)")
    if n < min_points:
        raise ScanError(f"scan {scan.name!r} has only {n} points; at least {min_points} are needed")
    pts = scan.points[:: max(1, n // 20000)]
    s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if not s[0] > 0:
        raise ScanError(f"scan {scan.name!r} is degenerate: all {n} points coincide")
    if s[1] <= FLATNESS * s[0]:
        raise ScanError(f"scan {scan.name!r} is degenerate: its points are collinear (spread ratio {s[1] / s[0]:.2g})")
    if s[2] <= FLATNESS * s[0]:
        raise ScanError(f"scan {scan.name!r} is degenerate: its points are planar (thickness ratio {s[2] / s[0]:.2g}); "
                        "a flat patch cannot be registered")


def _prepare_scan(scan: Scan, max_points: int, notes: list[str]) -> Scan:
    finite = np.isfinite(scan.points).all(axis=1)
    if not finite.all():
        notes.append(f"{scan.name}: dropped {int((~finite).sum())} points with non-finite coordinates")
        warnings.warn(notes[-1], ReconstructionNoteWarning, stacklevel=3)
        scan = Scan(scan.points[finite], scan.colors[finite], scan.name, scan.pose, scan.table_angle, scan.true_table_angle)
    check_scan(scan)
    if len(scan) > max_points:
        rgba = np.hstack([scan.colors[:, :3], np.full((len(scan), 1), 255, np.uint8)])
        small, side = voxel_downsample(PointCloud(scan.points.astype(np.float32), rgba), max_points)
        notes.append(f"{scan.name}: {len(scan)} points voxel-downsampled to {len(small)} (voxel {side * 1000:.3g} mm; "
                     f"limit max_points_per_scan={max_points})")
        warnings.warn(notes[-1], ReconstructionNoteWarning, stacklevel=3)
        scan = Scan(small.points.astype(np.float64), small.colors[:, :3].copy(), scan.name, scan.pose, scan.table_angle,
                    scan.true_table_angle)
    return scan


def auto_voxel(scans: Sequence[Scan]) -> float:
    """Registration voxel (metres): 1/100 of the median diagonal of the scans' 1-99 % quantile boxes (outliers ignored)."""
    diagonals = [float(np.linalg.norm(np.diff(np.quantile(s.points, [0.01, 0.99], axis=0), axis=0))) for s in scans]
    return float(np.median(diagonals)) / 100.0


def _angles(n: int, step: float | None, angles: Sequence[float] | None) -> list[float] | None:
    if step is not None and angles is not None:
        raise SettingsError("give either turntable_step_deg or table_angles_deg, not both")
    if angles is not None:
        if len(angles) != n:
            raise SettingsError(f"{len(angles)} table angles for {n} scans")
        return [float(a) for a in angles]
    if step is not None:
        if not 0 < abs(step) < 360 or not math.isfinite(step):
            raise SettingsError(f"turntable step must be within (0, 360) degrees (sign: direction), got {step}")
        return [i * float(step) for i in range(n)]
    return None


def reconstruct_scans(
    scans: Sequence[Scan | str | os.PathLike[str]] | str | os.PathLike[str],
    turntable_step_deg: float | None = None,
    *,
    table_angles_deg: Sequence[float] | None = None,
    table_axis: Sequence[float] | None = None,
    table_point: Sequence[float] | None = None,
    voxel_size: float | None = None,
    fuse_voxel: float | None = None,
    turntable: bool = True,
    min_fitness: float = 0.3,
    min_support: int | None = None,
    consistency_radius: float | None = None,
    statistical_k: int = 20,
    statistical_std: float = 2.5,
    method: str = "poisson",
    poisson_depth: int = 8,
    density_quantile: float = 0.02,
    trim_distance: float | None = None,
    orient: str = "cameras",
    max_points_per_scan: int = DEFAULT_MAX_POINTS_PER_SCAN,
    loop_closures: bool = True,
    output: str | os.PathLike[str] | None = None,
    seed: int = 0,
    progress: ProgressCallback | None = None,
) -> Reconstruction:
    """Reconstruct a coloured mesh from turntable scans (see the module docstring for the steps).

    Parameters
    ----------
    scans : sequence of Scan or paths, or a folder written by :func:`write_scans`
        In table order; points in each scan's camera frame, metres.
    turntable_step_deg : float, optional
        Table angle between consecutive scans (scan i at ``i * step``); None and no
        ``table_angles_deg``: unknown angles, global registration.
    table_angles_deg : sequence of float, optional
        The table angle of every scan instead of a fixed step.
    table_axis, table_point : 3 floats, optional
        The table's up axis and a point of it in the camera frame (a scanner calibration,
        ``poses.json``'s ``calibration``); estimated when not given.
    voxel_size : float, optional
        Registration voxel, metres (default: 1/100 of the scans' median bounding-box diagonal).
    fuse_voxel : float, optional
        Voxel of the fused cloud (default: ``voxel_size``).
    turntable : bool
        The scans were taken on a rotary table (one fixed axis); registrations are checked against
        turns about it, which stops ICP from sliding along an object's symmetry (a mug without its
        handle in view). False for hand-held scans.
    min_fitness : float
        Minimal registration fitness of neighbouring scans.
    min_support : int, optional
        Other scans that must confirm a point (default: 2, or 1 with fewer than 4 scans; 0 disables).
    consistency_radius : float, optional
        Metres (default: ``voxel_size``).
    statistical_k, statistical_std : int, float
        Per-scan statistical outlier removal.
    method : {'poisson', 'ball-pivoting'}
    poisson_depth : int
    density_quantile : float
        Poisson vertices below this density quantile are trimmed.
    trim_distance : float, optional
        Poisson vertices farther than this from the fused points are trimmed (default 2 x ``voxel_size``).
    orient : {'cameras', 'tangent-plane'}
        Normal orientation.
    max_points_per_scan : int
        Larger scans are voxel-downsampled (with a note).
    loop_closures : bool
    output : path, optional
        Write the mesh there (.ply or .obj), atomically, after everything succeeded.
    seed : int
        Seed of the RANSAC of global registration.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    Reconstruction

    Raises
    ------
    ScanError, RegistrationError, ReconstructionError, SettingsError, ModelLoadError
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if method not in METHODS:
        raise SettingsError(f"unknown surface method {method!r}; use one of {', '.join(METHODS)}")
    if orient not in ORIENTATIONS:
        raise SettingsError(f"unknown normal orientation {orient!r}; use one of {', '.join(ORIENTATIONS)}")
    if output is not None and Path(output).suffix.lower() not in (".ply", ".obj", ".glb", ".stl", ".off"):
        raise SettingsError(f"{output}: unsupported mesh format {Path(output).suffix or '(none)'}; use .ply or .obj")
    if max_points_per_scan < MIN_POINTS:
        raise SettingsError(f"max_points_per_scan must be at least {MIN_POINTS}, got {max_points_per_scan}")
    open3d()  # fail before any work when Open3D is missing

    if isinstance(scans, (str, os.PathLike)):
        scans = [scans]
    loaded = [s for s in scans if isinstance(s, Scan)]
    paths = [s for s in scans if not isinstance(s, Scan)]
    if loaded and paths:
        raise SettingsError("give scans either as Scan objects or as paths, not both")
    scan_list = list(loaded) if loaded else read_scans(paths)
    if not scan_list:
        raise ScanError("no scans given")
    names = [s.name for s in scan_list]
    if len(set(names)) != len(names):
        scan_list = [Scan(s.points, s.colors, f"{i}:{s.name}", s.pose, s.table_angle, s.true_table_angle)
                     for i, s in enumerate(scan_list)]
        names = [s.name for s in scan_list]
    notes: list[str] = []
    input_counts = [len(s) for s in scan_list]
    stages = StageCounts(input=sum(input_counts))
    scan_list = [_prepare_scan(s, max_points_per_scan, notes) for s in scan_list]
    n = len(scan_list)
    stages.downsampled = sum(len(s) for s in scan_list)
    angles = _angles(n, turntable_step_deg, table_angles_deg)
    if (table_axis is None) != (table_point is None):
        raise SettingsError("give both table_axis and table_point, or neither")
    voxel = float(voxel_size) if voxel_size else auto_voxel(scan_list)
    fuse = float(fuse_voxel) if fuse_voxel else voxel
    if not voxel > 0 or not fuse > 0:
        raise SettingsError(f"voxel sizes must be positive, got {voxel} and {fuse}")
    support_needed = (2 if n >= 4 else min(1, n - 1)) if min_support is None else int(min_support)
    radius = float(consistency_radius) if consistency_radius else voxel
    trim = float(trim_distance) if trim_distance else 2.0 * voxel
    timings["load_s"] = time.perf_counter() - t0

    t = time.perf_counter()
    masks = [statistical_inliers(s.points, statistical_k, statistical_std) for s in scan_list]
    filtered = [s.points[m] for s, m in zip(scan_list, masks)]
    colors = [s.colors[m, :3] for s, m in zip(scan_list, masks)]
    stages.statistical = sum(len(p) for p in filtered)
    timings["statistical_s"] = time.perf_counter() - t

    t = time.perf_counter()
    registration = register_scans(filtered, names, voxel, colors=colors, angles_deg=angles,
                                  table_axis=None if table_axis is None else np.asarray(table_axis, np.float64),
                                  table_point=None if table_point is None else np.asarray(table_point, np.float64),
                                  turntable=turntable, min_fitness=min_fitness, loop_closures=loop_closures, seed=seed,
                                  progress=progress)
    notes += registration.notes
    timings["register_s"] = time.perf_counter() - t

    t = time.perf_counter()
    moved = [transform_points(p, pose) for p, pose in zip(filtered, registration.poses)]
    if support_needed > 0 and n > 1:
        keep = consistent_masks(moved, radius, support_needed)
    else:
        keep = [np.ones(len(p), bool) for p in moved]
    consistent = [p[k] for p, k in zip(moved, keep)]
    consistent_colors = [c[k] for c, k in zip(colors, keep)]
    stages.consistent = sum(len(p) for p in consistent)
    if stages.consistent < MIN_POINTS:
        raise ReconstructionError(f"only {stages.consistent} points are confirmed by {support_needed} other scans "
                                  f"(radius {radius * 1000:.3g} mm); the scans do not agree")
    labels = np.concatenate([np.full(len(p), i) for i, p in enumerate(consistent)])
    points, point_colors, point_labels = voxel_fuse(np.vstack(consistent), np.vstack(consistent_colors), fuse, labels)
    stages.fused = len(points)
    inliers = radius_inliers(points, 2.5 * fuse, 4)
    points, point_colors, point_labels = points[inliers], point_colors[inliers], point_labels[inliers]
    stages.radius = len(points)
    cameras = np.array([pose[:3, 3] for pose in registration.poses])
    normals = estimate_normals(points, 3.0 * fuse, cameras=cameras, labels=point_labels, orient=orient)
    timings["fuse_s"] = time.perf_counter() - t

    t = time.perf_counter()
    if method == "poisson":
        vertices, faces = poisson_mesh(points, normals, depth=poisson_depth, density_quantile=density_quantile,
                                       trim_distance=trim)
    else:
        vertices, faces = ball_pivot_mesh(points, normals, point_spacing(points))
    if len(faces) == 0:
        raise ReconstructionError(f"the {method} surface of {len(points)} fused points has no triangles")
    vertex_colors = transfer_colors(vertices, points, point_colors)
    timings["surface_s"] = time.perf_counter() - t

    axis = point = None
    if registration.table_axis is not None:
        axis, point = registration.table_axis, registration.table_point
    frame, up_how = table_frame(registration.poses, points, axis, point, source=f"table axis of the {registration.mode} registration")
    out_poses = [frame @ p for p in registration.poses]
    mesh = to_trimesh(transform_points(vertices, frame), faces, vertex_colors)
    rotation = frame[:3, :3]
    rgba = np.hstack([point_colors, np.full((len(points), 1), 255, np.uint8)])
    cloud = PointCloud(transform_points(points, frame).astype(np.float32), rgba, (normals @ rotation.T).astype(np.float32))

    report = ReconstructionReport(stages=stages, mode=registration.mode, up=up_how, notes=notes)
    odometry = {p.source: p for p in registration.pairs if p.kind == "odometry"}
    for i, s in enumerate(scan_list):
        pair = odometry.get(i)
        report.scans.append({"name": s.name, "points": int(input_counts[i]), "used": len(s),
                             "statistical": int(masks[i].sum()), "consistent": int(keep[i].sum()),
                             "fitness": None if pair is None else pair.fitness, "rmse_m": None if pair is None else pair.rmse})
    report.pairs = [{"source": names[p.source], "target": names[p.target], "kind": p.kind, "method": p.method,
                     "fitness": p.fitness, "rmse_m": p.rmse, "accepted": p.accepted} for p in registration.pairs]
    report.settings = {"turntable_step_deg": turntable_step_deg, "table_angles_deg": angles, "voxel_m": voxel, "fuse_voxel_m": fuse,
                       "turntable": turntable, "min_fitness": min_fitness, "min_support": support_needed, "consistency_radius_m": radius,
                       "statistical_k": statistical_k, "statistical_std": statistical_std, "method": method,
                       "poisson_depth": poisson_depth, "density_quantile": density_quantile, "trim_distance_m": trim,
                       "orient": orient, "max_points_per_scan": max_points_per_scan, "loop_closures": loop_closures,
                       "table_axis_given": table_axis is not None}
    report.mesh = {"method": method, "vertices": len(mesh.vertices), "faces": len(mesh.faces),
                   "area_m2": float(mesh.area), "extent_m": [float(e) for e in mesh.extents]}
    report.frame = frame.tolist()
    report.poses = [p.tolist() for p in out_poses]
    if output is not None:
        t = time.perf_counter()
        report.output = str(write_mesh(mesh, output))
        timings["write_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    report.timings = timings
    return Reconstruction(mesh, cloud, out_poses, frame, registration, report)


def reconstruct(scans: Sequence[Scan | str | os.PathLike[str]] | str | os.PathLike[str], turntable_step_deg: float | None = None,
                **options: object) -> tuple[object, ReconstructionReport]:
    """:func:`reconstruct_scans`, returning only ``(mesh, report)``: a ``trimesh.Trimesh`` (upright, metres,
    vertex colours; :func:`~viewvote.reconstruct.surface.mesh_to_model` makes it a Model3D) and the report."""
    result = reconstruct_scans(scans, turntable_step_deg, **options)
    return result.mesh, result.report


# ------------------------------------------------------------------------------------- CLI entry points


def simulate_scans_to_dir(mesh_path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
                          settings: ScanSettings | None = None) -> str:
    """``viewvote simulate-scans``: simulate turntable scans of a mesh and write them; returns the printable summary."""
    settings = settings or ScanSettings()
    t = time.perf_counter()
    scan_set = simulate_scans(mesh_path, settings)
    empty = [s.name for s in scan_set if len(s) == 0]
    if len(empty) == len(scan_set):
        raise ScanError(f"{mesh_path}: no scan saw the object (camera elevation {settings.elevation:g} deg, table cut "
                        f"{settings.table_cut:g} m)")
    paths = write_scans(scan_set, out_dir)
    sizes = [len(s) for s in scan_set]
    return (f"wrote {len(paths)} scans to {out_dir} ({min(sizes)}..{max(sizes)} points each, {settings.size} px depth, "
            f"elevation {settings.elevation:g} deg, step {settings.step:g} deg, noise {settings.noise * 1000:g} mm, "
            f"outliers {settings.outliers:.1%}) and {Path(out_dir) / 'poses.json'} in {time.perf_counter() - t:.1f} s")


def reconstruct_files(scan_paths: Sequence[str | os.PathLike[str]], output: str | os.PathLike[str], *,
                      turntable_step_deg: float | None = None, calibration: str | os.PathLike[str] | None = None,
                      report_path: str | os.PathLike[str] | None = None, **options: object) -> ReconstructionReport:
    """``viewvote reconstruct``: scan files (or one folder) -> mesh file; returns the report (``.text()`` prints it).

    Parameters
    ----------
    scan_paths : paths
        Point-cloud files in table order, or one folder from ``simulate-scans``.
    output : path
        The mesh (.ply or .obj), written only on success.
    turntable_step_deg : float, optional
    calibration : path, optional
        A scan folder (or its ``poses.json``) whose ``calibration`` gives the table axis in the camera frame.
    report_path : path, optional
        Also write the report as JSON.
    options
        Passed to :func:`reconstruct_scans`.
    """
    if calibration is not None:
        folder = Path(calibration)
        folder = folder.parent if folder.is_file() else folder
        cal = read_calibration(folder)
        if not cal:
            raise SettingsError(f"{calibration}: holds no table calibration (poses.json with 'calibration')")
        options = {**options, "table_axis": cal["table_axis"], "table_point": cal["table_point"]}
    paths = list(scan_paths)
    result = reconstruct_scans(paths[0] if len(paths) == 1 and Path(paths[0]).is_dir() else paths, turntable_step_deg,
                               output=output, **options)
    if report_path is not None:
        write_json_atomic(report_path, result.report.to_dict())
    return result.report


# ------------------------------------------------------------------------------------- incomplete models


def incomplete_scan_experiment(model_path: str | os.PathLike[str], target: str | Sequence[str], *,
                               network: object = "efficientnet_lite0", up: str = "z", scan: ScanSettings | None = None,
                               cut_fraction: float = 0.5, views: object = None, renderer: object = None,
                               include_original: bool = True, use_calibration: bool = True,
                               **options: object) -> dict[str, object]:
    """The paper's incomplete model (the banana scanned from above only): classify complete and top-only reconstructions.

    Scans are simulated twice: complete (only the table contact cut away) and *top-only*, with every
    point below ``cut_fraction`` of the object's height removed. Both are reconstructed with the
    known table step, and each mesh (and the original, with ``include_original``) is classified
    on the view sphere with ``max_polar`` 180 and with ``max_polar`` 90.

    Parameters
    ----------
    model_path : path
    target : str or list of str
        Expected class(es), e.g. ``"coffee mug, cup"``.
    network : str or Network
    up : str
    scan : ScanSettings, optional
    cut_fraction : float
        Share of the object's height (from the table) that the top-only scans miss.
    views : ViewSphere, optional
        The sphere with ``max_polar`` 180 (default ``ViewSphere(azimuth_step=12)``: 30 x 7 views); the
        polar-90 sphere is the same with ``max_polar=90``.
    include_original : bool
        Also classify the original mesh.
    use_calibration : bool
        Give the reconstruction the simulated scanner's table axis (its calibration) instead of
        estimating it from the scans.
    options
        Passed to :func:`reconstruct_scans`.

    Returns
    -------
    dict
        ``models`` -> name -> ``{"max_polar_180": summary, "max_polar_90": summary}`` where a summary holds
        ``label`` (majority), ``soft``, ``top1_share``, ``mean_score`` and ``top1_share_by_polar``; plus
        ``reconstruction`` (vertices, faces, seconds) per reconstructed model and the settings.
    """
    from dataclasses import replace

    from ..model.model3d import load_model
    from ..networks import Network, get_network
    from ..pipeline import classify_model
    from ..render import Renderer
    from ..views import ViewSphere
    from .surface import mesh_to_model

    if not 0 < cut_fraction < 1:
        raise SettingsError(f"cut fraction must be in (0, 1), got {cut_fraction}")
    scan = scan or ScanSettings(up=up)
    sphere = views or ViewSphere(azimuth_step=12)
    top_sphere = replace(sphere, max_polar=min(90.0, sphere.max_polar))
    net = network if isinstance(network, Network) else get_network(str(network))
    own = renderer is None
    gl = renderer or Renderer()
    try:
        model = load_model(model_path, up=scan.up)
        height = float(np.ptp(model.all_vertices()[:, 2])) * scan.unit / model.scale
        variants = {"complete": scan, "top_only": replace(scan, table_cut=cut_fraction * height)}
        models: dict[str, object] = {}
        recon: dict[str, dict[str, object]] = {}
        if include_original:
            models["original"] = model
        for name, settings in variants.items():
            t = time.perf_counter()
            scan_set = simulate_scans(model, settings, renderer=gl)
            calibration = {"table_axis": scan_set.table_axis, "table_point": scan_set.table_point} if use_calibration else {}
            result = reconstruct_scans(list(scan_set), settings.step, **{**calibration, **options})
            models[name] = mesh_to_model(result.mesh, f"{Path(model_path).stem} ({name})")
            recon[name] = {"vertices": result.report.mesh["vertices"], "faces": result.report.mesh["faces"],
                           "table_cut_m": settings.table_cut, "seconds": time.perf_counter() - t,
                           "points": result.report.stages.radius}
        out: dict[str, dict[str, object]] = {}
        for name, m in models.items():
            out[name] = {}
            for key, s in (("max_polar_180", sphere), ("max_polar_90", top_sphere)):
                r = classify_model(m, net, s, target=target, renderer=gl)
                out[name][key] = {"label": r.label, "soft": r.soft.label, "n_views": r.n_views,
                                  "top1_share": r.target.top1_share, "mean_score": r.target.mean_score,
                                  "top1_share_by_polar": r.target.top1_share_by_polar}
    finally:
        if own:
            gl.release()
    return {"model": str(model_path), "target": target if isinstance(target, str) else list(target),
            "cut_fraction": cut_fraction, "scan": scan.to_dict(), "views": sphere.to_dict(), "network": net.name,
            "reconstruction": recon, "models": out}


def format_incomplete(result: dict[str, object]) -> str:
    """A printable table of :func:`incomplete_scan_experiment`'s result."""
    lines = [f"{result['model']}: target {result['target']!r}, top-only scans miss the lower {result['cut_fraction']:.0%}"]
    for name, spheres in result["models"].items():
        for key, s in spheres.items():
            rings = "  ".join(f"{p}:{v:.0%}" for p, v in s["top1_share_by_polar"].items())
            lines.append(f"  {name:9s} {key}: {s['label']!r} (soft {s['soft']!r}), top-1 {s['top1_share']:.0%} of {s['n_views']} "
                         f"views | by polar {rings}")
    return "\n".join(lines)
