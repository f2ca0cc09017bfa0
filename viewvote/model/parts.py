"""The mesh part: one triangle mesh with one material, the unit a model is made of and rendered in."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass
class MeshPart:
    """One triangle mesh with a single material.

    Attributes
    ----------
    vertices : (V, 3) float32
        Positions, normalised model units.
    normals : (V, 3) float32
        Unit vertex normals.
    faces : (F, 3) uint32
        Vertex indices of the triangles.
    uv : (V, 2) float32 or None
        Texture coordinates, origin at the image's bottom-left (OBJ convention).
    texture : (H, W, 3 or 4) uint8 or None
        The diffuse texture image, rows top to bottom.
    vertex_colors : (V, 4) uint8 or None
        Per-vertex RGBA colours (e.g. from a PLY).
    base_color : (4,) float32
        Material colour in [0, 1], multiplied with the texture or used alone.
    name : str
        Geometry name in the source file.
    """

    vertices: NDArray[np.float32]
    normals: NDArray[np.float32]
    faces: NDArray[np.uint32]
    uv: NDArray[np.float32] | None = None
    texture: NDArray[np.uint8] | None = None
    vertex_colors: NDArray[np.uint8] | None = None
    base_color: NDArray[np.float32] = field(default_factory=lambda: np.ones(4, np.float32))
    name: str = ""
