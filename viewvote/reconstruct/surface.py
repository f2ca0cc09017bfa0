"""From a fused, oriented point cloud to a coloured triangle mesh (Open3D), and writing it.

* :func:`estimate_normals`: PCA normals (Open3D, hybrid radius/k search), oriented towards the
  camera that saw each point (a point's normal must face the scanner that measured it), or
  consistently over the tangent-plane graph (``orient_normals_consistent_tangent_plane``).
* :func:`poisson_mesh`: screened Poisson reconstruction (Kazhdan's, Open3D) on an octree of
  ``depth``; Poisson closes every hole with a smooth membrane, so vertices whose density (the
  number of points that support them) is in the lowest ``density_quantile``, or that lie farther
  than ``trim_distance`` from every point, are trimmed away: the unseen bottom stays open instead
  of being invented.
* :func:`ball_pivot_mesh`: ball pivoting with radii of 1, 2 and 4 times the point spacing, which
  interpolates the points (no smoothing, no hole filling).
* :func:`transfer_colors`: vertex colours as inverse-distance-weighted means of the ``k`` nearest points.
* :func:`write_mesh`: PLY (binary, vertex colours) or OBJ (``v x y z r g b``) written atomically.
* :func:`mesh_to_model`, :func:`cloud_to_model`: a normalised :class:`~viewvote.model.model3d.Model3D`
  to classify.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._files import write_bytes_atomic
from ..errors import SettingsError
from ..model.model3d import MeshPart, Model3D, normalise
from ..model.pointcloud import PointCloud
from ..scans.errors import ReconstructionError
from ..scans.o3d import open3d, to_o3d
from .settings import MESH_FORMATS, ORIENTATIONS


def estimate_normals(
    points: NDArray[np.floating],
    radius: float,
    *,
    cameras: NDArray[np.float64] | None = None,
    labels: NDArray[np.integer] | None = None,
    orient: str = "cameras",
    k: int = 30,
) -> NDArray[np.float64]:
    """Unit normals (N, 3) of a fused cloud, consistently oriented.

    Parameters
    ----------
    points : (N, 3) float, metres
    radius : float
        Neighbourhood radius of the PCA (at most ``k`` neighbours), metres.
    cameras : (S, 3) float, optional
        Camera centres of the scans, same frame.
    labels : (N,) int, optional
        Which scan (row of ``cameras``) saw each point.
    orient : {'cameras', 'tangent-plane'}
        Turn every normal towards its point's camera, or propagate one orientation over the
        Riemannian graph of tangent planes (then turned outwards: most normals facing away from
        the centroid).
    """
    if orient not in ORIENTATIONS:
        raise SettingsError(f"unknown normal orientation {orient!r}; use one of {', '.join(ORIENTATIONS)}")
    o3d = open3d()
    pcd = to_o3d(points)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=k))
    normals = np.asarray(pcd.normals, np.float64).copy()
    pts = np.asarray(points, np.float64)
    if orient == "cameras":
        if cameras is None or labels is None:
            raise SettingsError("orienting normals towards the cameras needs the camera centres and a scan label per point")
        towards = np.asarray(cameras, np.float64)[np.asarray(labels)] - pts
        flip = np.einsum("ij,ij->i", normals, towards) < 0
        normals[flip] *= -1
    else:
        pcd.orient_normals_consistent_tangent_plane(min(k, max(3, len(pts) - 1)))
        normals = np.asarray(pcd.normals, np.float64).copy()
        if np.einsum("ij,ij->i", normals, pts - pts.mean(axis=0)).mean() < 0:
            normals *= -1
    return normals


def clean_mesh(mesh: Any, min_component: float = 0.02) -> Any:
    """Remove degenerate and duplicated triangles, non-manifold edges and components smaller than
    ``min_component`` times the largest one's triangle count (an Open3D ``TriangleMesh``, in place)."""
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    mesh.remove_duplicated_vertices()
    mesh.remove_non_manifold_edges()
    if len(mesh.triangles):
        clusters, counts, _ = mesh.cluster_connected_triangles()
        clusters, counts = np.asarray(clusters), np.asarray(counts)
        small = counts[clusters] < min_component * counts.max()
        mesh.remove_triangles_by_mask(small)
    mesh.remove_unreferenced_vertices()
    return mesh


def poisson_mesh(
    points: NDArray[np.floating],
    normals: NDArray[np.floating],
    *,
    depth: int = 8,
    density_quantile: float = 0.02,
    trim_distance: float | None = None,
    min_component: float = 0.02,
    keep: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Screened Poisson surface of an oriented cloud, trimmed; the same cloud gives the same mesh, bit for bit (one thread).

    Parameters
    ----------
    points, normals : (N, 3) float
        Metres; unit normals pointing out of the surface.
    depth : int
        Octree depth (2^depth cells across the bounding box, enlarged by 1.1).
    density_quantile : float
        Vertices whose density is below this quantile of all densities are removed.
    trim_distance : float, optional
        Vertices farther than this from every point are removed too (metres).
    min_component : float
        Components with fewer triangles than this share of the largest one are removed.
    keep : callable, optional
        ``keep(vertices) -> (V,) bool``: vertices to keep although the density or distance would trim
        them (those no scan could have seen, :class:`~viewvote.reconstruct.bottom.ScanVisibility`).

    Returns
    -------
    vertices (V, 3) float64, faces (F, 3) int64
    """
    if not 1 <= depth <= 12:
        raise SettingsError(f"Poisson octree depth must be within 1..12, got {depth}")
    if not 0 <= density_quantile < 1:
        raise SettingsError(f"density quantile must be in [0, 1), got {density_quantile}")
    o3d = open3d()
    pcd = to_o3d(points, normals=normals)
    # one thread: Kazhdan's solver sums in the order its threads finish, so several give other meshes run to run
    mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pcd, depth=depth, scale=1.1, linear_fit=False, n_threads=1
    )
    densities = np.asarray(densities)
    remove = densities < np.quantile(densities, density_quantile) if density_quantile > 0 else np.zeros(len(densities), bool)
    if trim_distance is not None:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(np.asarray(points, np.float64)).query(np.asarray(mesh.vertices), k=1)
        remove |= d > trim_distance
    if keep is not None and remove.any():
        remove[remove] = ~keep(np.asarray(mesh.vertices)[remove])
    mesh.remove_vertices_by_mask(remove)
    clean_mesh(mesh, min_component)
    return np.asarray(mesh.vertices, np.float64).copy(), np.asarray(mesh.triangles, np.int64).copy()


def ball_pivot_mesh(
    points: NDArray[np.floating],
    normals: NDArray[np.floating],
    spacing: float,
    *,
    radii_factors: tuple[float, ...] = (1.0, 2.0, 4.0),
    min_component: float = 0.02,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Ball-pivoting surface through the points, with ball radii ``spacing * radii_factors`` (metres)."""
    if not spacing > 0:
        raise SettingsError(f"ball pivoting needs a positive point spacing, got {spacing}")
    o3d = open3d()
    pcd = to_o3d(points, normals=normals)
    radii = o3d.utility.DoubleVector([spacing * f for f in radii_factors])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pcd, radii)
    clean_mesh(mesh, min_component)
    return np.asarray(mesh.vertices, np.float64).copy(), np.asarray(mesh.triangles, np.int64).copy()


def transfer_colors(
    vertices: NDArray[np.floating], points: NDArray[np.floating], colors: NDArray[np.uint8], k: int = 4
) -> NDArray[np.uint8]:
    """Vertex colours (V, 3) uint8: inverse-distance-weighted mean of the ``k`` nearest points' colours."""
    from scipy.spatial import cKDTree

    if len(vertices) == 0:
        return np.zeros((0, 3), np.uint8)
    k = max(1, min(k, len(points)))
    d, idx = cKDTree(np.asarray(points, np.float64)).query(np.asarray(vertices, np.float64), k=k)
    if k == 1:
        d, idx = d[:, None], idx[:, None]
    w = 1.0 / np.maximum(d, 1e-9)
    w /= w.sum(axis=1, keepdims=True)
    rgb = np.einsum("vk,vkc->vc", w, np.asarray(colors, np.float64)[idx][..., :3])
    return np.clip(rgb.round(), 0, 255).astype(np.uint8)


def to_trimesh(vertices: NDArray[np.floating], faces: NDArray[np.integer], colors: NDArray[np.uint8] | None = None) -> Any:
    """A ``trimesh.Trimesh`` with RGBA vertex colours (no processing: indices are kept)."""
    import trimesh

    rgba = None
    if colors is not None:
        rgba = np.hstack([np.asarray(colors)[:, :3], np.full((len(colors), 1), 255, np.uint8)])
    return trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), vertex_colors=rgba, process=False)


def mesh_bytes(mesh: Any, suffix: str) -> bytes:
    """The mesh encoded as a ``suffix`` file (PLY: binary with vertex colours; OBJ: ``v x y z r g b``)."""
    suffix = suffix.lower()
    if suffix not in MESH_FORMATS:
        raise SettingsError(f"unsupported mesh format {suffix or '(none)'}; use one of {', '.join(MESH_FORMATS)}")
    data = mesh.export(file_type=suffix[1:])
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)


def write_mesh(mesh: Any, path: str | os.PathLike[str]) -> Path:
    """Write a trimesh mesh atomically; the format follows the suffix (.ply, .obj, .glb, .stl, .off)."""
    target = Path(path)
    write_bytes_atomic(target, mesh_bytes(mesh, target.suffix))  # encoded first: a bad format writes nothing
    return target


def _hash(*arrays: NDArray) -> str:
    digest = hashlib.sha256()
    for a in arrays:
        digest.update(np.ascontiguousarray(a).tobytes())
    return digest.hexdigest()


def mesh_to_model(mesh: Any, name: str = "reconstruction") -> Model3D:
    """A normalised :class:`~viewvote.model.model3d.Model3D` (one part, vertex colours, +Z up) of a trimesh mesh."""
    vertices = np.asarray(mesh.vertices, np.float32)
    faces = np.asarray(mesh.faces, np.uint32)
    if len(faces) == 0:
        raise ReconstructionError(f"{name}: the mesh has no triangles")
    colors = None
    if getattr(mesh.visual, "kind", None) == "vertex":
        colors = np.asarray(mesh.visual.vertex_colors, np.uint8)
    part = MeshPart(vertices, np.asarray(mesh.vertex_normals, np.float32), faces, vertex_colors=colors, name=name)
    return normalise(Model3D([part], [], (name,), _hash(vertices, faces), "z"))


def cloud_to_model(
    points: NDArray[np.floating],
    colors: NDArray[np.uint8],
    normals: NDArray[np.floating] | None = None,
    name: str = "fused cloud",
) -> Model3D:
    """A normalised :class:`~viewvote.model.model3d.Model3D` holding one point cloud (rendered as splats)."""
    pts = np.asarray(points, np.float32)
    if len(pts) == 0:
        raise ReconstructionError(f"{name}: the point cloud is empty")
    rgba = np.hstack([np.asarray(colors)[:, :3], np.full((len(pts), 1), 255, np.uint8)])
    cloud = PointCloud(pts, rgba, None if normals is None else np.asarray(normals, np.float32))
    return normalise(Model3D([], [cloud], (name,), _hash(pts), "z"))
