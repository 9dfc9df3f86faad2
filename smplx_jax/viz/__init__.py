"""Pictures: a headless NumPy/OpenCV mesh rasteriser for overlays, keypoint markers, labels and view grids, the
overlay frames drawn in parallel, an H.264 video writer, plots of a fit, the interactive 3D viewer (viser), and
MediaPipe Holistic detections drawn for a person to check.

Imports the model, cameras and landmarks floors only; it reads no input files (callers pass images and arrays).
"""

from smplx_jax.viz._detections import draw_holistic, render_detections
from smplx_jax.viz._overlay import (
    OverlayFrame,
    OverlayStyle,
    draw_overlay,
    draw_overlays,
    grid_columns,
    scaled_intrinsics,
)
from smplx_jax.viz._plots import StageCost, plot_fit_report, plot_joint_errors
from smplx_jax.viz._render import (
    Fragments,
    Light,
    draw_keypoints,
    lambert_intensity,
    noise_background,
    project_vertices,
    put_label,
    rasterize,
    render_mesh,
    render_overlay,
    tile_views,
)
from smplx_jax.viz._video import VideoWriter, video_codec
from smplx_jax.viz._viewer import FitViewer, ViewerScene, detection_rays, start_viewer

__all__ = [
    "FitViewer",
    "Fragments",
    "Light",
    "OverlayFrame",
    "OverlayStyle",
    "StageCost",
    "VideoWriter",
    "ViewerScene",
    "detection_rays",
    "draw_holistic",
    "draw_keypoints",
    "draw_overlay",
    "draw_overlays",
    "grid_columns",
    "lambert_intensity",
    "noise_background",
    "plot_fit_report",
    "plot_joint_errors",
    "project_vertices",
    "put_label",
    "rasterize",
    "render_detections",
    "render_mesh",
    "render_overlay",
    "scaled_intrinsics",
    "start_viewer",
    "tile_views",
    "video_codec",
]
