"""Camera matrices in OpenGL conventions: right-handed eye space, the camera looks down -Z.

All matrices are (4, 4) float64 and act on column vectors (``clip = P @ V @ world``). The
projection matrices are the ones ``glFrustum`` and ``glOrtho`` build (OpenGL 2.1 reference
pages), mapping the view volume to normalised device coordinates [-1, 1]^3 with the near plane
at z_ndc = -1.

The paper's Eq. 1 is the symmetric perspective matrix built here by :func:`perspective`
(``gluPerspective``). Its printed Eq. 2 (the orthographic matrix) has sign typos: the
translation terms must be -(r+l)/(r-l), -(t+b)/(t-b), -(f+n)/(f-n) and the z scale must be
-2/(f-n), as in ``glOrtho`` and :func:`orthographic`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SettingsError


def frustum(left: float, right: float, bottom: float, top: float, near: float, far: float) -> NDArray[np.float64]:
    """Perspective projection of ``glFrustum``.

    Parameters
    ----------
    left, right, bottom, top : float
        Extent of the view window on the near plane, eye-space units.
    near, far : float
        Positive distances to the near and far clipping planes, ``0 < near < far``.

    Returns
    -------
    (4, 4) float64
    """
    if not 0 < near < far:
        raise SettingsError(f"frustum needs 0 < near < far, got near={near}, far={far}")
    if right == left or top == bottom:
        raise SettingsError("frustum needs left != right and bottom != top")
    m = np.zeros((4, 4))
    m[0, 0] = 2 * near / (right - left)
    m[0, 2] = (right + left) / (right - left)
    m[1, 1] = 2 * near / (top - bottom)
    m[1, 2] = (top + bottom) / (top - bottom)
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2 * far * near / (far - near)
    m[3, 2] = -1.0
    return m


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> NDArray[np.float64]:
    """Symmetric perspective projection (``gluPerspective``; the paper's Eq. 1).

    Parameters
    ----------
    fovy_deg : float
        Vertical field of view, degrees, in (0, 180).
    aspect : float
        Width / height of the viewport.
    near, far : float
        Clipping distances, ``0 < near < far``.

    Returns
    -------
    (4, 4) float64, equal to ``frustum(-w, w, -h, h, near, far)`` with
    ``h = near * tan(fovy / 2)`` and ``w = aspect * h``.
    """
    if not 0 < fovy_deg < 180:
        raise SettingsError(f"field of view must be in (0, 180) degrees, got {fovy_deg}")
    half_height = near * math.tan(math.radians(fovy_deg) / 2)
    half_width = aspect * half_height
    return frustum(-half_width, half_width, -half_height, half_height, near, far)


def orthographic(left: float, right: float, bottom: float, top: float, near: float, far: float) -> NDArray[np.float64]:
    """Orthographic projection of ``glOrtho`` (the corrected form of the paper's Eq. 2).

    Parameters
    ----------
    left, right, bottom, top : float
        Extent of the view volume, eye-space units.
    near, far : float
        Signed distances to the clipping planes (``near != far``).

    Returns
    -------
    (4, 4) float64
    """
    if right == left or top == bottom or far == near:
        raise SettingsError("orthographic needs left != right, bottom != top and near != far")
    m = np.eye(4)
    m[0, 0] = 2 / (right - left)
    m[1, 1] = 2 / (top - bottom)
    m[2, 2] = -2 / (far - near)
    m[0, 3] = -(right + left) / (right - left)
    m[1, 3] = -(top + bottom) / (top - bottom)
    m[2, 3] = -(far + near) / (far - near)
    return m


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike) -> NDArray[np.float64]:
    """World-to-eye (view) matrix of ``gluLookAt``.

    Parameters
    ----------
    eye, target : (3,) array_like
        Camera position and the point it looks at, world units.
    up : (3,) array_like
        Approximate up direction; must not be parallel to ``target - eye``.

    Returns
    -------
    (4, 4) float64 rigid transform; its inverse is the camera pose.
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    norm = np.linalg.norm(right)
    if norm < 1e-12:
        raise SettingsError("look_at: the up vector is parallel to the viewing direction")
    right /= norm
    true_up = np.cross(right, forward)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = right, true_up, -forward
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def distance_for_fill(radius: float, fill: float, fovy_deg: float) -> float:
    """Camera distance at which a sphere's silhouette spans ``fill`` of the frame height.

    A sphere of radius ``r`` seen from distance ``d`` has angular radius ``asin(r / d)``; its
    silhouette covers ``tan(asin(r / d)) / tan(fovy / 2)`` of the half-frame, so
    ``d = r / sin(atan(fill * tan(fovy / 2)))``.

    Parameters
    ----------
    radius : float
        Bounding-sphere radius, model units.
    fill : float
        Fraction of the frame height (and width, for a square frame) in (0, 1].
    fovy_deg : float
        Vertical field of view, degrees.
    """
    if not 0 < fill <= 1:
        raise SettingsError(f"fill fraction must be in (0, 1], got {fill}")
    return radius / math.sin(math.atan(fill * math.tan(math.radians(fovy_deg) / 2)))


def crop_to_box(box_min: ArrayLike, box_max: ArrayLike, margin: float) -> NDArray[np.float64]:
    """Matrix that maps a square around an NDC box onto the whole viewport.

    Left-multiplying a projection ``P`` by it gives the off-axis frustum (``glFrustum`` with
    shifted ``left/right/bottom/top``, or the shifted ``glOrtho``) whose window is that
    square: the object is re-framed at full resolution instead of being cropped and resampled.

    Parameters
    ----------
    box_min, box_max : (2,) array_like
        Corners of the object's silhouette box in normalised device coordinates.
    margin : float
        Extra border, as a fraction of the box's larger half-side (0.1 = 10 %).

    Returns
    -------
    (4, 4) float64 acting on clip coordinates.
    """
    lo, hi = np.asarray(box_min, float), np.asarray(box_max, float)
    center = (lo + hi) / 2
    half = max(float(np.max(hi - lo)) / 2, 1e-6) * (1 + margin)
    m = np.eye(4)
    m[0, 0] = m[1, 1] = 1 / half
    m[0, 3], m[1, 3] = -center[0] / half, -center[1] / half
    return m
