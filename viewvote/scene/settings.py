"""The scene labelling's settings: how the support is found, the objects segmented and classified.

:class:`SceneSettings` declares every field with :func:`viewvote.settings.setting`, so that the
``viewvote scene`` options are derived from it (fields with ``cli=False`` are left to the Python
API and have options of their own where the CLI needs them: ``--network``, ``--vocabulary``).
Every default of the scene package is defined here, once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Self

from ..aggregate.votes import AGGREGATIONS
from ..errors import SettingsError
from ..model.pointcloud import DEFAULT_MAX_POINTS
from ..render import RenderSettings
from ..settings import (
    DEFAULT_AGGREGATION,
    DEFAULT_NETWORK,
    DEFAULT_RUNTIME,
    RUNTIMES,
    as_floats,
    check_options,
    replace_fields,
    setting,
)
from ..views import ViewSphere

SUPPORTS = ("auto", "table", "bin")
"""What the objects stand on: found automatically (a bin when walls stand on the floor plane), a table, a bin."""


@dataclass(frozen=True)
class SceneSettings:
    """Every option of :func:`~viewvote.scene.label.label_scene`.

    Lengths are metres in the scene's units (``unit`` metres per file unit); angles degrees.

    Attributes
    ----------
    support : {'auto', 'table', 'bin'}
        The support to look for; 'auto' takes a bin when walls are found standing on the floor plane.
    plane_distance : float
        RANSAC inlier distance of the support plane, metres: about 5 x the scanner's depth noise (the
        default suits 0.5 mm), below the lowest surface of a flat object (a pan's floor stands 4 mm high).
    ransac_iterations : int
        RANSAC iterations of each plane fit.
    min_support_share : float
        The support plane must hold at least this share of the points.
    min_inside_share : float
        At least this share of the other points must stand within the outline of the support's
        points (their convex hull seen along the normal): a plane through an object is no support.
    wall_angle : float
        A bin wall's normal may be this far from perpendicular to the floor's, degrees.
    wall_min_share : float
        A bin wall holds at least this share of the points.
    wall_min_length : float
        A bin wall spans at least this share of the floor's extent along it.
    min_height : float
        Points less than this above the support (or inside a wall's band) are the support's, metres.
    cluster_eps : float or None
        DBSCAN neighbourhood, metres (None: 4 x the median point spacing, at least 8 mm).
    cluster_min_points : int
        DBSCAN core points' neighbours.
    min_points : int
        Smaller clusters are noise, not objects.
    attach : float
        Points above the support in no object (DBSCAN noise, small clusters) join the nearest object
        within ``attach x cluster_eps``; 0 leaves them noise.
    merge_overlap : float
        Clusters whose footprints (seen from above the support) overlap by this share of the smaller
        are one object (an object cut in two by an occlusion).
    split : bool
        Split clusters of touching objects at narrow necks of their footprint.
    split_threshold : float
        A neck splits when its split score is at least this (0..1): the larger of ``1 - neck / width``
        and the height step ``1 - lower top / higher top`` (:func:`~viewvote.scene.segment.split_score`).
    grid : float or None
        Cell of the footprint images, metres (None: the median point spacing, at least 2 mm).
    min_object_radius : float
        An object's footprint holds a disc of at least this radius, metres (smaller peaks of the
        footprint's distance map do not start an object).
    networks : tuple of str
        Networks that classify every object (several: their mean probability answers, 'mean').
    aggregation : str
        The aggregation whose answer is an object's label.
    vocabulary : tuple of str or None
        The classes that may be in the scene (names as ``--target`` takes them); the votes are
        restricted to them. None: every class of the network.
    azimuth_step, polar_step, max_polar : float
        The view sphere of each object (degrees; default the hemisphere above the support, 12 x 4 views).
    size : int or None
        Render size, pixels (None: the network's input size).
    top_k : int
        Classes listed per object.
    max_points : int
        Larger scenes are voxel-downsampled first (with a note).
    unit : float
        Metres per file unit of the scene.
    mesh_points : int
        Points sampled over the surface of a scene given as a mesh.
    runtime : str
        Inference runtime.
    batch_size : int
        Views per render batch and forward pass.
    seed : int
        Seed of the RANSAC fits and of the spacing estimate.
    """

    support: str = setting("auto", "the support: a table, a bin (floor and walls), or found automatically", choices=SUPPORTS)
    plane_distance: float = setting(
        0.0025, "support plane inlier distance, metres (about 5 x the depth noise)", metavar="M", gt=0
    )
    ransac_iterations: int = setting(1000, "RANSAC iterations per plane", cli=False, ge=10)
    min_support_share: float = setting(0.05, "the support plane holds at least this share of the points", cli=False, gt=0, lt=1)
    min_inside_share: float = setting(
        0.6, "this share of the other points stands within the support's outline (seen from above)", cli=False, ge=0, le=1
    )
    wall_angle: float = setting(12.0, "a bin wall's tilt from vertical may be this, degrees", cli=False, ge=0, lt=45)
    wall_min_share: float = setting(0.02, "a bin wall holds at least this share of the points", cli=False, gt=0, lt=1)
    wall_min_length: float = setting(0.6, "a bin wall spans this share of the floor's extent", cli=False, gt=0, le=1)
    min_height: float = setting(0.003, "points closer to the support than this are the support's, metres", metavar="M", ge=0)
    cluster_eps: float | None = setting(
        None, "DBSCAN neighbourhood, metres (default: 4 x the point spacing, >= 8 mm)", metavar="M", gt=0
    )
    cluster_min_points: int = setting(8, "DBSCAN: neighbours of a core point", cli=False, ge=1)
    min_points: int = setting(150, "smaller clusters are noise, not objects", ge=1)
    attach: float = setting(2.0, "noise points within this many DBSCAN neighbourhoods of an object join it", cli=False, ge=0)
    merge_overlap: float = setting(0.3, "clusters whose footprints overlap this much are one object", cli=False, ge=0, le=1)
    split: bool = setting(True, "split touching objects at narrow necks of their footprint; off: one object per cluster")
    split_threshold: float = setting(0.45, "split where the split score (neck or height step) is at least this", ge=0, le=1)
    grid: float | None = setting(None, "footprint cell, metres (default: the point spacing, >= 2 mm)", cli=False, gt=0)
    min_object_radius: float = setting(0.012, "an object's footprint holds a disc of this radius, metres", cli=False, gt=0)
    networks: tuple[str, ...] = setting((DEFAULT_NETWORK,), "networks that classify each object", cli=False)
    aggregation: str = setting(DEFAULT_AGGREGATION, "the aggregation that labels each object", choices=tuple(AGGREGATIONS))
    vocabulary: tuple[str, ...] | None = setting(None, "the classes that may be in the scene", cli=False)
    azimuth_step: float = setting(30.0, "degrees between the azimuths of each object's views", metavar="DEG", gt=0, le=360)
    polar_step: float = setting(30.0, "degrees between the polar rings of each object's views", metavar="DEG", gt=0, le=90)
    max_polar: float = setting(
        90.0, "largest polar angle of each object's views (90: the hemisphere)", metavar="DEG", ge=0, le=180
    )
    size: int | None = setting(None, "render size, pixels (default: the network's input size)", metavar="PX", ge=8, le=4096)
    top_k: int = setting(5, "classes listed per object", ge=1, le=1000)
    max_points: int = setting(DEFAULT_MAX_POINTS, "larger scenes are voxel-downsampled first", ge=1000)
    unit: float = setting(1.0, "metres per file unit of the scene", gt=0)
    mesh_points: int = setting(300_000, "points sampled over a mesh scene", cli=False, ge=1000)
    runtime: str = setting(DEFAULT_RUNTIME, "inference runtime", choices=RUNTIMES)
    batch_size: int = setting(48, "views per batch", cli=False, ge=1)
    seed: int = setting(0, "seed of the RANSAC fits", cli=False)

    def __post_init__(self) -> None:
        as_floats(self)
        check_options(self)
        object.__setattr__(self, "networks", tuple(str(n) for n in self.networks))
        if not self.networks:
            raise SettingsError("SceneSettings.networks must name at least one network")
        if self.vocabulary is not None:
            words = tuple(w.strip() for w in self.vocabulary if w.strip())
            if not words:
                raise SettingsError("SceneSettings.vocabulary must name at least one class (or be None)")
            object.__setattr__(self, "vocabulary", words)

    def view_sphere(self) -> ViewSphere:
        """The views of each object: ``azimuth_step`` x ``polar_step`` up to ``max_polar`` (the hemisphere)."""
        return ViewSphere(azimuth_step=self.azimuth_step, polar_step=self.polar_step, max_polar=self.max_polar)

    def render_settings(self) -> RenderSettings:
        """Each object's render settings (default rendering, ``size``)."""
        return RenderSettings(size=self.size)

    def with_changes(self, **changes: Any) -> Self:
        """A copy with some fields changed (unknown names raise :class:`SettingsError`)."""
        return replace_fields(self, **changes)

    def to_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["networks"] = list(self.networks)
        d["vocabulary"] = None if self.vocabulary is None else list(self.vocabulary)
        return d
