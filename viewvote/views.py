"""The view sphere: where the cameras sit around the object.

Angles follow the paper: the polar angle is measured from the object's up axis (+Z after
normalisation), so polar 0 deg looks straight down on the object's top and polar 180 deg
looks up at its bottom; the azimuth turns about +Z, starting at +X. The default grid has 60
azimuth steps of 6 deg and 7 polar angles 0..180 deg in 30 deg steps: 420 views, ordered ring
by ring (``index = polar_index * n_azimuth + azimuth_index``).

Each camera looks at the centre. Its up vector is the direction of decreasing polar angle,
``(-cos(p) cos(a), -cos(p) sin(a), sin(p))``: world up at the equator, and still well defined
at the poles, where it turns with the azimuth (so the 60 views of a pole ring are the top view
rotated in 6 deg steps, as on the paper's turntable).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import SettingsError
from .settings import LAYOUTS, LayoutName, as_floats, check_options, setting

GOLDEN_ANGLE_DEG = 180.0 * (3.0 - math.sqrt(5.0))
MAX_VIEWS = 100_000
"""Most views a sphere may hold (the Fibonacci layout's ``n_views`` bound; 0.5 deg grid steps give 259,920)."""


@dataclass(frozen=True)
class View:
    """One camera on the view sphere.

    Attributes
    ----------
    index : int
        Position in the sphere's view list.
    azimuth : float
        Degrees about +Z from +X, in [0, 360).
    polar : float
        Degrees from +Z, in [0, 180].
    direction : (3,) float64
        Unit vector from the centre to the camera.
    up : (3,) float64
        Unit up vector of the camera, orthogonal to ``direction``.
    center : (3,) float64
        The point looked at, normalised model units.
    radius : float or None
        Camera distance from the centre; None lets the renderer choose it from the fill
        fraction.
    azimuth_index, polar_index : int
        Grid coordinates (for a Fibonacci sphere ``polar_index`` is 0 and
        ``azimuth_index`` the index).
    """

    index: int
    azimuth: float
    polar: float
    direction: NDArray[np.float64] = field(repr=False)
    up: NDArray[np.float64] = field(repr=False)
    center: NDArray[np.float64] = field(repr=False)
    radius: float | None = None
    azimuth_index: int = 0
    polar_index: int = 0

    def eye(self, distance: float | None = None) -> NDArray[np.float64]:
        """Camera position (3,) at ``distance`` (default: the view's radius)."""
        d = self.radius if distance is None else distance
        if d is None:
            raise SettingsError("view has no radius; pass a distance")
        return self.center + d * self.direction

    def pose(self, distance: float | None = None) -> NDArray[np.float64]:
        """Camera-to-world transform (4, 4); columns: right, up, backward, position.

        The camera looks down its -Z axis (OpenGL convention).
        """
        backward = self.direction
        right = np.cross(-backward, self.up)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, self.up, backward, self.eye(distance)
        return m

    def view_matrix(self, distance: float | None = None) -> NDArray[np.float64]:
        """World-to-eye transform (4, 4), the inverse of :meth:`pose`."""
        pose = self.pose(distance)
        m = np.eye(4)
        m[:3, :3] = pose[:3, :3].T
        m[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
        return m


def spherical_direction(azimuth_deg: float, polar_deg: float) -> NDArray[np.float64]:
    """Unit vector (3,) at the given azimuth and polar angle (degrees)."""
    a, p = math.radians(azimuth_deg), math.radians(polar_deg)
    return np.array([math.sin(p) * math.cos(a), math.sin(p) * math.sin(a), math.cos(p)])


def camera_up(azimuth_deg: float, polar_deg: float) -> NDArray[np.float64]:
    """Unit up vector (3,): the direction of decreasing polar angle, defined at the poles too."""
    a, p = math.radians(azimuth_deg), math.radians(polar_deg)
    return np.array([-math.cos(p) * math.cos(a), -math.cos(p) * math.sin(a), math.sin(p)])


def _grid_count(step: float, stop: float, inclusive: bool) -> int:
    """How many angles ``0, step, 2 step ...`` up to ``stop`` (included when ``inclusive``) the grid holds."""
    if not step > 0:
        raise SettingsError(f"angle step must be positive, got {step}")
    count = math.floor(stop / step + 1e-9)
    if not inclusive and math.isclose(count * step, stop, abs_tol=1e-9):
        count -= 1
    return count + 1


def _grid_angles(step: float, stop: float, inclusive: bool) -> list[float]:
    return [round(i * step, 9) for i in range(_grid_count(step, stop, inclusive))]


@dataclass(frozen=True)
class ViewSphere:
    """Camera positions on a sphere around the object.

    Parameters
    ----------
    azimuth_step : float
        Degrees between azimuth steps (default 6: 60 steps).
    polar_step : float
        Degrees between polar rings (default 30).
    max_polar : float
        Largest polar angle, degrees (180: 7 rings, 420 views; 120: 300; 90: 240).
    min_polar : float
        Smallest polar angle, degrees.
    radius : float or None
        Camera distance from the centre in normalised model units (the model fits the unit
        sphere); None lets the renderer set it from its fill fraction.
    center : tuple of 3 float
        The point the cameras look at.
    layout : {'grid', 'fibonacci'}
        The paper's azimuth x polar grid, or ``n_views`` points evenly spread over the
        spherical cap ``min_polar..max_polar`` (a Fibonacci lattice).
    n_views : int
        Number of views of the Fibonacci layout.
    """

    azimuth_step: float = setting(6.0, "degrees between azimuths", metavar="DEG", gt=0, le=360)
    polar_step: float = setting(30.0, "degrees between polar rings", metavar="DEG", gt=0, le=180)
    max_polar: float = setting(180.0, "largest polar angle, degrees", metavar="DEG", ge=0, le=180)
    min_polar: float = setting(0.0, "smallest polar angle, degrees", metavar="DEG", ge=0, le=180)
    radius: float | None = setting(None, "camera distance in model radii (default: set by the fill fraction)", app=False)
    center: tuple[float, float, float] = setting((0.0, 0.0, 0.0), "the point the cameras look at", cli=False, app=False)
    layout: str = setting("grid", "azimuth x polar grid or an even Fibonacci sphere", choices=LAYOUTS)
    n_views: int = setting(420, "views of the Fibonacci layout", ge=1, le=100_000)

    def __post_init__(self) -> None:
        as_floats(self)
        if not 0 <= self.min_polar <= self.max_polar <= 180:
            raise SettingsError(f"polar range must satisfy 0 <= min <= max <= 180, got {self.min_polar}..{self.max_polar}")
        if self.radius is not None and not (isinstance(self.radius, numbers.Real) and math.isfinite(self.radius)):
            raise SettingsError(f"camera radius must be a finite number, got {self.radius!r}")
        if self.radius is not None and self.radius <= 1.0:
            raise SettingsError(f"camera radius {self.radius} is inside the object's unit sphere")
        try:
            center = np.asarray(self.center, dtype=np.float64)
        except (TypeError, ValueError):
            center = np.full(1, np.nan)
        if center.shape != (3,) or not np.isfinite(center).all():
            raise SettingsError(f"center must be three finite numbers, got {self.center!r}")
        check_options(self)  # the choices and bounds declared on the fields above
        if self.layout == LayoutName.GRID:
            polar_range = self.max_polar - self.min_polar
            count = _grid_count(self.azimuth_step, 360.0, False) * _grid_count(self.polar_step, polar_range, True)
            if count > MAX_VIEWS:
                raise SettingsError(
                    f"the grid of azimuth step {self.azimuth_step:g} and polar step {self.polar_step:g} holds {count} views "
                    f"(limit {MAX_VIEWS})"
                )

    @property
    def azimuths(self) -> list[float]:
        """Azimuth angles of the grid, degrees, in [0, 360)."""
        return _grid_angles(self.azimuth_step, 360.0, inclusive=False)

    @property
    def polars(self) -> list[float]:
        """Polar angles of the grid's rings, degrees, ``min_polar..max_polar`` inclusive."""
        return [self.min_polar + a for a in _grid_angles(self.polar_step, self.max_polar - self.min_polar, inclusive=True)]

    def __len__(self) -> int:
        if self.layout == LayoutName.FIBONACCI:
            return self.n_views
        return len(self.azimuths) * len(self.polars)

    def views(self) -> list[View]:
        """All views, ring by ring for the grid layout."""
        center = np.asarray(self.center, dtype=np.float64)
        out: list[View] = []
        if self.layout == LayoutName.GRID:
            for pi, polar in enumerate(self.polars):
                for ai, azimuth in enumerate(self.azimuths):
                    out.append(self._view(len(out), azimuth, polar, center, ai, pi))
            return out
        z_top, z_bottom = math.cos(math.radians(self.min_polar)), math.cos(math.radians(self.max_polar))
        for i in range(self.n_views):
            z = z_top - (z_top - z_bottom) * (i + 0.5) / self.n_views
            polar = math.degrees(math.acos(max(-1.0, min(1.0, z))))
            azimuth = (i * GOLDEN_ANGLE_DEG) % 360.0
            out.append(self._view(i, azimuth, polar, center, i, 0))
        return out

    def _view(self, index: int, azimuth: float, polar: float, center: NDArray[np.float64], ai: int, pi: int) -> View:
        return View(
            index, azimuth, polar, spherical_direction(azimuth, polar), camera_up(azimuth, polar), center, self.radius, ai, pi
        )

    def to_dict(self) -> dict[str, object]:
        """Settings as plain JSON types."""
        return {
            "layout": self.layout,
            "azimuth_step": self.azimuth_step,
            "polar_step": self.polar_step,
            "min_polar": self.min_polar,
            "max_polar": self.max_polar,
            "radius": self.radius,
            "center": list(self.center),
            "n_views": len(self),
        }
