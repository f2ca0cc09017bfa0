"""Which directions the scans saw a reconstruction from, and the view sphere restricted to them.

A turntable scanner sees its object from one ring of directions (the camera's elevation, all the
way round as the table turns) and never from below: the bottom of a reconstruction is invented
(closed on the table plane) or missing. :class:`SeenDirections` records, in the reconstruction's
output frame (+Z the table axis up, the frame ``viewvote classify`` sees with ``--up z``), the
unit vector from the mesh's bounding-box centre (the centre of the view sphere once the mesh is
normalised) to every scan's camera. :func:`~viewvote.reconstruct.pipeline.reconstruct_scans` writes
it beside the mesh as ``<mesh stem>.seen.json`` (:func:`seen_path`), and ``viewvote classify``
reads it from there (:func:`find_seen`) and classifies from the views the scans support only
(:func:`seen_sphere`).

Which views are supported: with cameras all round the up axis at polar angles ``lo..hi``, every
surface whose normal is within 90 deg of some camera was seen, i.e. normals at polar angles
``lo - 90 .. hi + 90``. A view at polar angle ``p`` shows the normals within 90 deg of it, all of
them seen when ``p <= hi`` (cameras above the equator, ``hi < 90``; otherwise any ``p``) and
``p >= lo`` (cameras below it, ``lo > 90``). :func:`seen_polar_range` widens that range by a
margin (views that see the unseen part at grazing angles only); :func:`seen_sphere` keeps the
rings of a grid sphere that lie in it (or the Fibonacci points of that cap).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._files import write_json_atomic
from ..errors import ModelLoadError, SettingsError
from ..settings import LayoutName
from ..views import ViewSphere

SEEN_FORMAT = "viewvote-seen-directions/1"
"""The ``format`` tag of a seen-directions file."""

SEEN_SUFFIX = ".seen.json"
"""The sidecar's suffix: ``mug_scan.ply`` -> ``mug_scan.seen.json``."""

DEFAULT_SEEN_MARGIN = 30.0
"""Degrees by which :func:`seen_polar_range` widens the supported polar range (see the module docstring)."""

FULL_TURN_GAP = 90.0
"""Scans whose largest azimuth gap is at most this (degrees) saw the object all round."""


@dataclass(frozen=True)
class SeenDirections:
    """The directions (output frame) from which the scans saw a reconstruction.

    Attributes
    ----------
    directions : tuple of (x, y, z)
        Unit vectors from ``center`` to each scan's camera, in scan order.
    center : (x, y, z)
        Where the directions start: the mesh's bounding-box centre, metres (the view sphere's centre
        once ``viewvote classify`` has normalised the mesh).
    up : str
        The up axis of the frame (the reconstruction's output frame is +Z up).
    turntable : bool
        The scans were taken on a rotary table turning about +Z (a full turn): every azimuth was
        seen, whatever the registered azimuths say (a turntable registration of a rotationally
        symmetric object may put all cameras at one azimuth, because every turn looks the same).
    """

    directions: tuple[tuple[float, float, float], ...]
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: str = "z"
    turntable: bool = False

    def __post_init__(self) -> None:
        d = np.asarray(self.directions, np.float64).reshape(-1, 3) if len(self.directions) else np.zeros((0, 3))
        if len(d) == 0:
            raise SettingsError("a seen-directions record needs at least one direction")
        if not np.isfinite(d).all() or not np.all(np.abs(np.linalg.norm(d, axis=1) - 1) < 1e-6):
            raise SettingsError("seen directions must be finite unit vectors")
        object.__setattr__(self, "directions", tuple((float(x), float(y), float(z)) for x, y, z in d))
        c = tuple(float(x) for x in self.center)
        if len(c) != 3 or not all(math.isfinite(x) for x in c):
            raise SettingsError(f"seen-directions centre must be 3 finite numbers, got {self.center!r}")
        object.__setattr__(self, "center", c)
        if self.up != "z":
            raise SettingsError(f"seen directions are recorded in a +Z-up frame, got up={self.up!r}")

    @classmethod
    def from_cameras(
        cls, cameras: NDArray[np.floating], center: Sequence[float] | NDArray[np.floating], turntable: bool = False
    ) -> SeenDirections:
        """The record of camera centres (S, 3) seen from ``center`` (both output frame, metres)."""
        c = np.asarray(center, np.float64)
        v = np.asarray(cameras, np.float64).reshape(-1, 3) - c
        length = np.linalg.norm(v, axis=1)
        if not np.all(length > 0):
            raise SettingsError("a camera sits at the object's centre: no viewing direction")
        return cls(tuple(map(tuple, v / length[:, None])), (float(c[0]), float(c[1]), float(c[2])), "z", bool(turntable))

    @property
    def polar_deg(self) -> NDArray[np.float64]:
        """Polar angle of each direction from +Z, degrees (as :class:`~viewvote.views.ViewSphere` measures it)."""
        z = np.asarray(self.directions)[:, 2]
        return np.degrees(np.arccos(np.clip(z, -1.0, 1.0)))

    @property
    def azimuth_deg(self) -> NDArray[np.float64]:
        """Azimuth of each direction about +Z from +X, degrees in [0, 360)."""
        d = np.asarray(self.directions)
        return np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0

    def max_azimuth_gap_deg(self) -> float:
        """The largest azimuth interval no scan saw from, degrees (360 for a single direction)."""
        a = np.sort(self.azimuth_deg)
        if len(a) < 2:
            return 360.0
        return float(np.max(np.diff(np.r_[a, a[0] + 360.0])))

    def all_round(self) -> bool:
        """Whether the scans saw the object from every side: a turntable, or a largest azimuth gap <= :data:`FULL_TURN_GAP`."""
        return self.turntable or self.max_azimuth_gap_deg() <= FULL_TURN_GAP

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types: the record and a summary (``polar_deg``, ``max_azimuth_gap_deg``) that :meth:`from_dict` ignores."""
        polar = self.polar_deg
        return {
            "format": SEEN_FORMAT,
            "frame": "reconstruction output frame: +Z the table axis up, metres",
            "up": self.up,
            "turntable": self.turntable,
            "center_m": list(self.center),
            "directions": [list(d) for d in self.directions],
            "polar_deg": {"min": float(polar.min()), "max": float(polar.max())},
            "max_azimuth_gap_deg": self.max_azimuth_gap_deg(),
        }

    @classmethod
    def from_dict(cls, data: object, source: str = "seen-directions record") -> SeenDirections:
        """The record of :meth:`to_dict`'s output; a bad one raises :class:`~viewvote.errors.ModelLoadError` naming ``source``."""
        if not isinstance(data, dict) or data.get("format") != SEEN_FORMAT:
            raise ModelLoadError(f"{source}: not a {SEEN_FORMAT} record")
        try:
            return cls(
                tuple(tuple(float(x) for x in d) for d in data["directions"]),  # type: ignore[misc]
                tuple(float(x) for x in data["center_m"]),  # type: ignore[arg-type]
                str(data.get("up", "z")),
                bool(data.get("turntable", False)),
            )
        except (KeyError, TypeError, ValueError, SettingsError) as exc:
            raise ModelLoadError(f"{source}: bad seen-directions record ({exc})") from exc


def seen_path(mesh_path: str | os.PathLike[str]) -> Path:
    """The sidecar of a mesh file: ``scan/mug.ply`` -> ``scan/mug.seen.json``."""
    path = Path(mesh_path)
    return path.with_name(path.stem + SEEN_SUFFIX)


def write_seen(record: SeenDirections, path: str | os.PathLike[str]) -> Path:
    """Write ``record`` as JSON, atomically; returns the path."""
    write_json_atomic(path, record.to_dict())
    return Path(path)


def read_seen(path: str | os.PathLike[str]) -> SeenDirections:
    """Read a record written by :func:`write_seen` (:class:`~viewvote.errors.ModelLoadError` when it is unreadable)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ModelLoadError(f"{path}: cannot read the seen-directions record ({exc})") from exc
    return SeenDirections.from_dict(data, os.fspath(path))


def find_seen(model: object) -> tuple[Path, SeenDirections] | None:
    """The sidecar record of a model given as one mesh file (``<stem>.seen.json`` beside it), or None.

    Models of several files, Model3D objects and files without a sidecar have none.
    """
    if isinstance(model, (list, tuple)):
        if len(model) != 1:
            return None
        model = model[0]
    if not isinstance(model, (str, os.PathLike)):
        return None
    path = seen_path(model)
    return (path, read_seen(path)) if path.is_file() else None


def seen_polar_range(record: SeenDirections, margin_deg: float = DEFAULT_SEEN_MARGIN) -> tuple[float, float]:
    """The polar angles (degrees, ``lo <= hi``) of the views whose visible surface the scans saw, widened by ``margin_deg``.

    Scans that did not go all round (:meth:`SeenDirections.all_round` is False: no turntable, and an
    azimuth gap wider than :data:`FULL_TURN_GAP`) support only the polar range of their own
    directions, widened by the margin.
    """
    if not 0 <= margin_deg <= 180:
        raise SettingsError(f"seen-directions margin must be within 0..180 degrees, got {margin_deg}")
    polar = record.polar_deg
    lo, hi = float(polar.min()), float(polar.max())
    if record.all_round():
        lo = lo if lo > 90 else 0.0
        hi = hi if hi < 90 else 180.0
    return max(0.0, lo - margin_deg), min(180.0, hi + margin_deg)


def seen_sphere(record: SeenDirections, sphere: ViewSphere, margin_deg: float = DEFAULT_SEEN_MARGIN) -> ViewSphere:
    """``sphere`` restricted to the polar range that the scans support (:func:`seen_polar_range`).

    A grid keeps its rings that lie in the range (their angles unchanged; the ring nearest to the
    range when none does); a Fibonacci sphere becomes the same lattice on the range's cap, with its
    number of views scaled by the cap's share of the original area.
    """
    lo, hi = seen_polar_range(record, margin_deg)
    lo, hi = max(lo, sphere.min_polar), min(hi, sphere.max_polar)
    if sphere.layout == LayoutName.GRID:
        rings = np.asarray(sphere.polars)
        inside = rings[(rings >= lo - 1e-9) & (rings <= hi + 1e-9)]
        if len(inside) == 0:
            inside = rings[[int(np.argmin(np.minimum(np.abs(rings - lo), np.abs(rings - hi))))]]
        return dataclasses.replace(sphere, min_polar=float(inside.min()), max_polar=float(inside.max()))
    if hi <= lo:
        lo = hi = min(max(lo, sphere.min_polar), sphere.max_polar)

    def zone(a: float, b: float) -> float:
        return math.cos(math.radians(a)) - math.cos(math.radians(b))

    whole = zone(sphere.min_polar, sphere.max_polar)
    share = zone(lo, hi) / whole if whole > 0 else 1.0
    return dataclasses.replace(sphere, min_polar=lo, max_polar=hi, n_views=max(1, round(sphere.n_views * share)))


def seen_note(path: Path, record: SeenDirections, full: ViewSphere, restricted: ViewSphere, margin_deg: float) -> str:
    """The line ``viewvote classify`` prints when it restricts the sphere."""
    polar = record.polar_deg
    return (
        f"{path}: the scans saw this model from polar {polar.min():.0f}-{polar.max():.0f} deg; classifying "
        f"{len(restricted)} of {len(full)} views (polar {restricted.min_polar:g}-{restricted.max_polar:g} deg, "
        f"margin {margin_deg:g} deg; --all-views classifies all)"
    )
