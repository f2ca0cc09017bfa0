"""The reconstruction's settings: what the table knows, how to register, filter and mesh.

:class:`RegistrationSettings` holds what :func:`~viewvote.scans.register.register_scans`
needs (the table's angles and axis when known, the voxel, the fitness threshold);
:class:`ReconstructSettings` extends it with the filtering and meshing options of
:func:`~viewvote.reconstruct.pipeline.reconstruct_scans`. Every field is declared with
:func:`viewvote.settings.setting`, so that the ``viewvote reconstruct`` options are derived from
these dataclasses (fields with ``cli=False`` are left to the Python API). Two fields have a CLI
flag of their own: ``turntable_step_deg`` is ``--turntable-step`` and ``poisson_depth`` is
``--depth``; ``turntable`` (default True) is the switch ``--no-turntable``, which sets it False.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import SettingsError
from ..scans.settings import RegistrationSettings
from ..settings import setting

METHODS = ("poisson", "ball-pivoting")
"""Surface methods: screened Poisson (trimmed), or ball pivoting (interpolates the points)."""

ORIENTATIONS = ("cameras", "tangent-plane")
"""Normal orientations: towards the camera that saw each point, or consistent over the tangent planes."""

DEFAULT_MAX_POINTS_PER_SCAN = 300_000
"""Scans with more points are voxel-downsampled first."""

MIN_POINTS = 100
"""The fewest points a scan (and the points that the scans confirm) may have."""

MESH_FORMATS = (".ply", ".obj", ".glb", ".stl", ".off")
"""File types a reconstructed mesh can be written as."""


@dataclass(frozen=True)
class ReconstructSettings(RegistrationSettings):
    """Every option of :func:`~viewvote.reconstruct.pipeline.reconstruct_scans` (registration included).

    Attributes
    ----------
    (those of :class:`RegistrationSettings`, then)
    max_points_per_scan : int
        Larger scans are voxel-downsampled first (with a note).
    statistical_k, statistical_std : int, float
        Per-scan statistical outlier removal: points whose mean distance to their ``k`` nearest
        neighbours is more than ``std`` standard deviations above the scan's mean are dropped.
    min_support : int or None
        Other scans that must confirm a point (None: 2, or 1 with fewer than 4 scans; 0 disables).
    consistency_radius : float or None
        How near a confirming point must be, metres (None: the registration voxel).
    fuse_voxel : float or None
        Voxel of the fused cloud, metres (None: the registration voxel).
    orient : {'cameras', 'tangent-plane'}
        Normal orientation.
    method : {'poisson', 'ball-pivoting'}
        Surface method.
    poisson_depth : int
        Poisson octree depth (2^depth cells across).
    density_quantile : float
        Poisson vertices below this density quantile are trimmed.
    trim_distance : float or None
        Poisson vertices farther than this from the fused points are trimmed, metres (None: 2 voxels).
    close_bottom : bool
        Close the unseen bottom on the table plane: the object's footprint (the lowest fused points
        projected onto the plane, filled) is added as points with downward normals before meshing
        (:func:`~viewvote.reconstruct.bottom.bottom_cap`).
    bottom_band : float or None
        Fused points up to this height above the table plane make the footprint, metres (None: 3 fused voxels).
    """

    max_points_per_scan: int = setting(DEFAULT_MAX_POINTS_PER_SCAN, "larger scans are voxel-downsampled first", ge=MIN_POINTS)
    statistical_k: int = setting(20, "neighbours of the per-scan statistical outlier filter", cli=False, ge=1)
    statistical_std: float = setting(2.5, "standard deviations of the per-scan statistical outlier filter", cli=False, gt=0)
    min_support: int | None = setting(
        None, "keep points confirmed by K other scans (default 2, or 1 with fewer than 4 scans; 0: keep all)", metavar="K", ge=0
    )
    consistency_radius: float | None = setting(
        None, "how near a confirming point must be, metres (default: the voxel)", cli=False, gt=0
    )
    fuse_voxel: float | None = setting(None, "voxel of the fused cloud, metres (default: the voxel)", cli=False, gt=0)
    orient: str = setting(
        "cameras", "normal orientation: towards each point's camera, or consistent over tangent planes", choices=ORIENTATIONS
    )
    method: str = setting("poisson", "surface method", choices=METHODS)
    poisson_depth: int = setting(8, "Poisson octree depth", flag="--depth", ge=1, le=12)
    density_quantile: float = setting(0.02, "Poisson vertices below this density quantile are trimmed", cli=False, ge=0, lt=1)
    trim_distance: float | None = setting(
        None, "Poisson vertices farther than this from the points are trimmed, metres (default: 2 voxels)", cli=False, gt=0
    )
    close_bottom: bool = setting(
        True, "close the unseen bottom on the table plane (fill the footprint before meshing); off: leave it open"
    )
    bottom_band: float | None = setting(
        None, "points this close to the table plane make the footprint, metres (default: 3 fused voxels)", cli=False, gt=0
    )


def as_reconstruct_settings(settings: object) -> ReconstructSettings:
    """``settings``, or the defaults for None; anything else (e.g. a step in degrees) raises :class:`SettingsError`."""
    if settings is None:
        return ReconstructSettings()
    if not isinstance(settings, ReconstructSettings):
        raise SettingsError(
            f"settings must be a ReconstructSettings, got {type(settings).__name__} {settings!r} "
            "(e.g. ReconstructSettings(turntable_step_deg=24))"
        )
    return settings
