"""Calibrated pinhole cameras with OpenCV's lens distortion: projection, undistortion and triangulation.

Imports nothing else of smplx_jax.
"""

from smplx_jax.cameras._cameras import NUM_DISTORTION, Cameras, project, project_jit, project_np, undistort_points
from smplx_jax.cameras._triangulate import Triangulation, triangulate, triangulate_leave_one_out

__all__ = [
    "NUM_DISTORTION",
    "Cameras",
    "Triangulation",
    "project",
    "project_jit",
    "project_np",
    "triangulate",
    "triangulate_leave_one_out",
    "undistort_points",
]
