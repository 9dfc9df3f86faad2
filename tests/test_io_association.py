"""Cross-view person association on real two-person Pose2Sim files (smplx_jax.io._association).

Frames 0-3 of Pose2Sim's `S00_P01_T02_Participants1-2/pose/` (tests/data/pose2sim_real/README.md): up to three people
per camera file, in no consistent order; a third person stands at the edge of cam01 and cam02 only. The check of
consistency is the cameras floor's own consensus triangulation of the chosen skeletons (each view's reprojection
error), and Pose2Sim's own `pose-associated/` of the same frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from smplx_jax.cameras import triangulate
from smplx_jax.io import associate_people, load_cameras, pair_cameras, read_openpose

DATA = Path(__file__).parent / "data" / "pose2sim_real" / "S00_Demo_Session"
CALIB = DATA / "S00_Calibration" / "Calib_qualisys.toml"
TRIAL = DATA / "S00_P01_MultiParticipants" / "S00_P01_T02_Participants1-2"
AGREE_PX = 20.0
"""A view agrees with the others when its body landmarks lie within this median distance of the triangulation
(Pose2Sim's association threshold)."""
CONFIDENT = 0.3


def view_error_px(cameras, body: np.ndarray) -> np.ndarray:
    """(C, F) each camera's median reprojection error over its confident body landmarks, of the skeleton
    triangulated from all cameras by `smplx_jax.cameras.triangulate` (NaN where the camera has none)."""
    found = triangulate(cameras, body, min_confidence=CONFIDENT)
    seen = np.isfinite(found.error_px).sum(-1) > 0
    return np.where(seen, np.nanmedian(np.where(seen[..., None], found.error_px, 0.0), axis=-1), np.nan)


@pytest.fixture(scope="module")
def loaded():
    calibration = load_cameras(CALIB)
    read = read_openpose(TRIAL / "pose", calibration=calibration)
    cameras, _ = pair_cameras(calibration, read.keypoints.camera_names)
    return read, cameras


def test_several_people_keep_their_candidates(loaded):
    read, _ = loaded
    assert read.people == 3
    assert [len(read.candidates[c][0]) for c in range(4)] == [2, 3, 2, 2]
    assert read_openpose(TRIAL / "pose", person="best", calibration=load_cameras(CALIB)).candidates is None


def test_associated_person_agrees_in_every_view(loaded):
    read, cameras = loaded
    best = view_error_px(cameras, np.asarray(read.keypoints.body, np.float64))
    assert np.nanmax(best) > AGREE_PX, "the unassociated 'best' person should mix people across views"
    for person in (0, 1):
        chosen = associate_people(read, cameras, person=person)
        error = view_error_px(cameras, np.asarray(chosen.keypoints.body, np.float64))
        seen = np.asarray(chosen.keypoints.body)[..., 2].max(-1) > 0  # (C, F)
        assert seen.sum(0).min() >= 3, f"person {person}: seen in fewer than 3 views in some frame"
        assert np.all(error[seen] < AGREE_PX), f"person {person}: views disagree, {np.round(error, 1)} px"
        assert "associated across views (" in chosen.person and "people seen" in chosen.person


def test_the_two_people_are_not_mixed(loaded):
    read, cameras = loaded
    from smplx_jax.io import associate

    found = associate(cameras, read.candidates)
    first, second = found.chosen[0], found.chosen[1]
    both = (first >= 0) & (second >= 0)
    assert np.all(first[both] != second[both]), "one detection given to both people"
    # the static participant, as Pose2Sim's own association gives it in cam02-cam04 (its index 0 there; its cam01
    # entry is the third person at the image edge, which no other view supports)
    associated = read_openpose(TRIAL, calibration=load_cameras(CALIB), person=0).keypoints  # pose-associated/
    static = [p for p in (0, 1) if np.all(found.chosen[p, 0, :3] < 0)]
    assert len(static) == 1
    ours = associate_people(read, cameras, person=static[0]).keypoints
    np.testing.assert_allclose(np.asarray(ours.body)[1:, :3], np.asarray(associated.body)[1:, :3], atol=1e-9,
                               err_msg="the associated person differs from Pose2Sim's in cam02-cam04")
    pose2sim_cam01 = view_error_px(cameras, np.asarray(associated.body, np.float64))[0]
    assert np.nanmin(pose2sim_cam01) > AGREE_PX  # Pose2Sim's cam01 choice disagrees with its other views


def test_person_beyond_those_associated_is_refused(loaded):
    read, cameras = loaded
    with pytest.raises(ValueError, match=r"person 7 asked, but \d people were associated across views"):
        associate_people(read, cameras, person=7)
    with pytest.raises(ValueError, match=r"person: 'best' found, expected 'auto' or an associated person's index"):
        associate_people(read, cameras, person="best")
