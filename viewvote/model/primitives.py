"""Primitive shapes as triangle meshes: the boxes, cylinders, spheres, capsules and ellipsoids of URDF and MJCF.

One tessellation and one shading rule for both description formats: every shape is centred on
the origin, round ones along Z, in the caller's units; normals are split at edges sharper than
:data:`SHARP_EDGE` (a box's faces stay flat, a cylinder's rims sharp) and smooth elsewhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import trimesh

SPHERE_SUBDIVISIONS = 3
"""Subdivisions of the icosphere of a sphere or ellipsoid (1280 triangles)."""
ROUND_SECTIONS = 48
"""Sides of a cylinder's or capsule's triangle mesh."""
SHARP_EDGE = math.radians(30)
"""Normals are split at edges sharper than this."""


def _shaded(shape: trimesh.Trimesh) -> trimesh.Trimesh:
    import trimesh

    return trimesh.graph.smooth_shade(shape, angle=SHARP_EDGE, facet_minarea=None)


def box(extents: Iterable[float]) -> trimesh.Trimesh:
    """A box of full side lengths ``extents`` (3,)."""
    import trimesh

    return _shaded(trimesh.creation.box(extents=[float(e) for e in extents]))


def sphere(radius: float) -> trimesh.Trimesh:
    """A sphere of ``radius`` (an icosphere, smooth)."""
    import trimesh

    return trimesh.creation.icosphere(subdivisions=SPHERE_SUBDIVISIONS, radius=float(radius))


def ellipsoid(radii: Iterable[float]) -> trimesh.Trimesh:
    """An ellipsoid of semi-axes ``radii`` (3,) along X, Y, Z."""
    shape = sphere(1.0)
    shape.vertices = shape.vertices * [float(r) for r in radii]
    return shape


def cylinder(radius: float, length: float) -> trimesh.Trimesh:
    """A cylinder along Z of full ``length``."""
    import trimesh

    return _shaded(trimesh.creation.cylinder(radius=float(radius), height=float(length), sections=ROUND_SECTIONS))


def capsule(radius: float, length: float) -> trimesh.Trimesh:
    """A capsule along Z whose cylinder part has full ``length`` (the caps add ``radius`` at each end)."""
    import trimesh

    return _shaded(trimesh.creation.capsule(height=float(length), radius=float(radius), count=[ROUND_SECTIONS, ROUND_SECTIONS]))
