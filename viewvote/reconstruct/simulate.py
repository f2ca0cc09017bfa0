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

Each :class:`Scan` carries its true pose (camera -> object frame, 4x4). :func:`write_scans` writes
one PLY per scan and ``poses.json`` (true poses, intrinsics, settings, the table calibration).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..render.camera import distance_for_fill, perspective
from ..errors import ModelLoadError, SettingsError
from .._files import write_atomic, write_json_atomic
from ..model.model3d import MeshPart, Model3D, load_model
from ..model.pointcloud import PointCloud, read_point_cloud
from ..render import Renderer, RenderSettings
from ..views import View

SCAN_FORMAT = "viewvote-scans/1"
POSES_FILE = "poses.json"
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
"""Flips an OpenGL camera frame (y up, looking down -z) into OpenCV's (y down, looking down +z)."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth image.

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    fx, fy : float
        Focal lengths, pixels.
    cx, cy : float
        Principal point, pixels (pixel ``(u, v)`` covers ``[u, u + 1) x [v, v + 1)``).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_projection(cls, proj: NDArray[np.float64], width: int, height: int) -> Intrinsics:
        """Intrinsics of a symmetric OpenGL projection (4, 4) drawn into ``width x height`` pixels."""
        return cls(width, height, float(proj[0, 0] * width / 2), float(proj[1, 1] * height / 2), width / 2, height / 2)

    def matrix(self) -> NDArray[np.float64]:
        """The camera matrix K (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def back_project(depth: NDArray[np.floating], intrinsics: Intrinsics) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Turn a depth image into camera-frame points.

    Parameters
    ----------
    depth : (H, W) float
        Depth along the optical axis (z), metres; non-finite or <= 0 where nothing was seen.
    intrinsics : Intrinsics

    Returns
    -------
    points : (N, 3) float64
        OpenCV camera frame (x right, y down, z forward), metres, in row-major pixel order.
    pixels : (N, 2) int32
        ``(u, v)`` = (column, row from the top) of each point.
    """
    depth = np.asarray(depth, np.float64)
    valid = np.isfinite(depth) & (depth > 0)
    v, u = np.nonzero(valid)
    z = depth[v, u]
    x = (u + 0.5 - intrinsics.cx) * z / intrinsics.fx
    y = (v + 0.5 - intrinsics.cy) * z / intrinsics.fy
    return np.stack([x, y, z], axis=1), np.stack([u, v], axis=1).astype(np.int32)


@dataclass
class Scan:
    """One scan: coloured points in the scanner's camera frame.

    Attributes
    ----------
    points : (N, 3) float64
        Camera frame (OpenCV: x right, y down, z forward), metres.
    colors : (N, 3) uint8
        RGB.
    name : str
        Identifies the scan in messages (its file name when read from disk).
    pose : (4, 4) float64 or None
        True camera -> object-frame transform, when known (simulated scans).
    table_angle : float or None
        Nominal table angle, degrees (what the turntable reports; jitter not included).
    true_table_angle : float or None
        The angle the table really had, degrees (simulated scans).
    pixels : (N, 2) int32 or None
        ``(u, v)`` pixel of each point in the depth image.
    normals : (N, 3) float32 or None
        Unit normals, camera frame, if known.
    """

    points: NDArray[np.float64]
    colors: NDArray[np.uint8]
    name: str = "scan"
    pose: NDArray[np.float64] | None = None
    table_angle: float | None = None
    true_table_angle: float | None = None
    pixels: NDArray[np.int32] | None = None
    normals: NDArray[np.float32] | None = None

    def __len__(self) -> int:
        return len(self.points)

    def to_point_cloud(self) -> PointCloud:
        """A :class:`~viewvote.model.pointcloud.PointCloud` (float32 points, RGBA colours), camera frame."""
        rgba = np.hstack([self.colors[:, :3], np.full((len(self), 1), 255, np.uint8)])
        return PointCloud(self.points.astype(np.float32), rgba, self.normals)

    def in_object_frame(self) -> NDArray[np.float64]:
        """Points (N, 3) moved into the object frame with the true pose, metres."""
        if self.pose is None:
            raise SettingsError(f"{self.name}: has no true pose")
        return transform_points(self.points, self.pose)


def transform_points(points: NDArray[np.floating], transform: NDArray[np.float64]) -> NDArray[np.float64]:
    """Apply a rigid transform (4, 4) to points (N, 3)."""
    pts = np.asarray(points, np.float64)
    return pts @ transform[:3, :3].T + transform[:3, 3]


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

    n_scans: int = 15
    size: int = 256
    fov: float = 30.0
    elevation: float = 30.0
    distance: float | None = None
    fill: float = 0.85
    noise: float = 0.0005
    outliers: float = 0.0
    angle_jitter: float = 0.0
    start_angle: float = 0.0
    table_offset: tuple[float, float] = (0.0, 0.0)
    table_cut: float = 0.003
    table: bool = True
    ambient: float = 1.0
    unit: float = 1.0
    up: str = "z"
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.n_scans <= 3600:
            raise SettingsError(f"number of scans must be within 1..3600, got {self.n_scans}")
        if not 16 <= self.size <= 4096:
            raise SettingsError(f"scan image size must be within 16..4096 pixels, got {self.size}")
        if not 1 <= self.fov < 170:
            raise SettingsError(f"scanner field of view must be within 1..170 degrees, got {self.fov}")
        if not -90 < self.elevation < 90:
            raise SettingsError(f"camera elevation must be within (-90, 90) degrees, got {self.elevation}")
        if self.distance is not None and not self.distance > 0:
            raise SettingsError(f"camera distance must be positive, got {self.distance}")
        if not 0 < self.fill <= 1:
            raise SettingsError(f"fill fraction must be in (0, 1], got {self.fill}")
        if not self.noise >= 0:
            raise SettingsError(f"depth noise must be >= 0 metres, got {self.noise}")
        if not 0 <= self.outliers < 1:
            raise SettingsError(f"outlier fraction must be in [0, 1), got {self.outliers}")
        if not self.angle_jitter >= 0:
            raise SettingsError(f"angle jitter must be >= 0 degrees, got {self.angle_jitter}")
        if not self.unit > 0:
            raise SettingsError(f"unit (metres per file unit) must be positive, got {self.unit}")
        if not 0 <= self.ambient <= 1:
            raise SettingsError(f"ambient must be in [0, 1], got {self.ambient}")
        if not self.table_cut >= 0:
            raise SettingsError(f"table cut height must be >= 0 metres, got {self.table_cut}")

    @property
    def step(self) -> float:
        """Nominal table step, degrees."""
        return 360.0 / self.n_scans

    def nominal_angles(self) -> NDArray[np.float64]:
        """Nominal table angles (n_scans,), degrees."""
        return self.start_angle + self.step * np.arange(self.n_scans)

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

    @property
    def metres_per_unit(self) -> float:
        """Metres per normalised model unit."""
        if self.model is None:
            raise SettingsError("scan set has no model")
        return self.settings.unit / self.model.scale

    def ground_truth(self) -> object:
        """The scanned mesh in the object frame, metres, as a ``trimesh.Trimesh``."""
        if self.model is None:
            raise SettingsError("scan set has no model")
        return ground_truth_mesh(self.model, self.settings.unit)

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

    meshes = [trimesh.Trimesh(p.vertices.astype(np.float64) * (unit / model.scale), p.faces.astype(np.int64), process=False)
              for p in model.parts]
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


def object_to_room(table_angle_deg: float, table_offset: Sequence[float]) -> NDArray[np.float64]:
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
    ring = np.stack([offset_normalised[0] + radius * np.cos(angles), offset_normalised[1] + radius * np.sin(angles), np.full(n, z)], 1)
    verts = np.vstack([[offset_normalised[0], offset_normalised[1], z], ring]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)], np.uint32)
    normals = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (n + 1, 1))
    return MeshPart(verts, normals, faces, base_color=np.array([0.35, 0.35, 0.38, 1.0], np.float32), name="turntable")


def simulate_scans(model: str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | Model3D,
                   settings: ScanSettings | None = None, *, renderer: Renderer | None = None) -> ScanSet:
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
    scene = Model3D(list(mesh.parts) + ([_table_part(mesh, -offset / metres)] if settings.table else []), [], mesh.source,
                    mesh.sha256, mesh.up, mesh.scale, mesh.offset)
    render = RenderSettings(size=settings.size, fov=settings.fov, msaa=0, projection="perspective", fill=settings.fill,
                            ambient=settings.ambient)
    intrinsics = Intrinsics.from_projection(perspective(settings.fov, 1.0, 1.0, 2.0), settings.size, settings.size)

    nominal = settings.nominal_angles()
    jitter_rng = np.random.default_rng([settings.seed, 1_000_003])
    true_angles = nominal + (jitter_rng.normal(0.0, settings.angle_jitter, len(nominal)) if settings.angle_jitter > 0 else 0.0)
    poses = [np.linalg.inv(object_to_room(a, offset)) @ cam_room for a in true_angles]
    views = [view_for_pose(_normalised_gl_pose(pose, metres)) for pose in poses]

    own = renderer is None
    gl = renderer or Renderer()
    scans: list[Scan] = []
    try:
        for batch in gl.iter_batches(scene, views, render, batch_size=8, depth=True):
            for image, depth_n in zip(batch.images, batch.depths):
                i = len(scans)
                rng = np.random.default_rng([settings.seed, i])
                scans.append(_scan_from_render(image, depth_n * metres, intrinsics, poses[i], table_z, settings, rng,
                                               f"scan_{i:03d}", float(nominal[i]), float(true_angles[i])))
    finally:
        if own:
            gl.release()
    room_cam = np.linalg.inv(cam_room)
    return ScanSet(scans, intrinsics, settings, room_cam[:3, :3] @ np.array([0.0, 0.0, 1.0]), room_cam[:3, 3].copy(),
                   cam_room, mesh)


def _scan_from_render(image: NDArray[np.uint8], depth: NDArray[np.float32], intrinsics: Intrinsics, pose: NDArray[np.float64],
                      table_z: float, settings: ScanSettings, rng: np.random.Generator, name: str, nominal: float,
                      true_angle: float) -> Scan:
    """Noise, outliers, back-projection and the table cut of one rendered depth image (metres)."""
    depth = depth.astype(np.float64)
    valid = np.isfinite(depth)
    if settings.noise > 0:
        depth[valid] += rng.normal(0.0, settings.noise, int(valid.sum()))
    if settings.outliers > 0 and valid.any():
        rows, cols = np.nonzero(valid)
        pick = rng.random(len(rows)) < settings.outliers
        lo, hi = float(depth[valid].min()), float(depth[valid].max())
        margin = 0.1 * (hi - lo)
        depth[rows[pick], cols[pick]] = rng.uniform(lo - margin, hi + margin, int(pick.sum()))
    points, pixels = back_project(depth, intrinsics)
    height = transform_points(points, pose)[:, 2] - table_z
    keep = height >= settings.table_cut
    colors = image[pixels[keep, 1], pixels[keep, 0]]
    return Scan(points[keep], np.ascontiguousarray(colors), name, pose, nominal, true_angle, pixels[keep])


# ---------------------------------------------------------------------------------------------- I/O


def ply_bytes(points: NDArray[np.floating], colors: NDArray[np.uint8] | None = None,
              normals: NDArray[np.floating] | None = None) -> bytes:
    """A binary little-endian PLY point cloud: float32 x y z, optional nx ny nz, optional uchar rgb."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    table = np.zeros(len(points), dtype=fields)
    table["x"], table["y"], table["z"] = np.asarray(points, np.float64).T
    if normals is not None:
        table["nx"], table["ny"], table["nz"] = np.asarray(normals, np.float64).T
    if colors is not None:
        table["red"], table["green"], table["blue"] = np.asarray(colors)[:, :3].T
    props = "".join(f"property {'float' if t == '<f4' else 'uchar'} {n}\n" for n, t in fields)
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{props}end_header\n"
    return header.encode("ascii") + table.tobytes()


def write_scans(scans: ScanSet | Sequence[Scan], directory: str | os.PathLike[str], *,
                intrinsics: Intrinsics | None = None, settings: ScanSettings | None = None) -> list[Path]:
    """Write one PLY per scan (``<name>.ply``, points in its camera frame, metres, RGB) and ``poses.json``.

    Every file is written atomically; ``poses.json`` comes last, so a folder with it is complete.
    It holds the format tag, the camera-frame convention, the intrinsics and settings (when known),
    the table calibration of a :class:`ScanSet`, and per scan its file, nominal and true table
    angles and true pose (camera -> object frame, 4x4 row-major, metres).

    Returns
    -------
    list of Path
        The PLY files, in scan order.
    """
    out = Path(directory)
    scan_list = list(scans)
    if not scan_list:
        raise SettingsError("no scans to write")
    names = [s.name for s in scan_list]
    if len(set(names)) != len(names):
        raise SettingsError(f"scan names must be unique, got {names}")
    paths = []
    for scan in scan_list:
        path = out / f"{scan.name}.ply"
        data = ply_bytes(scan.points, scan.colors, scan.normals)
        write_atomic(path, lambda f, data=data: f.write(data))
        paths.append(path)
    meta: dict[str, object] = {"format": SCAN_FORMAT, "units": "metres",
                               "camera_frame": "OpenCV: x right, y down, z forward (optical axis)",
                               "pose": "camera -> object frame (4x4, row-major); object frame: model up on +Z, "
                                       "bounding-box centre at the origin"}
    if isinstance(scans, ScanSet):
        intrinsics = intrinsics or scans.intrinsics
        settings = settings or scans.settings
        meta["calibration"] = scans.calibration()
        meta["source"] = list(scans.model.source) if scans.model is not None else []
    if intrinsics is not None:
        meta["intrinsics"] = intrinsics.to_dict()
    if settings is not None:
        meta["settings"] = settings.to_dict()
        meta["turntable_step_deg"] = settings.step
    meta["scans"] = [{"file": p.name, "name": s.name, "n_points": len(s), "table_angle_deg": s.table_angle,
                      "true_table_angle_deg": s.true_table_angle,
                      "pose": None if s.pose is None else np.asarray(s.pose).tolist()} for p, s in zip(paths, scan_list)]
    write_json_atomic(out / POSES_FILE, meta)
    return paths


def read_scans(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Scan]:
    """Read scans from point-cloud files (PLY, PCD, XYZ, NPY), or from a folder written by :func:`write_scans`.

    A folder is read in the order of its ``poses.json`` (or of its sorted ``*.ply`` files). When a
    ``poses.json`` lies beside the files, the scans get its nominal table angles and true poses
    (poses are only used to evaluate, never to reconstruct).
    """
    path_list = [Path(paths)] if isinstance(paths, (str, os.PathLike)) else [Path(p) for p in paths]
    if len(path_list) == 1 and path_list[0].is_dir():
        folder = path_list[0]
        meta = _read_meta(folder)
        if meta is not None:
            path_list = [folder / e["file"] for e in meta.get("scans", [])]
        else:
            path_list = sorted(folder.glob("*.ply"))
        if not path_list:
            raise ModelLoadError(f"{folder}: holds no scans (no poses.json and no .ply files)")
    scans = []
    metas: dict[Path, dict[str, dict]] = {}
    for path in path_list:
        if not path.is_file():
            raise ModelLoadError(f"{path}: no such file")
        if path.stat().st_size == 0:
            raise ModelLoadError(f"{path}: file is empty")
        folder = path.parent
        if folder not in metas:
            meta = _read_meta(folder)
            metas[folder] = {e["file"]: e for e in meta.get("scans", [])} if meta else {}
        entry = metas[folder].get(path.name, {})
        cloud = read_point_cloud(path)
        pose = entry.get("pose")
        scans.append(Scan(cloud.points.astype(np.float64), cloud.colors[:, :3].copy(), path.stem,
                          None if pose is None else np.asarray(pose, np.float64), entry.get("table_angle_deg"),
                          entry.get("true_table_angle_deg"), None, cloud.normals))
    return scans


def read_calibration(directory: str | os.PathLike[str]) -> dict[str, list[float]] | None:
    """The table calibration (``table_axis``, ``table_point``, camera frame) of a scan folder, if any."""
    meta = _read_meta(Path(directory))
    return None if meta is None else meta.get("calibration")


def _read_meta(folder: Path) -> dict | None:
    path = folder / POSES_FILE
    if not path.is_file():
        return None
    try:
        meta = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise ModelLoadError(f"{path}: cannot read ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != SCAN_FORMAT:
        raise ModelLoadError(f"{path}: not a viewvote scan index (format {meta.get('format') if isinstance(meta, dict) else None!r})")
    return meta
