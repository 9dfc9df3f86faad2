"""Folders of OpenPose-style JSON in the layouts Pose2Sim and OpenPose write (BODY_25, HALPE_26, COCO-17,
COCO-WholeBody-133), Pose2Sim's project layout (image size and frame rate from the videos, the calibration or
Config.toml), NaN as a miss in every keypoint input, and every error.

The expected correspondences are written here by keypoint name from each layout's definition (HALPE full-body,
COCO-WholeBody, OpenPose's output doc), not read from the tables under test."""

import json
import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from smplx_jax.io import load_keypoints, load_openpose, save_cameras, save_keypoints
from smplx_jax.landmarks import BODY_LANDMARK_NAMES
from test_cameras import random_cameras
from test_io_keypoints import make_keypoints

COCO17 = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder", "left_elbow",
          "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
          "right_ankle"]
HALPE26 = COCO17 + ["head", "neck", "hip", "left_big_toe", "right_big_toe", "left_small_toe", "right_small_toe",
                    "left_heel", "right_heel"]
COCO133_FEET = ["left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel"]
COCO133 = COCO17 + COCO133_FEET + [f"face_{i}" for i in range(68)] + [f"left_hand_{i}" for i in range(21)] + \
    [f"right_hand_{i}" for i in range(21)]
SAME_NAME = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
             "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
             "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel"]
"""MediaPipe Pose landmarks that carry the same name as the HALPE / COCO keypoint they come from."""
FOOT_INDEX = {"left_foot_index": "left_big_toe", "right_foot_index": "right_big_toe"}
# iBUG-68: 36 right eye outer, 39 right eye inner, 42 left eye inner, 45 left eye outer, 48 / 54 mouth right / left
# corner, 30 nose tip; MediaPipe Face Mesh: 33 / 133 right eye outer / inner, 362 / 263 left eye inner / outer,
# 61 / 291 mouth right / left corner, 4 nose tip
FACE_MESH_FROM_IBUG = {33: 36, 133: 39, 362: 42, 263: 45, 61: 48, 291: 54, 4: 30}
BODY_FROM_IBUG = {"left_eye_inner": 42, "left_eye_outer": 45, "right_eye_inner": 39, "right_eye_outer": 36,
                  "mouth_left": 54, "mouth_right": 48}
SIZE = (64, 48)
FPS = 25.0


def body_index(name: str) -> int:
    return BODY_LANDMARK_NAMES.index(name)


def person(rng, count: int, confidence=1.0) -> dict:
    points = np.c_[rng.uniform(1, SIZE[0] - 1, (count, 2)), rng.uniform(0.2, 1.0, count) * confidence]
    return {"person_id": [-1], "pose_keypoints_2d": points.ravel().tolist(), "face_keypoints_2d": [],
            "hand_left_keypoints_2d": [], "hand_right_keypoints_2d": []}


def write_pose2sim(project: Path, count: int, *, cameras=("cam01", "cam02"), frames=3, seed=0, nan_points=(),
                   people_per_frame=1):
    """A Pose2Sim project's pose/ folder: pose/<cam>_json/<cam>_<frame:06d>.json; NaN at `nan_points` (c, f, k)."""
    rng = np.random.default_rng(seed)
    written = {}
    for c, camera in enumerate(cameras):
        folder = project / "pose" / f"{camera}_json"
        folder.mkdir(parents=True)
        for f in range(frames):
            people = [person(rng, count, 0.3)] * (people_per_frame - 1) + [person(rng, count)]
            for cc, ff, k in nan_points:
                if (cc, ff) == (c, f):
                    people[-1]["pose_keypoints_2d"][3 * k:3 * k + 3] = [float("nan")] * 3
            written[(c, f)] = people
            (folder / f"{camera}_{f:06d}.json").write_text(json.dumps({"version": 1.3, "people": people}))
    return written


def write_videos(project: Path, cameras=("cam01", "cam02")):
    (project / "videos").mkdir(parents=True)
    for camera in cameras:
        writer = cv2.VideoWriter(str(project / "videos" / f"{camera}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), FPS,
                                 SIZE)
        for _ in range(3):
            writer.write(np.zeros((SIZE[1], SIZE[0], 3), np.uint8))
        writer.release()


def points_of(people: list[dict], index=-1) -> np.ndarray:
    return np.array(people[index]["pose_keypoints_2d"], dtype=np.float64).reshape(-1, 3)


def test_halpe26_pose2sim_project(tmp_path, caplog):
    written = write_pose2sim(tmp_path, 26, nan_points=[(1, 2, 5), (0, 0, 24)], people_per_frame=2)
    write_videos(tmp_path)
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        keypoints = load_keypoints(tmp_path / "pose")
    assert "2 keypoints written as NaN read as missed (confidence 0)" in caplog.text
    assert keypoints.camera_names == ("cam01", "cam02") and keypoints.num_frames == 3
    np.testing.assert_array_equal(keypoints.image_size, [SIZE, SIZE])
    assert keypoints.fps == pytest.approx(FPS)
    source = points_of(written[(0, 1)])  # the second person has the larger confidence: "best"
    for name in SAME_NAME:
        np.testing.assert_allclose(keypoints.body[0, 1, body_index(name)], source[HALPE26.index(name)], rtol=1e-6,
                                   err_msg=name)
    for name, halpe in FOOT_INDEX.items():
        np.testing.assert_allclose(keypoints.body[0, 1, body_index(name)], source[HALPE26.index(halpe)], rtol=1e-6)
    others = [i for i, name in enumerate(BODY_LANDMARK_NAMES) if name not in SAME_NAME and name not in FOOT_INDEX]
    assert np.all(keypoints.body[:, :, others] == 0)  # eye corners, mouth, finger points: no HALPE counterpart
    for part in ("left_hand", "right_hand", "face"):
        assert np.all(getattr(keypoints, part) == 0), part
    assert np.all(keypoints.body[1, 2, body_index("left_shoulder")] == 0)  # NaN -> (0, 0, 0)
    assert np.all(keypoints.body[0, 0, body_index("left_heel")] == 0)
    # the whole project folder works too, and so does the first person by index
    first = load_keypoints(tmp_path, person=0)
    np.testing.assert_allclose(first.body[0, 1, body_index("nose")], points_of(written[(0, 1)], 0)[0], rtol=1e-6)


def test_coco133_face_and_hands_inside(tmp_path):
    written = write_pose2sim(tmp_path, 133, cameras=("a",), frames=2)
    keypoints = load_openpose(tmp_path / "pose", fps=30, image_size=SIZE)
    source = points_of(written[(0, 1)])
    face = source[COCO133.index("face_0"):COCO133.index("face_0") + 68]
    for mesh, ibug in FACE_MESH_FROM_IBUG.items():
        np.testing.assert_allclose(keypoints.face[0, 1, mesh], face[ibug], rtol=1e-6, err_msg=f"face {mesh}")
    for name, ibug in BODY_FROM_IBUG.items():
        np.testing.assert_allclose(keypoints.body[0, 1, body_index(name)], face[ibug], rtol=1e-6, err_msg=name)
    for side in ("left", "right"):
        start = COCO133.index(f"{side}_hand_0")
        np.testing.assert_allclose(getattr(keypoints, f"{side}_hand")[0, 1], source[start:start + 21], rtol=1e-6)
    for name in ("left_heel", "right_heel"):
        np.testing.assert_allclose(keypoints.body[0, 1, body_index(name)], source[COCO133.index(name)], rtol=1e-6)
    np.testing.assert_allclose(keypoints.body[0, 1, body_index("left_foot_index")],
                               source[COCO133.index("left_big_toe")], rtol=1e-6)
    assert np.count_nonzero(keypoints.face[0, 1, :, 2]) == 51  # iBUG 17-67; the jaw contour has no fixed point
    assert np.all(keypoints.face[0, 1, [468, 473]] == 0)  # no pupils in COCO-WholeBody


def test_coco17_leaves_feet_hands_face_empty(tmp_path):
    written = write_pose2sim(tmp_path, 17, cameras=("a",), frames=1)
    keypoints = load_openpose(tmp_path / "pose", fps=30, image_size=SIZE, layout="coco17")
    source = points_of(written[(0, 0)])
    for name in SAME_NAME[:-2]:
        np.testing.assert_allclose(keypoints.body[0, 0, body_index(name)], source[COCO17.index(name)], rtol=1e-6)
    for name in ("left_heel", "right_heel", "left_foot_index", "right_foot_index"):
        assert np.all(keypoints.body[0, 0, body_index(name)] == 0), name
    assert np.all(keypoints.left_hand == 0) and np.all(keypoints.face == 0)


def test_body25_through_load_keypoints(tmp_path):
    from test_io_keypoints import write_openpose

    write_openpose(tmp_path / "openpose")
    keypoints = load_keypoints(tmp_path / "openpose", fps=30, image_size=(1080, 1920), layout="body25")
    assert keypoints.camera_names == ("cam01", "cam02") and keypoints.num_frames == 3
    assert np.count_nonzero(keypoints.face[0, 0, :, 2]) == 53  # 51 iBUG points + two pupils


def test_image_size_from_the_calibration_and_fps_from_config(tmp_path):
    write_pose2sim(tmp_path, 26)
    (tmp_path / "calibration").mkdir()
    cameras = random_cameras(np.random.default_rng(3), num_cameras=2)
    save_cameras(cameras, tmp_path / "calibration" / "Calib_scene.toml")
    (tmp_path / "Config.toml").write_text("[project]\nframe_rate = 50\n")
    keypoints = load_keypoints(tmp_path / "pose")
    np.testing.assert_array_equal(keypoints.image_size, np.asarray(cameras.image_size))
    assert keypoints.fps == 50.0
    (tmp_path / "Config.toml").write_text("[project]\nframe_rate = 'auto'\n")
    with pytest.raises(ValueError, match=r"pose: frame rate of cameras \['cam01', 'cam02'\] unknown: .*pass "
                                         r"image_size=\(w, h\) and fps="):
        load_keypoints(tmp_path / "pose")


def test_nan_in_keypoints_npz_is_a_miss(tmp_path, caplog):
    keypoints = make_keypoints()
    body = keypoints.body.copy()
    body[0, 1, 4, 0] = np.nan  # x only
    body[1, 2, 7] = np.nan
    face = keypoints.face.copy()
    face[0, 0, 10, 2] = np.nan  # confidence only
    np.savez(tmp_path / "kp.npz", camera_names=np.array(keypoints.camera_names), fps=60.0,
             image_size=keypoints.image_size, body=body, left_hand=keypoints.left_hand,
             right_hand=keypoints.right_hand, face=face)
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        loaded = load_keypoints(tmp_path / "kp.npz")
    assert "kp.npz: 3 landmarks written as NaN read as missed (confidence 0)" in caplog.text
    for c, f, k in ((0, 1, 4), (1, 2, 7)):
        assert np.all(loaded.body[c, f, k] == 0)
    assert np.all(loaded.face[0, 0, 10] == 0)
    np.testing.assert_array_equal(loaded.body[0, 1, 5], keypoints.body[0, 1, 5])
    save_keypoints(loaded, tmp_path / "again.npz")
    assert np.all(np.isfinite(load_keypoints(tmp_path / "again.npz").body))


def test_errors(tmp_path):
    write_pose2sim(tmp_path / "p", 26)
    with pytest.raises(ValueError, match=r"pose: image size and frame rate of cameras \['cam01', 'cam02'\] unknown"):
        load_keypoints(tmp_path / "p" / "pose")
    pose = tmp_path / "p" / "pose"
    with pytest.raises(ValueError, match=r"cam01_000000.json: people\[0\].pose_keypoints_2d: 78 numbers found, "
                                         r"expected 399 \(COCO_133, as asked\)"):
        load_openpose(pose, fps=30, image_size=SIZE, layout="coco133")
    with pytest.raises(ValueError, match=r"layout: 'mediapipe' found, expected one of \['auto', 'body25'"):
        load_openpose(pose, fps=30, image_size=SIZE, layout="mediapipe")
    with pytest.raises(ValueError, match=r"person: -1 found, expected 'auto', 'best' or a person index >= 0"):
        load_openpose(pose, fps=30, image_size=SIZE, person=-1)
    with pytest.raises(ValueError, match=r"kp.npz: options \['fps'\] apply to a folder of JSON keypoints"):
        save_keypoints(make_keypoints(), tmp_path / "kp.npz")
        load_keypoints(tmp_path / "kp.npz", fps=30)
    frame = pose / "cam02_json" / "cam02_000001.json"
    data = json.loads(frame.read_text())
    data["people"][0]["pose_keypoints_2d"][4] = float("inf")
    frame.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"cam02_000001.json: people\[0\].pose_keypoints_2d: infinite values"):
        load_openpose(pose, fps=30, image_size=SIZE)
    data["people"][0]["pose_keypoints_2d"][4] = 1.0
    data["people"][0]["pose_keypoints_2d"] = data["people"][0]["pose_keypoints_2d"][:51]
    frame.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"pose: files in several layouts: HALPE_26 \(.*\), COCO_17 \(.*\); expected "
                                         r"one layout"):
        load_openpose(pose, fps=30, image_size=SIZE)
    data["people"][0]["pose_keypoints_2d"] = [1.0] * 60
    frame.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"people\[0\].pose_keypoints_2d: 60 numbers found, expected 75 \(BODY_25\), "
                                         r"78 \(HALPE_26\), 51 \(COCO_17\), 399 \(COCO_133\)"):
        load_openpose(pose, fps=30, image_size=SIZE)
    data["people"][0]["pose_keypoints_2d"] = [1.0] * 78
    data["people"][0]["hand_left_keypoints_2d"] = [1.0] * 10
    frame.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"people\[0\].hand_left_keypoints_2d: 10 numbers found, expected 63"):
        load_openpose(pose, fps=30, image_size=SIZE)
    with pytest.raises(FileNotFoundError, match=r"absent: keypoint file not found"):
        load_keypoints(tmp_path / "absent")


def test_fit_command_passes_the_folder_options(tmp_path):
    """`smplx-jax fit --keypoints FOLDER --keypoint-layout/--fps/--person` reach the reader; with a .npz they are
    refused; bad values are one error line, exit code 2, before any fit."""
    from test_cli_fit import run_cli

    project = tmp_path / "project"
    write_pose2sim(project, 26, frames=3)
    write_videos(project)
    cameras = random_cameras(np.random.default_rng(0), num_cameras=2)
    save_cameras(cameras, tmp_path / "calib.json")
    base = ["fit", "--calib", str(tmp_path / "calib.json"), "--out", str(tmp_path / "out")]
    cases = [
        (["--keypoints", str(project / "pose"), "--keypoint-layout", "coco17"], "expected 51 (COCO_17, as asked)"),
        (["--keypoints", str(project / "pose"), "--person", "first"], "--person 'first'"),
        (["--keypoints", str(project / "pose"), "--fps", "0"], "--fps 0"),
        (["--keypoints", str(tmp_path / "k.npz"), "--fps", "30"], "apply to a folder of JSON keypoints"),
    ]
    for extra, fragment in cases:
        code, _, stderr = run_cli(base + extra)
        lines = stderr.strip().splitlines()
        assert code == 2 and len(lines) == 1 and lines[0].startswith("smplx-jax fit: error: "), stderr
        assert fragment in lines[0], (fragment, lines[0])
        assert not (tmp_path / "out").exists()
