"""Rendering: the moderngl renderer, its settings and contact sheets."""

from ..model.photos import encode_png, write_png
from .images import contact_sheet, save_views, view_filename
from .renderer import (
    LIGHTS,
    PROJECTIONS,
    RenderBatch,
    Renderer,
    RenderSettings,
    camera_distance,
    linear_depth,
    projection_matrix,
    render_views,
    silhouette_box,
)

__all__ = [
    "LIGHTS",
    "PROJECTIONS",
    "RenderBatch",
    "RenderSettings",
    "Renderer",
    "camera_distance",
    "contact_sheet",
    "encode_png",
    "linear_depth",
    "projection_matrix",
    "render_views",
    "save_views",
    "silhouette_box",
    "view_filename",
    "write_png",
]
