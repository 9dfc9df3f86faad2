"""Views that follow someone else: detect_other_subject and the fit leaving those view-frames out."""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax.cameras import project_np
from smplx_jax.evaluation import synthetic_sequence
from smplx_jax.fitting._start import detect_other_subject
from smplx_jax.io import load_cameras, load_keypoints
from smplx_jax.io._matching import rescale_cameras
from smplx_jax.landmarks import Keypoints

BYSTANDER_VIEW, BYSTANDER_FRAMES = 2, range(4, 12)
BYSTANDER_SHIFT_M = np.array([1.2, 0.4, 0.0])
"""Someone else, standing 1.3 m from the subject, followed by one view for eight frames."""
DATA = Path(__file__).parent / "data" / "pose2sim_demo"


@pytest.fixture(scope="module")
def model():
    return smplx_jax.load_model(dtype=jnp.float64)


@pytest.fixture(scope="module")
def followed(model):
    """(sequence, body (C, F, 33, 3)) with BYSTANDER_VIEW following a bystander in BYSTANDER_FRAMES."""
    seq = synthetic_sequence(model, num_cameras=4, num_frames=16, noise_px=1.0, outlier_rate=0.0, swap_view=None,
                             seed=5)
    body = np.array(seq.keypoints.body, np.float64)
    frames = list(BYSTANDER_FRAMES)
    other = np.nan_to_num(seq.mediapipe_3d["body"][frames]) + BYSTANDER_SHIFT_M
    pixels, _ = project_np(seq.cameras.select([seq.cameras.names[BYSTANDER_VIEW]]), other)  # (8, 1, 33, 2)
    body[BYSTANDER_VIEW, frames, :, :2] = pixels[:, 0]
    return seq, body


def test_the_view_following_someone_else_is_left_out_there(followed):
    seq, body = followed
    rejected = detect_other_subject(seq.cameras, body)
    expected = np.zeros_like(rejected)
    expected[BYSTANDER_VIEW, list(BYSTANDER_FRAMES)] = True
    np.testing.assert_array_equal(rejected, expected)


def test_nothing_is_left_out_of_clean_views(followed):
    seq, _ = followed
    assert not detect_other_subject(seq.cameras, np.asarray(seq.keypoints.body, np.float64)).any()


def test_every_frame_keeps_two_views(followed):
    """Two of three views following two different people: only the worst is left out, two views remain."""
    seq, body = followed
    three = seq.cameras.select(seq.cameras.names[:3])
    body = body[:3].copy()
    frames = list(BYSTANDER_FRAMES)
    other = np.nan_to_num(seq.mediapipe_3d["body"][frames]) - BYSTANDER_SHIFT_M
    pixels, _ = project_np(three.select([three.names[0]]), other)
    body[0, frames, :, :2] = pixels[:, 0]
    rejected = detect_other_subject(three, body)
    assert (rejected.sum(0) <= 1).all()


def test_prepare_gives_the_left_out_view_frames_no_weight(model, followed):
    seq, body = followed
    keypoints = Keypoints(seq.keypoints.camera_names, seq.keypoints.fps, seq.keypoints.image_size, body,
                          seq.keypoints.left_hand, seq.keypoints.right_hand, seq.keypoints.face)
    problem = smplx_jax.prepare(model, seq.cameras, keypoints)
    assert problem.rejected[BYSTANDER_VIEW, list(BYSTANDER_FRAMES)].all() and problem.rejected.sum() == 8
    assert not problem.stacked[BYSTANDER_VIEW, list(BYSTANDER_FRAMES), :, 2].any()
    assert problem.placed.all(), "three views still triangulate the torso"


def test_real_views_of_the_subject_are_kept():
    """The shared real sequence (tests/data): its views follow the subject, also while one is left/right swapped."""
    for name in ("keypoints_3views_12frames.npz", "keypoints_swap_3views_18frames.npz"):
        keypoints = load_keypoints(DATA / name)
        cameras = load_cameras(DATA / "Calib_scene.toml").select([f"int_{n}_img" for n in keypoints.camera_names])
        cameras = rescale_cameras(smplx_jax.Cameras(keypoints.camera_names, cameras.image_size, cameras.K,
                                                    cameras.dist, cameras.R, cameras.t), keypoints.image_size)
        from smplx_jax.fitting._start import detect_swaps, repair_swaps

        body = np.asarray(keypoints.body, np.float64)
        swapped = detect_swaps(cameras, body)
        body = repair_swaps({"body": body, "left_hand": body[:, :, :0], "right_hand": body[:, :, :0]}, swapped)["body"]
        assert not detect_other_subject(cameras, body).any(), name
