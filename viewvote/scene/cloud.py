"""A scanned scene as coloured points: read from a point cloud, a mesh or several scans.

* **A point cloud** (PLY without faces, PCD, XYZ/TXT/PTS, NPY): its points, times ``unit`` metres.
  When every point lies in front of the origin (z > 0), the cloud is taken to be in a depth
  camera's frame (OpenCV: x right, y down, z forward), and the scanner's viewpoint is the origin.
* **A mesh** (OBJ, PLY with faces, GLB, ...): ``mesh_points`` points sampled evenly over its
  surface with their texture or vertex colours (trimesh); no viewpoint.
* **Several scans** (files or a scan folder, as ``viewvote reconstruct`` takes them): registered
  by the reconstruction's registration with its defaults (:func:`viewvote.scans.register.register_scans`,
  Open3D: a turntable, the angles unknown) into the first scan's camera frame and merged; the
  viewpoint is the first scan's camera.

A cloud of more than ``max_points`` points is voxel-downsampled, with a note
(:class:`~viewvote.model.pointcloud.PointCloudNoteWarning`), as ``load_model`` does for clouds.
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ModelLoadError
from ..model.model3d import SUFFIXES
from ..model.pointcloud import POINT_SUFFIXES, PointCloud, PointCloudNoteWarning, read_point_cloud, voxel_downsample
from ..scans.errors import RegistrationError
from ..scans.register import register_scans
from ..scans.scan import transform_points
from ..scans.scan_io import read_scans
from ..scans.settings import RegistrationSettings
from .errors import SceneError
from .settings import SceneSettings


def ply_has_no_faces(path: Path) -> bool:
    """True for a PLY whose header declares no faces (a point cloud)."""
    with open(path, "rb") as f:
        header = f.read(4096).split(b"end_header")[0].decode("ascii", "replace")
    faces = re.search(r"element\s+face\s+(\d+)", header)
    return faces is None or int(faces.group(1)) == 0


SceneInput = str | os.PathLike[str] | Sequence[str | os.PathLike[str]]
"""A scene file, several scan files, or a scan folder."""


@dataclass
class SceneCloud:
    """A scene's coloured points.

    Attributes
    ----------
    points : (N, 3) float64
        Metres, in the input's frame.
    colors : (N, 3) uint8
        RGB.
    name : str
        The file(s) it came from (for messages and ``scene.json``).
    viewpoint : (4, 4) float64 or None
        The scanner's camera (OpenCV axes) -> the points' frame, when known.
    notes : list of str
        What was changed on loading (downsampling, registration).
    """

    points: NDArray[np.float64]
    colors: NDArray[np.uint8]
    name: str = "scene"
    viewpoint: NDArray[np.float64] | None = None
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.points)

    def sha256(self) -> str:
        """Hash of the points and colours."""
        h = hashlib.sha256(np.ascontiguousarray(self.points, np.float64).tobytes())
        h.update(np.ascontiguousarray(self.colors, np.uint8).tobytes())
        return h.hexdigest()

    def limited(self, max_points: int) -> SceneCloud:
        """This cloud, voxel-downsampled to at most ``max_points`` points (with a warning and a note) when larger."""
        if len(self) <= max_points:
            return self
        rgba = np.hstack([self.colors, np.full((len(self), 1), 255, np.uint8)])
        small, side = voxel_downsample(PointCloud(self.points.astype(np.float32), rgba), max_points)
        note = (
            f"{self.name}: {len(self)} points voxel-downsampled to {len(small)} "
            f"(voxel {side:.4g} m; limit max_points={max_points})"
        )
        warnings.warn(note, PointCloudNoteWarning, stacklevel=2)
        return SceneCloud(
            small.points.astype(np.float64), small.colors[:, :3].copy(), self.name, self.viewpoint, [*self.notes, note]
        )


def _camera_viewpoint(points: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The identity (the points are in the scanner's camera frame) when every point is in front of the origin, else None."""
    return np.eye(4) if len(points) and bool((points[:, 2] > 0).all()) else None


def _mesh_points(path: Path, count: int, seed: int) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    """``count`` points sampled over a mesh file's surface and their colours (N, 3) uint8 (grey when it has none)."""
    import trimesh

    try:
        loaded: Any = trimesh.load(str(path), force="scene", process=False)
        mesh = loaded.to_geometry()
    except Exception as exc:
        raise ModelLoadError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ModelLoadError(f"{path}: contains no triangles")
    try:
        points, _, colors = trimesh.sample.sample_surface(mesh, count, sample_color=True, seed=seed)
        rgb = np.asarray(colors)[:, :3].astype(np.uint8)
    except Exception:  # no colours (or texture) to sample
        points, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
        rgb = np.full((len(points), 3), 160, np.uint8)
    return np.asarray(points, np.float64), rgb


def load_scene(paths: SceneInput, settings: SceneSettings | None = None) -> SceneCloud:
    """Read a scene (module docstring).

    Parameters
    ----------
    paths : path, paths or a folder
        One point cloud or mesh file; several scan files or a scan folder.
    settings : SceneSettings, optional
        Its ``unit`` (metres per file unit), ``max_points`` (larger clouds are voxel-downsampled,
        with a note), ``mesh_points`` (points sampled over a mesh) and ``seed`` (of the sampling).

    Raises
    ------
    ModelLoadError
        A missing, empty or unreadable file.
    SceneError
        Scans that do not register.
    """
    settings = settings or SceneSettings()
    unit, max_points = settings.unit, settings.max_points
    path_list = [Path(paths)] if isinstance(paths, (str, os.PathLike)) else [Path(p) for p in paths]
    if not path_list:
        raise ModelLoadError("no scene file given")
    name = ", ".join(str(p) for p in path_list)
    if len(path_list) > 1 or path_list[0].is_dir():
        return _merged_scans(path_list, name, unit).limited(max_points)
    path = path_list[0]
    if not path.is_file():
        raise ModelLoadError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ModelLoadError(f"{path}: file is empty")
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ModelLoadError(f"{path}: unsupported file type {path.suffix or '(none)'}; use one of {', '.join(SUFFIXES)}")
    if suffix in POINT_SUFFIXES or (suffix == ".ply" and ply_has_no_faces(path)):
        cloud = read_point_cloud(path)
        points = cloud.points.astype(np.float64) * unit
        return SceneCloud(points, cloud.colors[:, :3].copy(), str(path), _camera_viewpoint(points)).limited(max_points)
    points, colors = _mesh_points(path, settings.mesh_points, settings.seed)
    note = f"{path}: a mesh, {len(points)} points sampled over its surface"
    return SceneCloud(points * unit, colors, str(path), None, [note]).limited(max_points)


def _merged_scans(paths: list[Path], name: str, unit: float) -> SceneCloud:
    """Several scans registered into the first scan's camera frame (the reconstruction's registration) and merged."""

    scans = read_scans(paths)
    for scan in scans:
        scan.points = scan.points * unit
    if len(scans) == 1:
        return SceneCloud(scans[0].points, scans[0].colors, name, _camera_viewpoint(scans[0].points))
    try:
        registration = register_scans(scans, RegistrationSettings())
    except RegistrationError as exc:
        raise SceneError(f"{name}: the scans do not register ({exc})") from exc
    points = np.concatenate([transform_points(s.points, pose) for s, pose in zip(scans, registration.poses, strict=True)])
    colors = np.concatenate([s.colors for s in scans])
    note = f"{len(scans)} scans registered ({registration.mode}) into the first scan's frame"
    return SceneCloud(points, colors, name, np.eye(4), [note, *registration.notes])
