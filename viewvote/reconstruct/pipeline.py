"""Turntable scans -> one coloured triangle mesh, with a report.

:func:`reconstruct_scans` runs the paper's section 2 on a list of scans (files or :class:`Scan`)
with the options of a :class:`~viewvote.reconstruct.settings.ReconstructSettings`, one step
function per stage, each taking the previous stage's result:

1. **check** every scan (:func:`load_scans`, :func:`prepare_scan`): empty, too few points, planar
   or collinear -> :class:`ScanError`; scans above ``max_points_per_scan`` are voxel-downsampled
   with a note; non-finite points are dropped;
2. **filter** each scan alone (:func:`filter_scans`): statistical outlier removal (k = 20
   neighbours, 2.5 std);
3. **register** (:func:`~viewvote.scans.register.register_scans`): coarse alignment from the
   table angles (axis given or estimated) or global registration and a turn search (unknown
   angles), point-to-plane or coloured ICP, pose graph;
4. **cross-scan consistency** (:func:`fuse_scans`): keep points confirmed by at least
   ``min_support`` other scans within ``consistency_radius``;
5. **fuse** (:func:`fuse_scans`) in voxels of ``fuse_voxel`` (points and colours averaged), radius
   outlier removal, normals oriented towards the scans' cameras (:class:`FusedCloud`);
6. **frame** (:func:`output_frame`): the upright frame (+Z = the table axis, origin on the axis at
   the lowest point, +X towards the first camera) so that ``viewvote classify`` sees the result the
   right way up; with ``close_bottom`` the object's footprint on the table plane is added to the
   points (:func:`~viewvote.reconstruct.bottom.bottom_cap`), so that the surface is closed there;
7. **mesh** (:func:`mesh_surface`): Poisson (density- and distance-trimmed) or ball pivoting;
   vertex colours from the points; the mesh and the fused cloud are turned into the output frame
   (:func:`to_output_frame`), and the directions the scans saw the object from are recorded
   (:class:`~viewvote.reconstruct.seen.SeenDirections`, written beside the mesh as ``<stem>.seen.json``).

The defaults that depend on the scans (voxel sizes, support, radii) are resolved once, in
:class:`Scales`. The file-level entry points (scan folders in, mesh and report files out) are in
:mod:`viewvote.reconstruct.files`.

Nothing is written unless every step succeeded: a failed registration raises
:class:`RegistrationError` (naming the scan and its fitness) before any file exists.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError
from ..model.pointcloud import PointCloud, PointCloudNoteWarning, point_spacing, voxel_downsample
from ..scans.errors import ReconstructionError, ScanError
from ..scans.filter import consistent_masks, radius_inliers, statistical_inliers, voxel_fuse
from ..scans.o3d import open3d
from ..scans.register import Registration, auto_voxel, register_scans
from ..scans.scan import Scan, transform_points
from ..scans.scan_io import read_scans
from ..scans.turntable import table_frame
from ..settings import ProgressCallback
from .bottom import BottomCap, ScanVisibility, bottom_cap
from .report import ReconstructionReport, StageCounts
from .seen import SeenDirections, seen_path, write_seen
from .settings import MESH_FORMATS, MIN_POINTS, ReconstructSettings, as_reconstruct_settings
from .surface import ball_pivot_mesh, estimate_normals, poisson_mesh, to_trimesh, transfer_colors, write_mesh

FLATNESS = 0.01  # a scan whose thickness (3rd principal std) is below 1 % of its extent is planar

ScanInput = Sequence[Scan | str | os.PathLike[str]] | str | os.PathLike[str]
"""Scans as :class:`Scan` objects, or point-cloud files, or one folder written by ``write_scans``."""


class ReconstructionNoteWarning(PointCloudNoteWarning):
    """The reconstruction changed its input (downsampled a huge scan, dropped non-finite points)."""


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
    seen : SeenDirections or None
        The directions the scans saw the object from, output frame.
    """

    mesh: Any
    cloud: PointCloud
    poses: list[NDArray[np.float64]]
    frame: NDArray[np.float64]
    registration: Registration
    report: ReconstructionReport
    seen: SeenDirections | None = None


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
        raise ScanError(
            f"scan {scan.name!r} is degenerate: its points are planar (thickness ratio {s[2] / s[0]:.2g}); "
            "a flat patch cannot be registered"
        )


def prepare_scan(scan: Scan, max_points: int, notes: list[str]) -> Scan:
    """Drop non-finite points, :func:`check_scan`, and voxel-downsample above ``max_points`` (each change a note)."""
    finite = np.isfinite(scan.points).all(axis=1)
    if not finite.all():
        notes.append(f"{scan.name}: dropped {int((~finite).sum())} points with non-finite coordinates")
        scan = Scan(scan.points[finite], scan.colors[finite], scan.name, scan.pose, scan.table_angle, scan.true_table_angle)
    check_scan(scan)
    if len(scan) > max_points:
        rgba = np.hstack([scan.colors[:, :3], np.full((len(scan), 1), 255, np.uint8)])
        small, side = voxel_downsample(PointCloud(scan.points.astype(np.float32), rgba), max_points)
        notes.append(
            f"{scan.name}: {len(scan)} points voxel-downsampled to {len(small)} (voxel {side * 1000:.3g} mm; "
            f"limit max_points_per_scan={max_points})"
        )
        scan = Scan(
            small.points.astype(np.float64),
            small.colors[:, :3].copy(),
            scan.name,
            scan.pose,
            scan.table_angle,
            scan.true_table_angle,
        )
    return scan


def load_scans(scans: ScanInput) -> list[Scan]:
    """The scans as given, or read from files (or a folder); duplicate names get their index as a prefix."""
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
        scan_list = [
            Scan(s.points, s.colors, f"{i}:{s.name}", s.pose, s.table_angle, s.true_table_angle) for i, s in enumerate(scan_list)
        ]
    return scan_list


@dataclass(frozen=True)
class Scales:
    """The lengths (metres) and the support that the settings leave to the scans.

    Attributes
    ----------
    voxel : float
        Registration voxel (``voxel_size``, or :func:`~viewvote.scans.register.auto_voxel`).
    fuse : float
        Voxel of the fused cloud.
    support : int
        Other scans that must confirm a point.
    radius : float
        Consistency radius.
    trim : float
        Poisson trim distance.
    bottom_band : float
        Height above the table plane of the points that make the footprint.
    """

    voxel: float
    fuse: float
    support: int
    radius: float
    trim: float
    bottom_band: float

    @classmethod
    def of(cls, settings: ReconstructSettings, scans: Sequence[Scan]) -> Scales:
        """Resolve the settings' defaults (None) for these scans."""
        n = len(scans)
        if settings.voxel_size is not None:
            voxel = float(settings.voxel_size)
        else:
            voxel = auto_voxel(scans)
            if not voxel > 0:
                raise SettingsError(f"the scans give no positive voxel size (got {voxel}); give voxel_size")
        fuse = voxel if settings.fuse_voxel is None else float(settings.fuse_voxel)
        support = (2 if n >= 4 else min(1, n - 1)) if settings.min_support is None else int(settings.min_support)
        radius = voxel if settings.consistency_radius is None else float(settings.consistency_radius)
        trim = 2.0 * voxel if settings.trim_distance is None else float(settings.trim_distance)
        band = 3.0 * fuse if settings.bottom_band is None else float(settings.bottom_band)
        return cls(voxel, fuse, support, radius, trim, band)


def filter_scans(scans: Sequence[Scan], settings: ReconstructSettings) -> tuple[list[Scan], list[NDArray[np.bool_]]]:
    """Statistical outlier removal on each scan alone: the filtered scans (RGB colours) and the kept masks."""
    masks = [statistical_inliers(s.points, settings.statistical_k, settings.statistical_std) for s in scans]
    return [Scan(s.points[m], s.colors[m, :3], s.name) for s, m in zip(scans, masks, strict=True)], masks


@dataclass
class FusedCloud:
    """The registered scans fused into one cloud (scan-0 camera frame, metres).

    Attributes
    ----------
    points : (N, 3) float64
    colors : (N, 3) uint8
    labels : (N,) int
        The scan that saw each point.
    normals : (N, 3) float64
        Unit, oriented.
    keep : list of (N_i,) bool
        Per filtered scan, the points that other scans confirmed.
    consistent, fused : int
        Points after the consistency check and after the voxel fusion (``len(points)`` is after the radius filter).
    """

    points: NDArray[np.float64]
    colors: NDArray[np.uint8]
    labels: NDArray[np.integer]
    normals: NDArray[np.float64]
    keep: list[NDArray[np.bool_]]
    consistent: int
    fused: int


def fuse_scans(scans: Sequence[Scan], poses: Sequence[NDArray[np.float64]], scales: Scales, orient: str) -> FusedCloud:
    """Cross-scan consistency, voxel fusion, radius outlier removal and oriented normals of registered scans.

    Parameters
    ----------
    scans : sequence of Scan
        Filtered scans, camera frames.
    poses : sequence of (4, 4)
        Scan i camera frame -> scan 0 camera frame.
    scales : Scales
    orient : {'cameras', 'tangent-plane'}
    """
    moved = [transform_points(s.points, pose) for s, pose in zip(scans, poses, strict=True)]
    if scales.support > 0 and len(scans) > 1:
        keep = consistent_masks(moved, scales.radius, scales.support)
    else:
        keep = [np.ones(len(p), bool) for p in moved]
    consistent = [p[k] for p, k in zip(moved, keep, strict=True)]
    count = sum(len(p) for p in consistent)
    if count < MIN_POINTS:
        raise ReconstructionError(
            f"only {count} points are confirmed by {scales.support} other scans "
            f"(radius {scales.radius * 1000:.3g} mm); the scans do not agree"
        )
    labels = np.concatenate([np.full(len(p), i) for i, p in enumerate(consistent)])
    colors = np.vstack([s.colors[k] for s, k in zip(scans, keep, strict=True)])
    points, point_colors, point_labels = voxel_fuse(np.vstack(consistent), colors, scales.fuse, labels)
    assert point_labels is not None  # labels were given
    fused = len(points)
    inliers = radius_inliers(points, 2.5 * scales.fuse, 4)
    points, point_colors, point_labels = points[inliers], point_colors[inliers], point_labels[inliers]
    cameras = np.array([pose[:3, 3] for pose in poses])
    normals = estimate_normals(points, 3.0 * scales.fuse, cameras=cameras, labels=point_labels, orient=orient)
    return FusedCloud(points, point_colors, point_labels, normals, keep, count, fused)


def mesh_surface(
    cloud: FusedCloud, settings: ReconstructSettings, scales: Scales, keep: ScanVisibility | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.uint8]]:
    """The surface of the fused cloud: vertices (V, 3) metres, faces (F, 3), vertex colours (V, 3) uint8 (``keep``: Poisson's)."""
    if settings.method == "poisson":
        vertices, faces = poisson_mesh(
            cloud.points,
            cloud.normals,
            depth=settings.poisson_depth,
            density_quantile=settings.density_quantile,
            trim_distance=scales.trim,
            keep=keep,
        )
    else:
        vertices, faces = ball_pivot_mesh(cloud.points, cloud.normals, point_spacing(cloud.points))
    if len(faces) == 0:
        raise ReconstructionError(f"the {settings.method} surface of {len(cloud.points)} fused points has no triangles")
    return vertices, faces, transfer_colors(vertices, cloud.points, cloud.colors)


def output_frame(registration: Registration, cloud: FusedCloud) -> tuple[NDArray[np.float64], str]:
    """The upright frame (:func:`~viewvote.scans.turntable.table_frame`): scan-0 camera frame -> output frame, and how."""
    axis = point = None
    if registration.table_axis is not None:
        axis, point = registration.table_axis, registration.table_point
    return table_frame(
        registration.poses, cloud.points, axis, point, source=f"table axis of the {registration.mode} registration"
    )


def with_bottom(
    cloud: FusedCloud, frame: NDArray[np.float64], scans: Sequence[Scan], registration: Registration, scales: Scales
) -> tuple[FusedCloud, BottomCap | None, ScanVisibility]:
    """The cloud with its footprint on the table plane added, the cap, and what the scans saw (:mod:`.bottom`)."""
    cap = bottom_cap(cloud.points, cloud.colors, frame, scales.fuse, scales.bottom_band)
    keep = ScanVisibility([s.points for s in scans], registration.poses, frame, 2.0 * scales.fuse, cap)
    if cap is None:
        return cloud, None, keep
    points, colors = np.vstack([cloud.points, cap.points]), np.vstack([cloud.colors, cap.colors])
    labels, normals = np.concatenate([cloud.labels, cloud.labels[cap.nearest]]), np.vstack([cloud.normals, cap.normals])
    return replace(cloud, points=points, colors=colors, labels=labels, normals=normals), cap, keep


def to_output_frame(
    registration: Registration,
    cloud: FusedCloud,
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    vertex_colors: NDArray[np.uint8],
    upright: tuple[NDArray[np.float64], str] | None = None,
) -> tuple[NDArray[np.float64], str, Any, PointCloud]:
    """Turn the result upright (:func:`output_frame`, or ``upright`` when it was found already).

    Returns
    -------
    frame : (4, 4) float64
        Scan-0 camera frame -> output frame.
    up : str
        How the up axis was found.
    mesh : trimesh.Trimesh
        Output frame, RGBA vertex colours.
    cloud : PointCloud
        The fused cloud in the output frame (float32, RGBA, normals).
    """
    frame, up_how = output_frame(registration, cloud) if upright is None else upright
    mesh = to_trimesh(transform_points(vertices, frame), faces, vertex_colors)
    rgba = np.hstack([cloud.colors, np.full((len(cloud.points), 1), 255, np.uint8)])
    normals = (cloud.normals @ frame[:3, :3].T).astype(np.float32)
    out = PointCloud(transform_points(cloud.points, frame).astype(np.float32), rgba, normals)
    return frame, up_how, mesh, out


def _scan_rows(
    scans: Sequence[Scan],
    input_counts: Sequence[int],
    masks: Sequence[NDArray[np.bool_]],
    cloud: FusedCloud,
    registration: Registration,
) -> list[dict[str, object]]:
    odometry = {p.source: p for p in registration.pairs if p.kind == "odometry"}
    rows: list[dict[str, object]] = []
    for i, s in enumerate(scans):
        pair = odometry.get(i)
        rows.append(
            {
                "name": s.name,
                "points": int(input_counts[i]),
                "used": len(s),
                "statistical": int(masks[i].sum()),
                "consistent": int(cloud.keep[i].sum()),
                "fitness": None if pair is None else pair.fitness,
                "rmse_m": None if pair is None else pair.rmse,
            }
        )
    return rows


def _pair_rows(registration: Registration, names: Sequence[str]) -> list[dict[str, object]]:
    return [
        {
            "source": names[p.source],
            "target": names[p.target],
            "kind": p.kind,
            "method": p.method,
            "fitness": p.fitness,
            "rmse_m": p.rmse,
            "accepted": p.accepted,
        }
        for p in registration.pairs
    ]


def _settings_record(settings: ReconstructSettings, scales: Scales, angles: list[float] | None) -> dict[str, object]:
    s = settings
    return {
        "turntable_step_deg": s.turntable_step_deg,
        "table_angles_deg": angles,
        "voxel_m": scales.voxel,
        "fuse_voxel_m": scales.fuse,
        "turntable": s.turntable,
        "min_fitness": s.min_fitness,
        "min_support": scales.support,
        "consistency_radius_m": scales.radius,
        "statistical_k": s.statistical_k,
        "statistical_std": s.statistical_std,
        "method": s.method,
        "poisson_depth": s.poisson_depth,
        "density_quantile": s.density_quantile,
        "trim_distance_m": scales.trim,
        "orient": s.orient,
        "max_points_per_scan": s.max_points_per_scan,
        "loop_closures": s.loop_closures,
        "table_axis_given": s.table_axis is not None,
        "close_bottom": s.close_bottom,
        "bottom_band_m": scales.bottom_band,
    }


class _Clock:
    """Seconds per stage (``timings[name]``) and since the start."""

    def __init__(self) -> None:
        self.start = self.mark = time.perf_counter()
        self.timings: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name], self.mark = now - self.mark, now

    def restart(self) -> None:
        self.mark = time.perf_counter()


def _check_output(output: str | os.PathLike[str] | None) -> None:
    if output is not None and Path(output).suffix.lower() not in MESH_FORMATS:
        raise SettingsError(f"{output}: unsupported mesh format {Path(output).suffix or '(none)'}; use .ply or .obj")


def reconstruct_scans(
    scans: ScanInput,
    settings: ReconstructSettings | None = None,
    *,
    output: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
    registration: Registration | None = None,
) -> Reconstruction:
    """Reconstruct a coloured mesh from turntable scans (see the module docstring for the steps).

    Parameters
    ----------
    scans : sequence of Scan or paths, or a folder written by ``write_scans``
        In table order; points in each scan's camera frame, metres.
    settings : ReconstructSettings, optional
        The table's step (or angles) and axis when known, and every filter and mesh option.
    output : path, optional
        Write the mesh there (.ply or .obj), atomically, after everything succeeded.
    progress : callable, optional
        ``progress(stage, done, total)``.
    registration : Registration, optional
        The registration of these scans with these settings (an earlier result's): reused instead of
        registering again, e.g. to compare surface options on the same poses.

    Returns
    -------
    Reconstruction

    Raises
    ------
    ScanError, RegistrationError, ReconstructionError, SettingsError, ModelLoadError
    """
    settings = as_reconstruct_settings(settings)
    clock = _Clock()
    _check_output(output)
    open3d()  # fail before any work when Open3D is missing
    loaded = load_scans(scans)
    input_counts = [len(s) for s in loaded]
    notes: list[str] = []
    scan_list = [prepare_scan(s, settings.max_points_per_scan, notes) for s in loaded]
    for note in notes:
        warnings.warn(note, ReconstructionNoteWarning, stacklevel=2)
    angles = settings.table_angles(len(scan_list))
    scales = Scales.of(settings, scan_list)
    stages = StageCounts(input=sum(input_counts), downsampled=sum(len(s) for s in scan_list))
    clock.lap("load_s")

    filtered, masks = filter_scans(scan_list, settings)
    stages.statistical = sum(len(s) for s in filtered)
    clock.lap("statistical_s")
    if registration is None:
        registration = register_scans(filtered, settings.with_changes(voxel_size=scales.voxel), progress=progress)
    elif len(registration.poses) != len(filtered):
        raise SettingsError(f"the registration given has {len(registration.poses)} poses for {len(filtered)} scans")
    notes += registration.notes
    clock.lap("register_s")
    cloud = fuse_scans(filtered, registration.poses, scales, settings.orient)
    stages.consistent, stages.fused, stages.radius = cloud.consistent, cloud.fused, len(cloud.points)
    clock.lap("fuse_s")
    upright = output_frame(registration, cloud)
    closed = with_bottom(cloud, upright[0], filtered, registration, scales) if settings.close_bottom else (cloud, None, None)
    vertices, faces, vertex_colors = mesh_surface(closed[0], settings, scales, closed[2])
    clock.lap("surface_s")

    frame, up_how, mesh, out_cloud = to_output_frame(registration, cloud, vertices, faces, vertex_colors, upright)
    if settings.close_bottom:  # the object stands on the table: nothing lies below its plane
        mesh.vertices[:, 2] = np.maximum(mesh.vertices[:, 2], 0.0)
    cap = closed[1]
    out_poses = [frame @ p for p in registration.poses]
    seen = SeenDirections.from_cameras(np.array([p[:3, 3] for p in out_poses]), mesh.bounds.mean(axis=0), settings.turntable)
    report = ReconstructionReport(
        scans=_scan_rows(scan_list, input_counts, masks, cloud, registration),
        pairs=_pair_rows(registration, [s.name for s in scan_list]),
        stages=stages,
        mode=registration.mode,
        up=up_how,
        settings=_settings_record(settings, scales, angles),
        mesh={
            "method": settings.method,
            "vertices": len(mesh.vertices),
            "faces": len(mesh.faces),
            "area_m2": float(mesh.area),
            "extent_m": [float(e) for e in mesh.extents],
        },
        frame=frame.tolist(),
        poses=[p.tolist() for p in out_poses],
        notes=notes,
        bottom=None if cap is None else cap.summary(),
        seen=seen.to_dict(),
    )
    if output is not None:
        clock.restart()
        report.output = str(write_mesh(mesh, output))
        report.seen_output = str(write_seen(seen, seen_path(output)))
        clock.lap("write_s")
    report.timings = {**clock.timings, "total_s": time.perf_counter() - clock.start}
    return Reconstruction(mesh, out_cloud, out_poses, frame, registration, report, seen)


def reconstruct(
    scans: ScanInput,
    settings: ReconstructSettings | None = None,
    *,
    output: str | os.PathLike[str] | None = None,
    progress: ProgressCallback | None = None,
) -> tuple[Any, ReconstructionReport]:
    """:func:`reconstruct_scans`, returning only ``(mesh, report)``.

    The mesh is a ``trimesh.Trimesh`` (upright, metres, vertex colours;
    :func:`~viewvote.reconstruct.surface.mesh_to_model` makes it a Model3D).
    """
    result = reconstruct_scans(scans, settings, output=output, progress=progress)
    return result.mesh, result.report
