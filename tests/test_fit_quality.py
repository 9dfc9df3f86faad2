"""The quality gate on real fits (issue 15, item 3): the three garbage inputs that used to fit without a word (two
cameras' rotations swapped, every landmark on one pixel, keypoints whose image size was halved) are called unusable,
and neither a clean synthetic sequence nor the real Pose2Sim one is flagged.

CI time: every fit here has the shapes of the CLI tests' demo fit (3 views, 12 frames, the default configuration,
float32 as the command line runs), so within one session nothing is compiled twice.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax import Cameras
from smplx_jax.evaluation import synthetic_sequence
from smplx_jax.fitting import FitQuality
from smplx_jax.io import load_cameras, load_keypoints, rescale_cameras

NUM_CAMERAS, NUM_FRAMES = 3, 12
DATA = Path(__file__).resolve().parent / "data" / "pose2sim_demo"
ONE_PIXEL = (500.0, 400.0)


@pytest.fixture(scope="module")
def model():
    with jax.enable_x64(False):
        return smplx_jax.load_model()


def run_fit(model, cameras, keypoints):
    with jax.enable_x64(False):
        cameras = Cameras(cameras.names, cameras.image_size,
                          *(jnp.asarray(getattr(cameras, name), model.dtype) for name in ("K", "dist", "R", "t")))
        return smplx_jax.fit(model, cameras, keypoints)


def swap_rotations(cameras: Cameras) -> Cameras:
    R = np.asarray(cameras.R).copy()
    R[[0, 1]] = R[[1, 0]]
    return Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist, R, cameras.t)


def on_one_pixel(keypoints):
    parts = {}
    for part, array in keypoints.parts().items():
        array = array.copy()
        array[..., :2] = ONE_PIXEL
        parts[part] = array
    return dataclasses.replace(keypoints, **parts)


def halve_image_size(cameras, keypoints):
    """What `fit` does with keypoints whose image size says half the video's: rescales the cameras to it."""
    half = dataclasses.replace(keypoints, image_size=keypoints.image_size // 2)
    return rescale_cameras(cameras, half.image_size), half


@pytest.fixture(scope="module")
def synthetic(model):
    with jax.enable_x64(False):
        sequence = synthetic_sequence(model, num_cameras=NUM_CAMERAS, num_frames=NUM_FRAMES, seed=0)
    return sequence.cameras, sequence.keypoints


@pytest.fixture(scope="module")
def real():
    keypoints = load_keypoints(DATA / "keypoints_3views_12frames.npz")
    calibration = load_cameras(DATA / "Calib_scene.toml")  # int_cam01_img .. int_cam04_img
    cameras = calibration.select(calibration.names[:NUM_CAMERAS])
    cameras = Cameras(keypoints.camera_names, cameras.image_size, cameras.K, cameras.dist, cameras.R, cameras.t)
    return rescale_cameras(cameras, keypoints.image_size), keypoints  # 1088 -> 1080 px high, as `fit` does


def codes(quality: FitQuality) -> set[str]:
    return {warning.code for warning in quality.warnings}


@pytest.mark.parametrize("case", ["synthetic", "real"])
def test_clean_fits_are_good(model, synthetic, real, case):
    cameras, keypoints = {"synthetic": synthetic, "real": real}[case]
    quality = run_fit(model, cameras, keypoints).quality
    print(f"{case}: {quality}")
    assert quality.verdict == "good", str(quality)


@pytest.mark.parametrize("case", ["synthetic", "real"])
def test_swapped_camera_rotations_are_unusable(model, synthetic, real, case):
    cameras, keypoints = {"synthetic": synthetic, "real": real}[case]
    quality = run_fit(model, swap_rotations(cameras), keypoints).quality
    print(f"{case}: {quality}")
    # the wrong camera shows as reprojection error, or, once the fit leaves it out as disagreeing with the other
    # views (FitConfig.reject_other_subject), as a view left out in most frames
    assert quality.verdict == "unusable" and codes(quality) & {"view_reprojection", "reprojection",
                                                               "view_disagrees"}, str(quality)


def test_landmarks_on_one_pixel_are_unusable(model, synthetic):
    cameras, keypoints = synthetic
    quality = run_fit(model, cameras, on_one_pixel(keypoints)).quality
    print(quality)
    assert quality.verdict == "unusable"
    assert {"detections_collapsed", "body_size"} <= codes(quality), str(quality)


def test_halved_image_size_is_unusable(model, synthetic):
    cameras, keypoints = halve_image_size(*synthetic)
    quality = run_fit(model, cameras, keypoints).quality
    print(quality)
    assert quality.verdict == "unusable" and "reprojection" in codes(quality), str(quality)


BYSTANDER_VIEWS, BYSTANDER_VIEW, BYSTANDER_FROM = 4, 3, 3
"""Of four views, the one whose detector follows someone else from this frame on (9 of the 12 frames: a bystander
walks in)."""


@pytest.fixture(scope="module")
def four_views(model):
    with jax.enable_x64(False):
        sequence = synthetic_sequence(model, num_cameras=BYSTANDER_VIEWS, num_frames=NUM_FRAMES, noise_px=1.0,
                                      outlier_rate=0.0, swap_view=None, seed=0)
    return sequence.cameras, sequence.keypoints


def follow_bystander(model, keypoints, cameras):
    """Keypoints where BYSTANDER_VIEW's body detections are of another person (another motion, 1.3 m away) from
    BYSTANDER_FROM on, and its hands and face lost there."""
    from smplx_jax.cameras import project_np

    with jax.enable_x64(False):
        other = synthetic_sequence(model, num_cameras=BYSTANDER_VIEWS, num_frames=NUM_FRAMES, seed=7)
    frames = np.arange(BYSTANDER_FROM, NUM_FRAMES)
    camera = cameras.select([cameras.names[BYSTANDER_VIEW]])
    body = np.nan_to_num(np.asarray(other.mediapipe_3d["body"], np.float64)[frames])
    width = float(np.asarray(camera.image_size)[0, 0])
    for shift in ([0.8, 0.0, 0.0], [-0.8, 0.0, 0.0], [0.0, 0.0, 0.8], [0.0, 0.0, -0.8]):  # beside the subject, in view
        pixels, _ = project_np(camera, body + np.array(shift))
        if np.all((pixels[..., 0] > 0.1 * width) & (pixels[..., 0] < 0.9 * width)):
            break
    parts = {name: np.array(array) for name, array in keypoints.parts().items()}
    parts["body"][BYSTANDER_VIEW, frames, :, :2] = pixels[:, 0]
    for name in ("left_hand", "right_hand", "face"):
        parts[name][BYSTANDER_VIEW, frames, :, 2] = 0.0
    return dataclasses.replace(keypoints, **parts)


def test_a_view_following_a_bystander_leaves_a_fit_of_the_others(model, four_views):
    """A view whose detector follows someone else in most frames is left out there and named, and the fit of the
    other views stands (poor, not unusable), while two cameras' rotations swapped stay unusable
    (test_swapped_camera_rotations_are_unusable): the view agreed with the others before the bystander came, so its
    calibration holds; a mis-placed camera agrees in no frame."""
    cameras, keypoints = four_views
    result = run_fit(model, cameras, follow_bystander(model, keypoints, cameras))
    quality = result.quality
    print(quality)
    name = cameras.names[BYSTANDER_VIEW]
    assert quality.verdict == "poor", str(quality)
    warning = next(w for w in quality.warnings if w.code == "view_disagrees")
    assert warning.severity == "poor" and repr(name) in warning.message and "follows someone else" in warning.message
    assert not any(w.severity == "unusable" for w in quality.warnings), str(quality)
    followed = np.asarray(result.rejected) | np.asarray(result.disagreeing)
    assert followed[BYSTANDER_VIEW, BYSTANDER_FROM:].all() and not followed[BYSTANDER_VIEW, :BYSTANDER_FROM].any()
    others = np.delete(np.asarray(result.robust_error_px), BYSTANDER_VIEW, axis=1)
    assert np.nanmedian(others) < 5.0, f"the other views' median error {np.nanmedian(others):.1f} px"
