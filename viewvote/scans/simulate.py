"""Simulate a fixed depth camera scanning an object on a rotary table (numpy + the viewvote renderer).

The paper scanned each object 15 times on a turntable. :func:`simulate_scans` reproduces that set-up
from a real textured mesh, so that the reconstruction can be tested against the true geometry:

* **Frames.** The *object frame* is the loaded model's frame (:func:`viewvote.model.model3d.load_model`:
  up axis turned onto +Z, origin at the bounding-box centre) in **metres** (file units times
  ``ScanSettings.unit``; GSO and TurboSquid files are metres). The table turns about a vertical
  axis (+Z) that passes ``table_offset`` away from the object's centre; its plane touches the
  object's lowest point. The *camera frame* is OpenCV's, as a real depth camera (and Open3D)
  delivers it: x right, y down, z forward along the optical axis, metres.
* **Camera.** Fixed in the room, ``distance`` from the table axis (default: the object's bounding
  sphere spans ``fill`` of the frame), ``elevation`` degrees above the table plane, looking at the
  table axis at the height of the object's centre. Scan ``i`` is taken with the table at
  ``start_angle + i * 360 / n_scans`` degrees (counter-clockwise seen from above), plus an optional
  Gaussian jitter that the nominal angles do not know.
* **Depth.** The renderer's linear depth (eye-space distance along the optical axis, no MSAA) of
  the object standing on a grey table disk, and its colour (headlight shading). Self-occlusion is
  the depth test's. Gaussian noise (``noise`` metres, along the optical axis) and a fraction of
  outliers (depths drawn uniformly over the object's depth range: flying pixels) are added with a
  seeded generator.
* **Back-projection.** Pinhole intrinsics of the render's projection: ``fx = fy = P[1, 1] * H / 2``
  (``P[1, 1] = 1 / tan(fov / 2)``), ``cx = W / 2``, ``cy = H / 2``; pixel ``(u, v)`` (column,
  row from the top) has its centre at ``(u + 0.5, v + 0.5)``, so
  ``x = (u + 0.5 - cx) z / fx``, ``y = (v + 0.5 - cy) z / fy``.
* **Table removal.** Points less than ``table_cut`` metres above the table plane are cut away (as
  a calibrated rotary-table scanner does), which removes the table and the object's unseen
  bottom. A large ``table_cut`` (e.g. half the object's height) gives the paper's incomplete,
  top-only scans.

Each :class:`~viewvote.scans.scan.Scan` carries its true pose (camera -> object frame, 4x4).
:func:`~viewvote.scans.scan_io.write_scans` writes one PLY per scan and ``poses.json`` (true
poses, intrinsics, settings, the table calibration).
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import ModelLoadError, SettingsError
from ..model.model3d import MeshPart, Model3D, load_model, normalise
from ..model.pointcloud import PointCloud
from ..render import Renderer, RenderSettings
from ..render.camera import distance_for_fill, perspective
from ..render.renderer import borrowed_renderer
from ..settings import DEFAULT_UP, UP_AXES, check_options, setting
from ..views import View
from .filter import statistical_inliers
from .scan import Intrinsics, Scan, back_project, transform_points

GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Flips an OpenGL camera frame (y up, looking down -z) into OpenCV's (y down, looking down +z)."""


@dataclass(frozen=True)
class ScanSettings:
    """The simulated scanner.

    Parameters
    ----------
    n_scans : int
        Scans per turn of the table (the paper: 15, i.e. 24 deg steps).
    size : int
        Depth image side, pixels (square).
    fov : float
        Vertical (= horizontal) field of view, degrees.
    elevation : float
        Camera elevation above the table plane, degrees, in (-90, 90).
    distance : float or None
        Camera distance from the look-at point (on the table axis), metres; None: the object's
        bounding sphere spans ``fill`` of the frame.
    fill : float
        See ``distance``.
    noise : float
        Standard deviation of the Gaussian depth noise, metres.
    outliers : float
        Fraction of the valid pixels whose depth is replaced by a uniform random depth over the
        object's depth range, in [0, 1).
    angle_jitter : float
        Standard deviation of the true table angles about the nominal steps, degrees.
    start_angle : float
        Table angle of the first scan, degrees.
    table_offset : tuple of 2 float
        Horizontal position of the object's centre relative to the table axis, metres.
    table_cut : float
        Points less than this height above the table plane are removed, metres.
    table : bool
        Render the table disk (it is seen, then removed by the height cut).
    ambient : float
        Ambient share of the colour camera's lighting, in [0, 1]: 1 (default) records the albedo
        (even, diffuse lighting as in a scanning booth: a surface point has the same colour in every
        scan); lower values add the renderer's headlight shading, which changes with the view.
    unit : float
        Metres per file unit of the mesh.
    up : str
        The mesh file's up axis (see :func:`viewvote.model.model3d.load_model`).
    seed : int
        Seed of the noise, outliers and jitter.
    """

    n_scans: int = setting(15, "scans per turn of the table", ge=1, le=3600)
    size: int = setting(256, "depth image side, pixels", metavar="PX", ge=16, le=4096)
    fov: float = setting(30.0, "scanner field of view, degrees", metavar="DEG", ge=1, lt=170)
    elevation: float = setting(30.0, "camera above the table plane, degrees", metavar="DEG", gt=-90, lt=90)
    distance: float | None = setting(None, "camera distance from the table axis, metres (default: from fill)", cli=False, gt=0)
    fill: float = setting(0.85, "share of the frame the object's bounding sphere spans", cli=False, gt=0, le=1)
    noise: float = setting(0.0005, "depth noise sigma, metres", metavar="M", ge=0)
    outliers: float = setting(0.0, "share of outlier points", ge=0, lt=1)
    angle_jitter: float = setting(0.0, "table angle error, degrees (the nominal angles do not know it)", metavar="DEG", ge=0)
    start_angle: float = setting(0.0, "table angle of the first scan, degrees", cli=False)
    table_offset: tuple[float, float] = setting((0.0, 0.0), "object offset from the table axis, metres", metavar="X,Y")
    table_cut: float = setting(0.003, "points this close to the table are cut, metres", metavar="M", ge=0)
    table: bool = setting(True, "render the table disk (then cut away)", cli=False)
    ambient: float = setting(1.0, "ambient share of the colour camera's lighting (1: albedo)", cli=False, ge=0, le=1)
    unit: float = setting(1.0, "metres per file unit (1: the file is in metres)", gt=0)
    up: str = setting(DEFAULT_UP, "the mesh file's up axis", choices=UP_AXES)
    seed: int = setting(0, "seed of the noise, outliers and jitter")

    def __post_init__(self) -> None:
        check_options(self)

    @property
    def step(self) -> float:
        """Nominal table step, degrees."""
        return 360.0 / self.n_scans

    def nominal_angles(self) -> NDArray[np.float64]:
        """Nominal table angles (n_scans,), degrees."""
        return np.asarray(self.start_angle + self.step * np.arange(self.n_scans), np.float64)

    def to_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["table_offset"] = list(self.table_offset)
        return d


@dataclass
class ScanSet:
    """Simulated scans with what the scanner knows about itself.

    Attributes
    ----------
    scans : list of Scan
    intrinsics : Intrinsics
    settings : ScanSettings
    table_axis : (3,) float64
        The table's up axis in the camera frame (unit), the scanner's calibration.
    table_point : (3,) float64
        A point of the table axis in the camera frame, metres (where the axis meets the height of
        the object's centre).
    camera_pose : (4, 4) float64
        Camera -> table ("room") frame: origin on the table axis at the object centre's height, +Z up.
    model : Model3D
        The model that was scanned (normalised units; ``model.scale`` normalised units per file unit).
    """

    scans: list[Scan]
    intrinsics: Intrinsics
    settings: ScanSettings
    table_axis: NDArray[np.float64]
    table_point: NDArray[np.float64]
    camera_pose: NDArray[np.float64]
    model: Model3D | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.scans)

    def __iter__(self) -> Iterator[Scan]:
        return iter(self.scans)

    def __getitem__(self, index: int) -> Scan:
        return self.scans[index]

    def ground_truth(self) -> object:
        """The scanned mesh in the object frame, metres, as a ``trimesh.Trimesh``."""
        if self.model is None:
            raise SettingsError("scan set has no model")
        return ground_truth_mesh(self.model, self.settings.unit)

    def true_cloud(self, n_scans: int | None = None, name: str = "scans", *, clean: bool = True) -> Model3D:
        """The points of the first ``n_scans`` scans (default all) fused with their true poses: a point-cloud model.

        What a scanner that knew its poses would record: a complete cloud of the seen surface from
        every scan, a one-sided partial scan from one. In the object frame (+Z up), normalised,
        with the scans' colours; its hash is that of the points and colours. With ``clean``, each
        scan's outliers are removed first as the reconstruction's first stage removes them
        (:func:`~viewvote.scans.filter.statistical_inliers`, its default k = 20, 2.5 sigma): a
        few far points would otherwise set the cloud's bounding sphere, and the object would be
        rendered small in a cloud of dots.

        Raises
        ------
        SettingsError
            The scans have no true poses or no points.
        """
        chosen = [s for s in self.scans[:n_scans] if s.pose is not None and len(s.points)]
        if not chosen:
            raise SettingsError("no scan with points and a true pose to fuse")
        keep = [statistical_inliers(s.points, 20, 2.5) if clean else np.ones(len(s.points), bool) for s in chosen]
        poses = [s.pose for s in chosen if s.pose is not None]
        fused = np.vstack([transform_points(s.points[k], pose) for s, k, pose in zip(chosen, keep, poses, strict=True)])
        points = fused.astype(np.float32)
        colors = np.vstack([s.colors[k, :3] for s, k in zip(chosen, keep, strict=True)]).astype(np.uint8)
        rgba = np.hstack([colors, np.full((len(colors), 1), 255, np.uint8)])
        digest = hashlib.sha256(points.tobytes() + colors.tobytes()).hexdigest()
        return normalise(Model3D([], [PointCloud(points, rgba)], (name,), digest, "z"))

    def calibration(self) -> dict[str, list[float]]:
        """The table axis in the camera frame (what a rotary-table scanner's calibration gives)."""
        return {"table_axis": [float(x) for x in self.table_axis], "table_point": [float(x) for x in self.table_point]}


def ground_truth_mesh(model: Model3D, unit: float = 1.0) -> object:
    """All mesh parts of ``model`` merged into one ``trimesh.Trimesh`` in the object frame, metres.

    Parameters
    ----------
    model : Model3D
        Normalised model; ``vertices / model.scale * unit`` gives metres.
    unit : float
        Metres per file unit.
    """
    import trimesh

    meshes = [
        trimesh.Trimesh(p.vertices.astype(np.float64) * (unit / model.scale), p.faces.astype(np.int64), process=False)
        for p in model.parts
    ]
    if not meshes:
        raise ModelLoadError(f"{', '.join(model.source) or 'model'}: has no mesh parts")
    return trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]


def rotation_z(angle_deg: float) -> NDArray[np.float64]:
    """Homogeneous rotation (4, 4) about +Z by ``angle_deg`` (counter-clockwise seen from above)."""
    a = math.radians(angle_deg)
    m = np.eye(4)
    m[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return m


def translation(t: Sequence[float]) -> NDArray[np.float64]:
    """Homogeneous translation (4, 4)."""
    m = np.eye(4)
    m[:3, 3] = t
    return m


def camera_in_room(distance: float, elevation_deg: float) -> NDArray[np.float64]:
    """Camera -> room transform (4, 4), OpenCV camera axes.

    The room frame has its origin on the table axis at the object centre's height and +Z up; the
    camera sits at azimuth 0 (on +X), ``elevation_deg`` above the horizontal, and looks at the origin.
    """
    e = math.radians(elevation_deg)
    eye = distance * np.array([math.cos(e), 0.0, math.sin(e)])
    forward = -eye / np.linalg.norm(eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, forward, eye
    return m


def object_to_room(table_angle_deg: float, table_offset: Sequence[float] | NDArray[np.float64]) -> NDArray[np.float64]:
    """Object -> room transform (4, 4) with the table at ``table_angle_deg``."""
    return rotation_z(table_angle_deg) @ translation([table_offset[0], table_offset[1], 0.0])


def view_for_pose(pose_gl_normalised: NDArray[np.float64]) -> View:
    """A renderer :class:`~viewvote.views.View` for an OpenGL camera pose (4, 4) in normalised units.

    The view looks along the camera's -Z; its centre is the point of the optical axis nearest to
    the origin, so that the renderer's near/far planes (centre distance +- 1.05) enclose the unit
    sphere.
    """
    eye = pose_gl_normalised[:3, 3]
    backward = pose_gl_normalised[:3, 2]
    up = pose_gl_normalised[:3, 1]
    depth = float(eye @ backward)  # distance along the optical axis from the camera to the origin's foot point
    if depth <= 1.05:
        raise SettingsError(f"the camera is inside the object's bounding sphere (depth {depth:.3f} normalised units)")
    return View(0, 0.0, 0.0, backward.copy(), up.copy(), eye - depth * backward, depth)


def _normalised_gl_pose(pose_cv: NDArray[np.float64], metres: float) -> NDArray[np.float64]:
    """OpenCV camera -> object pose in metres (4, 4) as an OpenGL camera pose in normalised units."""
    pose = pose_cv @ GL_TO_CV
    pose[:3, 3] /= metres
    return pose


def _table_part(model: Model3D, offset_normalised: NDArray[np.float64]) -> MeshPart:
    """A grey disk just under the model, centred on the table axis (normalised units)."""
    vertices = model.all_vertices().astype(np.float64)
    z = float(vertices[:, 2].min()) - 1e-4
    horizontal = float(np.linalg.norm(vertices[:, :2] - offset_normalised[:2], axis=1).max())
    radius = 1.3 * horizontal
    n = 96
    angles = np.linspace(0, 2 * math.pi, n, endpoint=False)
    x, y = offset_normalised[0] + radius * np.cos(angles), offset_normalised[1] + radius * np.sin(angles)
    ring = np.stack([x, y, np.full(n, z)], 1)
    verts = np.vstack([[offset_normalised[0], offset_normalised[1], z], ring]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)], np.uint32)
    normals = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (n + 1, 1))
    return MeshPart(verts, normals, faces, base_color=np.array([0.35, 0.35, 0.38, 1.0], np.float32), name="turntable")


def simulate_scans(
    model: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | Model3D,
    settings: ScanSettings | None = None,
    *,
    renderer: Renderer | None = None,
) -> ScanSet:
    """Synthesise turntable scans of a mesh.

    Parameters
    ----------
    model : path(s) or Model3D
        The object (loaded with ``settings.up``); a Model3D must hold mesh parts.
    settings : ScanSettings, optional
    renderer : Renderer, optional
        Reuse an OpenGL context.

    Returns
    -------
    ScanSet
        ``n_scans`` scans in table order, each with points (N, 3) in its camera frame (metres),
        colours, nominal and true table angles and the true pose (camera -> object frame).
    """
    settings = settings or ScanSettings()
    mesh = model if isinstance(model, Model3D) else load_model(model, up=settings.up)
    if not mesh.parts:
        raise ModelLoadError(f"{', '.join(mesh.source) or 'model'}: a scan needs a mesh, not a point cloud")
    metres = settings.unit / mesh.scale  # metres per normalised unit
    offset = np.array([settings.table_offset[0], settings.table_offset[1], 0.0])
    radius_m = metres + float(np.linalg.norm(offset))  # bounding sphere about the look-at point
    distance = settings.distance or distance_for_fill(radius_m, settings.fill, settings.fov)
    cam_room = camera_in_room(distance, settings.elevation)

    vertices = mesh.all_vertices().astype(np.float64) * metres
    table_z = float(vertices[:, 2].min())  # object frame, metres
    scene = Model3D(
        list(mesh.parts) + ([_table_part(mesh, -offset / metres)] if settings.table else []),
        [],
        mesh.source,
        mesh.sha256,
        mesh.up,
        mesh.scale,
        mesh.offset,
    )
    render = RenderSettings(
        size=settings.size, fov=settings.fov, msaa=0, projection="perspective", fill=settings.fill, ambient=settings.ambient
    )
    intrinsics = Intrinsics.from_projection(perspective(settings.fov, 1.0, 1.0, 2.0), settings.size, settings.size)

    nominal = settings.nominal_angles()
    jitter_rng = np.random.default_rng([settings.seed, 1_000_003])
    true_angles = nominal + (jitter_rng.normal(0.0, settings.angle_jitter, len(nominal)) if settings.angle_jitter > 0 else 0.0)
    poses = [np.linalg.inv(object_to_room(a, offset)) @ cam_room for a in true_angles]
    views = [view_for_pose(_normalised_gl_pose(pose, metres)) for pose in poses]

    scans: list[Scan] = []
    with borrowed_renderer(renderer) as gl:
        for batch in gl.iter_batches(scene, views, render, batch_size=8, depth=True):
            assert batch.depths is not None  # depth=True
            for image, depth_n in zip(batch.images, batch.depths, strict=True):
                i = len(scans)
                rng = np.random.default_rng([settings.seed, i])
                scans.append(
                    _scan_from_render(
                        image,
                        depth_n * metres,
                        intrinsics,
                        poses[i],
                        table_z,
                        settings,
                        rng,
                        f"scan_{i:03d}",
                        float(nominal[i]),
                        float(true_angles[i]),
                    )
                )
    room_cam = np.linalg.inv(cam_room)
    return ScanSet(
        scans,
        intrinsics,
        settings,
        np.asarray(room_cam[:3, :3] @ [0.0, 0.0, 1.0], np.float64),
        np.asarray(room_cam[:3, 3], np.float64).copy(),
        cam_room,
        mesh,
    )


def noisy_depth(
    depth: NDArray[np.floating], noise: float, outliers: float, rng: np.random.Generator, margin: float = 0.0
) -> NDArray[np.float64]:
    """A depth camera's errors on a rendered depth image: Gaussian noise and flying pixels.

    Parameters
    ----------
    depth : (H, W) float array
        Depth along the optical axis, metres; not finite where nothing was hit.
    noise : float
        Standard deviation of the noise added to every valid pixel, metres.
    outliers : float
        Share of valid pixels replaced by a depth drawn uniformly over the image's depth range.
    rng : numpy.random.Generator
    margin : float
        The range of the outliers grows by this share of the depth range on each side.

    Returns
    -------
    (H, W) float64 array
        A new array; the invalid pixels stay as they were.
    """
    noisy: NDArray[np.float64] = np.array(depth, dtype=np.float64)
    valid = np.isfinite(noisy)
    if noise > 0:
        noisy[valid] += rng.normal(0.0, noise, int(valid.sum()))
    if outliers > 0 and valid.any():
        rows, cols = np.nonzero(valid)
        pick = rng.random(len(rows)) < outliers
        lo, hi = float(noisy[valid].min()), float(noisy[valid].max())
        spread = margin * (hi - lo)
        noisy[rows[pick], cols[pick]] = rng.uniform(lo - spread, hi + spread, int(pick.sum()))
    return noisy


def _scan_from_render(
    image: NDArray[np.uint8],
    depth: NDArray[np.float32],
    intrinsics: Intrinsics,
    pose: NDArray[np.float64],
    table_z: float,
    settings: ScanSettings,
    rng: np.random.Generator,
    name: str,
    nominal: float,
    true_angle: float,
) -> Scan:
    """Noise, outliers, back-projection and the table cut of one rendered depth image (metres)."""
    points, pixels = back_project(noisy_depth(depth, settings.noise, settings.outliers, rng, margin=0.1), intrinsics)
    height = transform_points(points, pose)[:, 2] - table_z
    keep = height >= settings.table_cut
    colors = image[pixels[keep, 1], pixels[keep, 0]]
    return Scan(points[keep], np.ascontiguousarray(colors), name, pose, nominal, true_angle, pixels[keep])
