"""smplx-jax: multi-view video to SMPL-X bodies, with a pure-JAX SMPL-X model and a fast Levenberg-Marquardt fitter."""

from smplx_jax._cameras import Cameras, project, undistort_points
from smplx_jax._config import FitConfig
from smplx_jax._fit import FitProblem, FitResult, fit, prepare
from smplx_jax._lbs import (
    BodyOutput,
    KeypointOutput,
    PointModel,
    forward,
    forward_keypoints,
    pose_points,
    select_points,
)
from smplx_jax._mediapipe import mediapipe_keypoints, mediapipe_vertex_ids
from smplx_jax._model import SMPLXModel, load_model
from smplx_jax._params import BodyParams
from smplx_jax._rotation import matrix_to_axis_angle, rodrigues
from smplx_jax._triangulate import Triangulation, triangulate

__version__ = "0.1.0"

__all__ = [
    "BodyOutput",
    "BodyParams",
    "Cameras",
    "FitConfig",
    "FitProblem",
    "FitResult",
    "KeypointOutput",
    "PointModel",
    "SMPLXModel",
    "Triangulation",
    "fit",
    "forward",
    "forward_keypoints",
    "load_model",
    "matrix_to_axis_angle",
    "mediapipe_keypoints",
    "mediapipe_vertex_ids",
    "pose_points",
    "prepare",
    "project",
    "rodrigues",
    "select_points",
    "triangulate",
    "undistort_points",
]
