"""Evaluation: accuracy metrics against ground truth, and synthetic sequences with known truth to measure them on.

Imports the model, cameras, landmarks and io floors only. ``keypoints_np`` is an independent NumPy forward pass
(float64) that the synthetic data are built with, so that tests do not compare the JAX model with itself.
"""

from smplx_jax.evaluation._metrics import (
    JOINT_GROUPS,
    acceleration_error,
    evaluate,
    format_table,
    mpjpe,
    pa_mpjpe,
    procrustes_align,
    pve,
)
from smplx_jax.evaluation._numpy_forward import keypoints_np
from smplx_jax.evaluation._synthetic import SyntheticSequence, ring_cameras, save_ground_truth, synthetic_sequence
from smplx_jax.evaluation._synthetic_motion import synthetic_motion
from smplx_jax.evaluation._units import BODY_EXTENT_RANGE_M, UNIT_SCALE, body_extent, check_finite, ground_truth_in_metres

__all__ = [
    "BODY_EXTENT_RANGE_M",
    "JOINT_GROUPS",
    "SyntheticSequence",
    "UNIT_SCALE",
    "acceleration_error",
    "body_extent",
    "check_finite",
    "evaluate",
    "format_table",
    "ground_truth_in_metres",
    "keypoints_np",
    "mpjpe",
    "pa_mpjpe",
    "procrustes_align",
    "pve",
    "ring_cameras",
    "save_ground_truth",
    "synthetic_motion",
    "synthetic_sequence",
]
