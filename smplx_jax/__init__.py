"""smplx-jax: multi-view video to SMPL-X bodies, with a pure-JAX SMPL-X model and a fast Levenberg-Marquardt fitter."""

from smplx_jax._lbs import (
    BodyOutput,
    KeypointOutput,
    PointModel,
    forward,
    forward_keypoints,
    pose_points,
    select_points,
)
from smplx_jax._model import SMPLXModel, load_model
from smplx_jax._params import BodyParams
from smplx_jax._rotation import matrix_to_axis_angle, rodrigues

__version__ = "0.1.0"

__all__ = [
    "BodyOutput",
    "BodyParams",
    "KeypointOutput",
    "PointModel",
    "SMPLXModel",
    "forward",
    "forward_keypoints",
    "load_model",
    "matrix_to_axis_angle",
    "pose_points",
    "rodrigues",
    "select_points",
]
