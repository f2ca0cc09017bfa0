"""A scan: coloured points in a depth camera's frame; its pinhole intrinsics and back-projection.

The camera frame is OpenCV's, as a real depth camera (and Open3D) delivers it: x right, y down,
z forward along the optical axis, metres. :class:`Scan` is the input of the reconstruction
(:func:`~viewvote.reconstruct.pipeline.reconstruct_scans`), whether read from files
(:func:`~viewvote.scans.scan_io.read_scans`) or simulated
(:func:`~viewvote.scans.simulate.simulate_scans`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import SettingsError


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

    def in_object_frame(self) -> NDArray[np.float64]:
        """Points (N, 3) moved into the object frame with the true pose, metres."""
        if self.pose is None:
            raise SettingsError(f"{self.name}: has no true pose")
        return transform_points(self.points, self.pose)


def transform_points(points: NDArray[np.floating], transform: NDArray[np.float64]) -> NDArray[np.float64]:
    """Apply a rigid transform (4, 4) to points (N, 3)."""
    pts = np.asarray(points, np.float64)
    return pts @ transform[:3, :3].T + transform[:3, 3]
