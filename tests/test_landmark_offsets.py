"""Landmark self-calibration (MoSh-style): offsets of the body landmarks in their joints' frames, learnt with the
betas in the joint solve, and reused for another sequence of the same person (`--landmarks-from`)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.cameras import project_np
from smplx_jax.evaluation import synthetic_sequence
from smplx_jax.landmarks import Keypoints, attachment_joints, keypoint_map

HIPS = (23, 24)
HIP_OFFSET_M = np.array([0.0, 0.06, 0.0])
"""MediaPipe's hip landmarks sit higher than the model's hip points (issue 12): 6 cm along the hip joint's y."""
MIN_ALONG_M = 0.02
"""The learnt hip offsets point the way the detections moved, by at least a third of it (pose and shape explain the
rest: a hip landmark higher is partly a pelvis turned or a body taller)."""
OTHERS_TOL_M = 0.025
"""The other landmarks, which were not moved, stay within this (the shoulders take up to 1.6 cm of the change)."""
HELD_OUT_PX = 3.0
NUM_CAMERAS, NUM_FRAMES = 4, 10
FIT_VIEWS = ["cam01", "cam02", "cam03"]
HELD_OUT = "cam04"
CONFIG = smplx_jax.FitConfig(fit_hands=False, fit_face=False, landmark_offset_prior_weight=100.0)
"""A tenth of the default prior weight: ten frames carry a tenth of the evidence of the 100 it was chosen on."""


@pytest.fixture(scope="module")
def model():
    return smplx_jax.load_model(dtype=jnp.float64)


@pytest.fixture(scope="module")
def displaced(model):
    """A clean synthetic sequence whose hip detections sit HIP_OFFSET_M away from the model's hips, in the hip joints'
    frames (what MediaPipe does to a real person): (sequence, keypoints)."""
    seq = synthetic_sequence(model, num_cameras=NUM_CAMERAS, num_frames=NUM_FRAMES, noise_px=0.5, outlier_rate=0.0,
                             hand_dropout=0.0, swap_view=None, seed=3)
    rotations = np.asarray(smplx_jax.forward(model, seq.params).transforms)[..., :3, :3]  # (F, 55, 3, 3)
    joints = attachment_joints(model, keypoint_map(model))
    body = np.array(seq.keypoints.body, np.float64)
    points = np.array(seq.mediapipe_3d["body"], np.float64)
    for landmark in HIPS:
        points[:, landmark] += rotations[:, joints[landmark]] @ HIP_OFFSET_M
    pixels, _ = project_np(seq.cameras, points[:, list(HIPS)])  # (F, C, 2, 2)
    body[:, :, list(HIPS), :2] = np.moveaxis(pixels, 1, 0)
    keypoints = Keypoints(seq.keypoints.camera_names, seq.keypoints.fps, seq.keypoints.image_size, body,
                          seq.keypoints.left_hand, seq.keypoints.right_hand, seq.keypoints.face)
    return seq, keypoints


def fit_views(model, displaced, config, **options):
    seq, keypoints = displaced
    return smplx_jax.fit(model, seq.cameras.select(FIT_VIEWS), keypoints.select_cameras(FIT_VIEWS), config, **options)


def held_out_hip_error(result, displaced) -> float:
    """Median pixel distance in the view left out of the fit between the fitted hip landmarks and the detections."""
    seq, keypoints = displaced
    pixels, _ = project_np(seq.cameras.select([HELD_OUT]), result.landmarks[:, list(HIPS)])  # (F, 1, 2, 2)
    detected = keypoints.select_cameras([HELD_OUT]).body[0][:, list(HIPS), :2]
    return float(np.median(np.linalg.norm(pixels[:, 0] - detected, axis=-1)))


@pytest.fixture(scope="module")
def learnt(model, displaced):
    return fit_views(model, displaced, CONFIG)


def test_offsets_follow_the_displaced_landmarks(learnt):
    offsets = learnt.landmark_offsets
    assert offsets.shape == (33, 3)
    unit = HIP_OFFSET_M / np.linalg.norm(HIP_OFFSET_M)
    for landmark in HIPS:
        assert offsets[landmark] @ unit > MIN_ALONG_M, (landmark, offsets[landmark])
    others = [k for k in range(11, 33) if k not in HIPS and np.isfinite(offsets[k]).all()]
    assert others, "no other body landmark carries an offset"
    assert np.max(np.linalg.norm(offsets[others], axis=-1)) < OTHERS_TOL_M


def test_learnt_landmarks_predict_a_held_out_view(model, learnt, displaced):
    """The fitted landmarks (with the offsets) land on the hips in a view the fit never saw; the same fit without
    offsets misses them by more."""
    with_offsets = held_out_hip_error(learnt, displaced)
    plain = fit_views(model, displaced, dataclasses.replace(CONFIG, landmark_offsets=False))
    assert np.isnan(plain.landmark_offsets).all()
    without = held_out_hip_error(plain, displaced)
    assert with_offsets < HELD_OUT_PX, with_offsets
    assert with_offsets < 0.5 * without, (with_offsets, without)


def test_reused_offsets_stay_fixed(model, displaced, learnt):
    """`fit(..., landmark_offsets=...)` keeps the given offsets and predicts the held-out hips as well."""
    reused = fit_views(model, displaced, CONFIG, landmark_offsets=learnt.landmark_offsets)
    given = np.isfinite(learnt.landmark_offsets).all(-1)
    np.testing.assert_allclose(reused.landmark_offsets[given], learnt.landmark_offsets[given], atol=1e-12)
    assert held_out_hip_error(reused, displaced) < HELD_OUT_PX


def test_offsets_of_the_wrong_shape_are_refused(model, displaced):
    seq, keypoints = displaced
    with pytest.raises(ValueError, match=r"landmark offsets: shape \(3, 3\), expected \(33, 3\)"):
        smplx_jax.prepare(model, seq.cameras, keypoints, CONFIG, landmark_offsets=np.zeros((3, 3)))


def test_the_offsets_prior_can_be_centred_on_the_detector_gap(model, displaced):
    """FitConfig.landmark_offset_prior 'detector': the offsets start at, and are pulled toward, the bundled model's
    measured detector gap (the prior's residual is zero there), 'zero' at the model map; the data file is well
    formed and its hips sit forward of the map, as MediaPipe puts them."""
    from smplx_jax.landmarks import detector_gap

    seq, keypoints = displaced
    gap = detector_gap(model)
    assert gap is not None and gap.shape == (33, 3) and np.all(np.isfinite(gap))
    assert np.all(gap[list(HIPS), 2] > 0.01), "the hips' gap is forward (z) of the model's map"
    centred = smplx_jax.prepare(model, seq.cameras, keypoints, dataclasses.replace(CONFIG, landmark_offset_prior="detector"))
    plain = smplx_jax.prepare(model, seq.cameras, keypoints, CONFIG)
    np.testing.assert_allclose(centred.offsets, gap[centred.offset_landmarks])
    np.testing.assert_array_equal(plain.offsets, 0.0)
    joint = centred.stage("joint")
    for problem in (centred, plain):
        prior = problem.constants(joint, problem.shared_start)["shape_prior"]
        num_betas = model.num_betas
        residual = np.sqrt(np.asarray(prior["weight"])) * (problem.shared_start - np.asarray(prior["mean"]))
        np.testing.assert_allclose(residual[num_betas:], 0.0, atol=1e-12, err_msg="offsets start at the prior's centre")
        np.testing.assert_allclose(np.asarray(prior["mean"])[num_betas:], problem.offsets.ravel())
    with pytest.raises(ValueError, match=r"landmark_offset_prior: 'mean', expected 'zero' or 'detector'"):
        dataclasses.replace(CONFIG, landmark_offset_prior="mean")
