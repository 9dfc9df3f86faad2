"""The SMPL-X body model: loading, parameters, the forward pass and its keypoint-path Jacobians.

The bottom floor: it imports nothing else of smplx_jax. ``tables`` holds SMPL-X's index tables (joint names and
counts, the kinematic tree), with their sources.
"""

from smplx_jax.model import _tables as tables
from smplx_jax.model._jacobian import (ancestors_inclusive, pose_points_jacobian, pose_points_levers, right_jacobian,
                                       rotation_jacobian)
from smplx_jax.model._lbs import (
    BodyOutput,
    KeypointOutput,
    PointModel,
    forward,
    forward_keypoints,
    full_pose,
    pose_points,
    select_points,
)
from smplx_jax.model._measure import (MEASUREMENTS, BodyMeasurements, ShapeAssessment, assess_shape,
                                      body_measurements, girth_sensitivity, shaped_rest)
from smplx_jax.model._model import GENDERS, SMPLXModel, bundled_model_path, check_gender, load_model
from smplx_jax.model._params import FIELDS, BodyParams
from smplx_jax.model._rotation import matrix_to_axis_angle, rodrigues

__all__ = [
    "ancestors_inclusive",
    "assess_shape",
    "body_measurements",
    "BodyMeasurements",
    "FIELDS",
    "girth_sensitivity",
    "MEASUREMENTS",
    "ShapeAssessment",
    "shaped_rest",
    "BodyOutput",
    "BodyParams",
    "GENDERS",
    "KeypointOutput",
    "PointModel",
    "SMPLXModel",
    "bundled_model_path",
    "check_gender",
    "forward",
    "forward_keypoints",
    "full_pose",
    "load_model",
    "matrix_to_axis_angle",
    "pose_points",
    "pose_points_jacobian",
    "pose_points_levers",
    "right_jacobian",
    "rodrigues",
    "rotation_jacobian",
    "select_points",
    "tables",
]
