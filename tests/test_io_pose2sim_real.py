"""Real Pose2Sim / OpenPose output (tests/data/pose2sim_real, BSD-3 Pose2Sim): BODY_25B, empty people, stray files,
Config.toml inheritance, name styles. Reference values are read from the JSON files themselves, by BODY_25B's
definition (OpenPose's body_25b / Pose2Sim's skeletons.py), not by the reader under test."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from smplx_jax.io import camera_key, load_cameras, pair_names, read_openpose
from smplx_jax.landmarks import BODY_LANDMARK_NAMES

DATA = Path(__file__).parent / "data" / "pose2sim_real"
SESSION = DATA / "S00_Demo_Session"
CALIB = SESSION / "S00_Calibration" / "Calib_qualisys.toml"
BALANCING = SESSION / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial"
MULTI = SESSION / "S00_P01_MultiParticipants" / "S00_P01_T02_Participants1-2"
SINGLE_TRIAL = DATA / "S01_Demo_SingleTrial"
BODY25B = {"nose": 0, "left_eye": 1, "right_eye": 2, "left_shoulder": 5, "right_shoulder": 6, "left_wrist": 9,
           "right_hip": 12, "left_ankle": 15, "left_foot_index": 19, "left_heel": 21, "right_foot_index": 22,
           "right_heel": 24}
"""MediaPipe landmark -> BODY_25B index (19 / 22 big toes, 21 / 24 heels; 17 neck, 18 head top unused)."""


def raw_pose(path: Path, person: int = 0) -> np.ndarray:
    return np.array(json.loads(path.read_text())["people"][person]["pose_keypoints_2d"]).reshape(-1, 3)


@pytest.fixture(scope="module")
def calibration():
    return load_cameras(CALIB)


def test_body25b_trial_from_config_with_sizes_from_the_calibration(calibration):
    read = read_openpose(BALANCING, calibration=calibration)
    assert read.folder == BALANCING / "pose-associated"  # preferred to pose/, as Pose2Sim's triangulation does
    assert read.layout.name == "BODY_25B" and "S00_Demo_Session/Config.toml pose_model" in read.layout_reason
    assert read.person.startswith("index 0 of up to 1")
    keypoints = read.keypoints
    assert keypoints.fps == 60.0  # inherited from the session's Config.toml two folders up
    np.testing.assert_array_equal(keypoints.image_size, np.asarray(calibration.image_size))  # no videos: --calib's
    assert keypoints.camera_names == ("cam01", "cam02", "cam03", "cam04") and keypoints.num_frames == 4
    source = raw_pose(BALANCING / "pose-associated" / "cam01_json" / "cam01.0050.json")
    for name, index in BODY25B.items():
        np.testing.assert_allclose(keypoints.body[0, 0, BODY_LANDMARK_NAMES.index(name)], source[index],
                                   rtol=1e-6, err_msg=name)


def test_empty_association_entry_is_a_miss(calibration):
    keypoints = read_openpose(BALANCING, calibration=calibration).keypoints
    assert np.all(keypoints.body[2, 2] == 0)  # cam03.0052.json: "people": [{}]
    assert np.all(keypoints.body[2, [0, 1, 3], 0, 2] > 0)  # its other frames: the nose seen


def test_two_associated_people_keep_their_index(calibration):
    first = read_openpose(MULTI, calibration=calibration)
    assert first.person.startswith("index 0 of up to 2")
    second = read_openpose(MULTI, calibration=calibration, person=1).keypoints
    nose = BODY_LANDMARK_NAMES.index("nose")
    np.testing.assert_allclose(second.body[1, 0, nose], raw_pose(MULTI / "pose-associated" / "cam02_json" /
                                                                 "cam02.0000.json", 1)[0], rtol=1e-6)
    assert np.all(second.body[0, :2] == 0)  # cam01 frames 0, 1: {} for the second person
    assert np.any(second.body[0, 2, :, 2] > 0)


def test_stray_files_are_left_out_and_named(calibration, caplog):
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        read = read_openpose(SINGLE_TRIAL, calibration=calibration)
    assert read.keypoints.num_frames == 4 and len(read.left_out) == 4
    assert "left out 4 JSON files" in caplog.text and "cam03_json/del_000000_0.json" in caplog.text
    assert read.layout.name == "BODY_25B" and "S01_Demo_SingleTrial/Config.toml" in read.layout_reason


def test_frames_pair_by_number(tmp_path, calibration, caplog):
    trial = tmp_path / "trial"
    shutil.copytree(SINGLE_TRIAL, trial)
    (trial / "pose" / "cam02_json" / "cam02.0001.json").unlink()
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        keypoints = read_openpose(trial, calibration=calibration).keypoints
    assert keypoints.num_frames == 4 and np.all(keypoints.body[1, 1] == 0)
    nose = BODY_LANDMARK_NAMES.index("nose")
    expected = raw_pose(SINGLE_TRIAL / "pose" / "cam02_json" / "cam02.0002.json")
    people = json.loads((SINGLE_TRIAL / "pose" / "cam02_json" / "cam02.0002.json").read_text())["people"]
    best = max(range(len(people)), key=lambda i: raw_pose(SINGLE_TRIAL / "pose" / "cam02_json" / "cam02.0002.json",
                                                          i)[:, 2].sum())
    expected = raw_pose(SINGLE_TRIAL / "pose" / "cam02_json" / "cam02.0002.json", best)
    np.testing.assert_allclose(keypoints.body[1, 2, nose], expected[0], rtol=1e-6)  # frame 2 stays frame 2
    assert "cam02_json lacks 1 (numbers [1])" in caplog.text


def test_layout_from_the_anatomy_and_a_contradicting_config(tmp_path, calibration):
    trial = tmp_path / "trial"
    shutil.copytree(SINGLE_TRIAL / "pose", trial / "pose")
    read = read_openpose(trial, calibration=calibration, fps=60)
    assert read.layout.name == "BODY_25B" and read.layout_reason.startswith("anatomy")
    (trial / "Config.toml").write_text("[pose]\npose_model = 'HALPE_26'\n")  # as S00_Demo_BatchSession's said
    read = read_openpose(trial, calibration=calibration, fps=60)
    assert read.layout.name == "BODY_25B" and "pose_model = 'HALPE_26' (26 keypoints), but the files hold 25" in \
        read.layout_reason
    (trial / "Config.toml").write_text("[pose]\npose_model = 'MPII'\n")
    with pytest.raises(ValueError, match=r"Config.toml: \[pose\] pose_model = 'MPII': not a layout read here"):
        read_openpose(trial, calibration=calibration, fps=60)
    assert read_openpose(trial, calibration=calibration, fps=60, layout="body25").layout.name == "BODY_25"


def test_ambiguous_layout_is_refused(tmp_path):
    rng = np.random.default_rng(0)
    for camera in ("cam01", "cam02"):
        folder = tmp_path / "pose" / f"{camera}_json"
        folder.mkdir(parents=True)
        for frame in range(3):  # 25 points scattered: neither layout's neck sits between its shoulders
            points = np.column_stack([rng.uniform(0, 1000, (25, 2)), np.ones(25)])
            people = [{"pose_keypoints_2d": points.ravel().tolist()}]
            (folder / f"{camera}.{frame:04d}.json").write_text(json.dumps({"people": people}))
    with pytest.raises(ValueError, match=r"25 keypoints per person fit layouts \['BODY_25', 'BODY_25B'\] .*none is "
                                         r"under 0.6 and 2 times below the other.*--keypoint-layout body25 or body25b"):
        read_openpose(tmp_path, fps=30, image_size=(1000, 1000))


def test_trial_config_overrides_the_session(tmp_path, calibration):
    session = tmp_path / "session"
    shutil.copytree(SESSION, session)
    trial = session / BALANCING.relative_to(SESSION)
    assert read_openpose(trial, calibration=calibration).keypoints.fps == 60.0
    (trial / "Config.toml").write_text("[project]\nframe_rate = 30\n")
    assert read_openpose(trial, calibration=calibration).keypoints.fps == 30.0
    assert read_openpose(trial, calibration=calibration, fps=25).keypoints.fps == 25.0  # given wins
    given = read_openpose(trial, calibration=calibration, image_size=(720, 1280)).keypoints
    np.testing.assert_array_equal(given.image_size, [[720, 1280]] * 4)


@pytest.mark.parametrize("name", ["int_cam01_img", "cam_01", "cam01_json", "Cam-1", "CAM001", "cam1"])
def test_camera_name_styles_pair(name):
    assert camera_key(name) == "cam1"
    assert pair_names([name, "cam_02"], ["cam02", "cam01"])[0] == ["cam_02", name]


def test_unpaired_names_name_both_lists_and_the_option():
    assert pair_names(["a", "b"], ["x", "y"], by_order=True) == (["a", "b"], "cameras paired by position "
                                                                             "(--by-order): x = a, y = b")
    with pytest.raises(ValueError, match=r"cameras of the keypoints \['cam01', 'cam05'\] do not pair with those of "
                                         r"the calibration \['cam_01', 'cam_02'\] \(\['cam05'\] have no "
                                         r"counterpart\).*--by-order"):
        pair_names(["cam_01", "cam_02"], ["cam01", "cam05"])
    with pytest.raises(ValueError, match=r"names repeat once normalised"):
        pair_names(["cam_01", "cam01_img"], ["cam1"])
