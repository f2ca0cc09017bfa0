"""The 3D preview's file: a model as GLB bytes (trimesh), for the page's three.js view.

trimesh (with scipy, 0.9 s and some 50 MB) is imported when a GLB is built: in the app's helper
processes (:mod:`viewvote.app.offload`), never in the server, which imports this module.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from PIL import Image

from ..model.model3d import MeshPart, Model3D

if TYPE_CHECKING:
    import trimesh

PREVIEW_MAX_POINTS = 300_000
"""A cloud larger than this (points) is sampled down for the preview."""


def model_glb(model: Model3D) -> bytes:
    """The normalised model as GLB bytes (meshes with textures or colours; clouds as points)."""
    import trimesh

    scene = trimesh.Scene()
    for i, part in enumerate(model.parts):
        scene.add_geometry(_part_mesh(part), node_name=f"part{i}")
    for i, cloud in enumerate(model.clouds):
        points, colors = cloud.points, cloud.colors
        if len(points) > PREVIEW_MAX_POINTS:
            keep = np.random.default_rng(0).choice(len(points), PREVIEW_MAX_POINTS, replace=False)
            points, colors = points[keep], None if colors is None else colors[keep]
        scene.add_geometry(trimesh.PointCloud(points, colors=colors), node_name=f"cloud{i}")
    return scene.export(file_type="glb")


def _part_mesh(part: MeshPart) -> trimesh.Trimesh:
    """One mesh part with its texture, vertex colours or material colour."""
    import trimesh

    visual: trimesh.visual.TextureVisuals | trimesh.visual.ColorVisuals
    color = np.clip(np.asarray(part.base_color) * 255, 0, 255).astype(np.uint8)
    material = trimesh.visual.material.PBRMaterial(baseColorFactor=color, metallicFactor=0.0, roughnessFactor=1.0)
    if part.texture is not None and part.uv is not None:
        material.baseColorTexture = Image.fromarray(part.texture)
        visual = trimesh.visual.TextureVisuals(uv=part.uv, material=material)
    elif part.vertex_colors is not None:
        visual = trimesh.visual.ColorVisuals(vertex_colors=part.vertex_colors)
    else:
        visual = trimesh.visual.TextureVisuals(material=material)
    return trimesh.Trimesh(part.vertices, part.faces, vertex_normals=part.normals, visual=visual, process=False)
