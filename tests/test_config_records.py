"""Configuration records and public entry points refuse what they cannot use (issue 23: FitConfig accepted NaN, inf,
negative and fractional counts, thresholds outside 0..1 and strings, and fitted with them; library misuse raised bare
AttributeErrors). Every field is checked for type, finiteness and range, with the record and the field named."""

from __future__ import annotations

import math

import numpy as np
import pytest

import smplx_jax
from smplx_jax import FitConfig
from smplx_jax.fitting import QualityLimits
from smplx_jax.solvers import SolveSettings

BAD_FIT_CONFIGS = [
    ({"body_weight": math.nan}, ValueError, r"FitConfig\.body_weight: nan found, expected a finite number >= 0"),
    ({"hand_weight": math.inf}, ValueError, r"FitConfig\.hand_weight: inf"),
    ({"face_weight": -0.1}, ValueError, r"FitConfig\.face_weight: -0\.1"),
    ({"iterations": 2.5}, TypeError, r"FitConfig\.iterations: 2\.5 \(float\) found, expected a finite whole number"),
    ({"iterations": 0}, ValueError, r"FitConfig\.iterations: 0 found, expected a finite whole number >= 1"),
    ({"cg_iterations": -3}, ValueError, r"FitConfig\.cg_iterations"),
    ({"init_iterations": True}, TypeError, r"FitConfig\.init_iterations: True \(bool\)"),
    ({"body_confidence_threshold": 1.5}, ValueError, r"FitConfig\.body_confidence_threshold: 1\.5 found, .* in 0\.\.1"),
    ({"part_confidence_threshold": -0.2}, ValueError, r"FitConfig\.part_confidence_threshold"),
    ({"robust_scale_px": "10"}, TypeError, r"FitConfig\.robust_scale_px: '10' \(str\)"),
    ({"robust_scale_px": 0.0}, ValueError, r"FitConfig\.robust_scale_px: 0\.0"),
    ({"fit_hands": 1}, TypeError, r"FitConfig\.fit_hands: 1 \(int\) found, expected True or False"),
    ({"swap_repair": "yes"}, TypeError, r"FitConfig\.swap_repair"),
    ({"face_landmarks": 3}, TypeError, r"FitConfig\.face_landmarks: 3 \(int\) found, expected a string"),
    ({"smooth_joints_weight": -1.0}, ValueError, r"FitConfig\.smooth_joints_weight"),
    ({"body_keypoint_weights": (math.nan,) * 33}, ValueError, r"FitConfig\.body_keypoint_weights\[0\]: nan"),
    ({"body_keypoint_weights": "ones"}, TypeError, r"FitConfig\.body_keypoint_weights: 'ones' \(str\)"),
    ({"landmark_offset_landmarks": (11, 40)}, ValueError, r"FitConfig\.landmark_offset_landmarks\[1\]: 40"),
    ({"landmark_offset_landmarks": (11.5,)}, TypeError, r"FitConfig\.landmark_offset_landmarks\[0\]: 11\.5"),
    ({"window": 1}, ValueError, r"FitConfig\.window: 1"),
    ({"solver_rtol": 2.0}, ValueError, r"FitConfig\.solver_rtol: 2\.0"),
]


@pytest.mark.parametrize("changes, error, message", BAD_FIT_CONFIGS, ids=[str(c) for c, _, _ in BAD_FIT_CONFIGS])
def test_fit_config_refuses_bad_fields(changes, error, message):
    with pytest.raises(error, match=message):
        FitConfig(**changes)


def test_fit_config_accepts_numpy_scalars_and_ints_for_floats():
    config = FitConfig(body_weight=np.float32(2.0), iterations=np.int64(3), robust_scale_px=12)
    assert config.iterations == 3 and config.robust_scale_px == 12


@pytest.mark.parametrize("changes, error, message", [
    ({"left_out_poor": 1.5}, ValueError, r"QualityLimits\.left_out_poor: 1\.5 found, .* in 0\.\.1"),
    ({"betas_quantile": 1.0}, ValueError, r"QualityLimits\.betas_quantile"),
    ({"min_body_px": math.nan}, ValueError, r"QualityLimits\.min_body_px: nan"),
    ({"bone_height_m": (0.7, math.inf)}, ValueError, r"QualityLimits\.bone_height_m\[1\]: inf"),
    ({"other_subject_frames": 2.5}, TypeError, r"QualityLimits\.other_subject_frames: 2\.5"),
    ({"disagree_scale": "3"}, TypeError, r"QualityLimits\.disagree_scale: '3' \(str\)"),
])
def test_quality_limits_refuse_bad_fields(changes, error, message):
    with pytest.raises(error, match=message):
        QualityLimits(**changes)


@pytest.mark.parametrize("changes, error, message", [
    ({"iterations": 0}, ValueError, r"SolveSettings\.iterations: 0"),
    ({"cg_iterations": 1.5}, TypeError, r"SolveSettings\.cg_iterations: 1\.5"),
    ({"rtol": math.nan}, ValueError, r"SolveSettings\.rtol: nan"),
    ({"coupled_shared": -1}, ValueError, r"SolveSettings\.coupled_shared: -1"),
])
def test_solve_settings_refuse_bad_fields(changes, error, message):
    with pytest.raises(error, match=message):
        SolveSettings(**changes)
    assert SolveSettings(coupled_shared=None).coupled_shared is None


@pytest.fixture(scope="module")
def small():
    model = smplx_jax.load_model()
    from smplx_jax.evaluation import synthetic_sequence

    sequence = synthetic_sequence(model, num_cameras=2, num_frames=2, seed=0)
    return model, sequence.cameras, sequence.keypoints


@pytest.mark.parametrize("entry", ["fit", "prepare"])
def test_fit_and_prepare_name_a_misused_argument(small, entry):
    model, cameras, keypoints = small
    function = getattr(smplx_jax, entry)
    cases = [((model, cameras, {"body": 1}), r"argument 'keypoints' is a dict, expected smplx_jax\.Keypoints"),
             ((cameras, model, keypoints), r"argument 'model' is a Cameras, expected smplx_jax\.load_model\(\)"),
             ((None, cameras, keypoints), r"argument 'model' is a NoneType"),
             ((model, cameras, keypoints, {"iterations": 3}), r"argument 'config' is a dict, expected "
                                                               r"smplx_jax\.FitConfig or None")]
    for arguments, message in cases:
        with pytest.raises(TypeError, match=rf"{entry}\(\): {message}"):
            function(*arguments)
