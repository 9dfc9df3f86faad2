"""smplx-jax: multi-view video to SMPL-X bodies, with a pure-JAX SMPL-X model and a fast Levenberg-Marquardt fitter.

The package is built in floors, subpackages with short public ``__init__`` lists, each importing only floors below
it: ``model`` (the body model, imports nothing of ours), ``cameras``, ``landmarks`` (MediaPipe Holistic's layout and
maps), ``solvers`` (imports nothing of ours), the fit, then ``io``, ``detect``, ``evaluation``, ``viz``, and ``cli`` on
top; ``tests/test_layers.py`` checks the arrows. The names below are the everyday API, re-exported from the floors.
"""

from smplx_jax.fitting import FitConfig, FitProblem, FitResult, fit, prepare
from smplx_jax.cameras import Cameras, Triangulation, project, triangulate, undistort_points
from smplx_jax.landmarks import mediapipe_keypoints, mediapipe_vertex_ids
from smplx_jax.model import (
    BodyOutput,
    BodyParams,
    KeypointOutput,
    PointModel,
    SMPLXModel,
    forward,
    forward_keypoints,
    load_model,
    matrix_to_axis_angle,
    pose_points,
    rodrigues,
    select_points,
)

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
