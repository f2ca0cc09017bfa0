"""Rendering: the moderngl renderer, its settings and contact sheets."""

from .renderer import (LIGHTS, PROJECTIONS, RenderBatch, Renderer, RenderSettings, camera_distance, contact_sheet,
                       linear_depth, projection_matrix, render_views, silhouette_box)

__all__ = ["LIGHTS", "PROJECTIONS", "RenderBatch", "RenderSettings", "Renderer", "camera_distance", "contact_sheet",
           "linear_depth", "projection_matrix", "render_views", "silhouette_box"]
