"""Pictures: a headless NumPy/OpenCV mesh rasteriser for overlays, keypoint markers, labels and view grids, and
MediaPipe Holistic detections drawn for a person to check.

Imports the model, cameras and landmarks floors only; it reads no files (callers pass images).
"""

from smplx_jax.viz._detections import draw_holistic, render_detections
from smplx_jax.viz._render import (
    Fragments,
    draw_keypoints,
    project_vertices,
    put_label,
    rasterize,
    render_mesh,
    render_overlay,
    tile_views,
)

__all__ = [
    "Fragments",
    "draw_holistic",
    "draw_keypoints",
    "project_vertices",
    "put_label",
    "rasterize",
    "render_detections",
    "render_mesh",
    "render_overlay",
    "tile_views",
]
