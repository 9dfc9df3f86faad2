"""Keypoint `.npz` files, the `Keypoints` checks, and the OpenPose JSON importer."""

import json
import logging

import numpy as np
import pytest

from smplx_jax.io import Keypoints, load_keypoints, load_openpose, save_keypoints
from smplx_jax.io._openpose_table import BODY_FROM_BODY25, BODY_FROM_FACE70, FACE_FROM_IBUG68

PARTS = {"body": 33, "left_hand": 21, "right_hand": 21, "face": 478}


def make_keypoints(camera_names=("cam01", "cam02"), num_frames=5, seed=0, **overrides) -> Keypoints:
    rng = np.random.default_rng(seed)
    num_cameras = len(camera_names)
    fields = {"camera_names": camera_names, "fps": 60.0, "image_size": np.tile([1080, 1920], (num_cameras, 1))}
    for part, count in PARTS.items():
        array = np.concatenate([rng.uniform(0, 1000, (num_cameras, num_frames, count, 2)),
                                rng.uniform(0, 1, (num_cameras, num_frames, count, 1))], axis=-1)
        fields[part] = array.astype(np.float32)
    fields.update(overrides)
    return Keypoints(**fields)


def test_round_trip_and_selection(tmp_path):
    keypoints = make_keypoints()
    save_keypoints(keypoints, tmp_path / "kp.npz")
    loaded = load_keypoints(tmp_path / "kp.npz")
    assert loaded.camera_names == ("cam01", "cam02") and loaded.fps == 60.0
    assert loaded.num_cameras == 2 and loaded.num_frames == 5
    for part in PARTS:
        np.testing.assert_array_equal(getattr(loaded, part), getattr(keypoints, part), err_msg=part)
        assert getattr(loaded, part).dtype == np.float32
    np.testing.assert_array_equal(loaded.image_size, keypoints.image_size)
    with np.load(tmp_path / "kp.npz") as data:
        assert sorted(data.files) == sorted(["camera_names", "fps", "image_size", *PARTS])
    window = loaded.select_frames(1, 3)
    assert window.num_frames == 2
    np.testing.assert_array_equal(window.face, keypoints.face[:, 1:3])
    swapped = loaded.select_cameras(["cam02", "cam01"])
    assert swapped.camera_names == ("cam02", "cam01")
    np.testing.assert_array_equal(swapped.body[0], keypoints.body[1])
    with pytest.raises(ValueError, match=r"cameras \['cam09'\] not found in the keypoints; they have"):
        loaded.select_cameras(["cam09"])


def bad(part, change):
    array = make_keypoints().body if part == "body" else getattr(make_keypoints(), part)
    return {part: change(array.copy())}


def set_value(index, value):
    def change(array):
        array[index] = value
        return array
    return change


@pytest.mark.parametrize("overrides, message", [
    ({"body": np.zeros((3, 5, 33, 3), np.float32)}, r"body: 3 cameras found, expected 2"),
    ({"left_hand": np.zeros((2, 4, 21, 3), np.float32)}, r"left_hand: 4 frames found, expected 5 as in body"),
    ({"face": np.zeros((2, 5, 468, 3), np.float32)}, r"face: shape \(2, 5, 468, 3\) found, expected \(C, F, 478, 3\)"),
    (bad("body", set_value((0, 0, 0, 0), np.inf)), r"body: 1 infinite values"),
    (bad("right_hand", set_value((0, 0, 0, 2), 1.5)), r"right_hand: confidence in \[.*, 1.5\] found, expected"),
    ({"camera_names": ("a", "a")}, r"duplicate camera names \['a'\]"),
    ({"fps": 0.0}, r"fps: 0.0 found, expected a positive"),
    ({"image_size": np.array([[1080, 1920]])}, r"image_size: \[\[1080, 1920\]\] found, expected \(2, 2\)"),
])
def test_keypoint_errors(overrides, message):
    with pytest.raises(ValueError, match=message):
        make_keypoints(**overrides)


def test_load_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing.npz: keypoint file not found"):
        load_keypoints(tmp_path / "missing.npz")
    keypoints = make_keypoints()
    np.savez(tmp_path / "partial.npz", camera_names=np.array(keypoints.camera_names), fps=60.0,
             image_size=keypoints.image_size, body=keypoints.body)
    with pytest.raises(ValueError, match=r"partial.npz: missing keys \['left_hand', 'right_hand', 'face'\]"):
        load_keypoints(tmp_path / "partial.npz")
    fields = {part: getattr(keypoints, part) for part in PARTS}
    fields["face"] = fields["face"][:1]
    np.savez(tmp_path / "mismatch.npz", camera_names=np.array(keypoints.camera_names), fps=60.0,
             image_size=keypoints.image_size, **fields)
    with pytest.raises(ValueError, match=r"mismatch.npz: face: 1 cameras found, expected 2"):
        load_keypoints(tmp_path / "mismatch.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ValueError, match=r"text.npz: not a readable .npz file"):
        load_keypoints(tmp_path / "text.npz")


def openpose_person(rng, scale=1.0):
    def block(count, confidence_scale=1.0):
        return np.c_[rng.uniform(0, 1000, (count, 2)), rng.uniform(0.1, 1, count) * confidence_scale].ravel().tolist()

    return {"person_id": [-1], "pose_keypoints_2d": block(25, scale), "face_keypoints_2d": block(70),
            "hand_left_keypoints_2d": block(21), "hand_right_keypoints_2d": block(21)}


def write_openpose(folder, num_frames=(3, 3), seed=0):
    rng = np.random.default_rng(seed)
    people = {}
    for c, frames in enumerate(num_frames):
        camera = folder / f"cam{c + 1:02d}"
        camera.mkdir(parents=True)
        for f in range(frames):
            persons = [openpose_person(rng, 0.2), openpose_person(rng)] if f != 1 else []
            people[(c, f)] = persons
            (camera / f"cam{c + 1:02d}_{f:012d}_keypoints.json").write_text(
                json.dumps({"version": 1.3, "people": persons}))
    return people


def test_openpose_import(tmp_path):
    people = write_openpose(tmp_path / "openpose")
    keypoints = load_openpose(tmp_path / "openpose", fps=30, image_size=(1080, 1920), layout="body25")
    assert keypoints.camera_names == ("cam01", "cam02") and keypoints.num_frames == 3
    np.testing.assert_array_equal(keypoints.image_size, [[1080, 1920], [1080, 1920]])
    best = people[(1, 2)][1]  # the second person has the larger summed body confidence
    pose = np.array(best["pose_keypoints_2d"]).reshape(25, 3)
    face = np.array(best["face_keypoints_2d"]).reshape(70, 3)
    hand = np.array(best["hand_left_keypoints_2d"]).reshape(21, 3)
    np.testing.assert_allclose(keypoints.body[1, 2, 11], pose[5], rtol=1e-6)  # left shoulder <- LShoulder
    np.testing.assert_allclose(keypoints.body[1, 2, 28], pose[11], rtol=1e-6)  # right ankle <- RAnkle
    np.testing.assert_allclose(keypoints.body[1, 2, 6], face[36], rtol=1e-6)  # right eye outer <- face 36
    np.testing.assert_allclose(keypoints.left_hand[1, 2], hand, rtol=1e-6)
    np.testing.assert_allclose(keypoints.face[1, 2, 33], face[36], rtol=1e-6)
    np.testing.assert_allclose(keypoints.face[1, 2, 468], face[68], rtol=1e-6)
    unmapped_body = sorted(set(range(33)) - set(BODY_FROM_BODY25) - set(BODY_FROM_FACE70))
    assert unmapped_body == [17, 18, 19, 20, 21, 22]
    assert np.all(keypoints.body[:, :, unmapped_body] == 0)
    unmapped_face = sorted(set(range(478)) - set(FACE_FROM_IBUG68.values()))
    assert len(unmapped_face) == 478 - 53 and np.all(keypoints.face[:, :, unmapped_face] == 0)
    assert np.all(keypoints.body[:, 1] == 0)  # nobody detected in frame 1
    second = load_openpose(tmp_path / "openpose", fps=30, image_size=(1080, 1920), layout="body25", person=0,
                           camera_names=["a", "b"])
    assert second.camera_names == ("a", "b")
    first_pose = np.array(people[(1, 2)][0]["pose_keypoints_2d"]).reshape(25, 3)
    np.testing.assert_allclose(second.body[1, 2, 11], first_pose[5], rtol=1e-6)


def test_openpose_errors(tmp_path, caplog):
    write_openpose(tmp_path / "uneven", num_frames=(3, 2))
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):  # frames pair by number: cam02's last is a miss
        uneven = load_openpose(tmp_path / "uneven", fps=30, image_size=(1080, 1920), layout="body25")
    assert uneven.num_frames == 3 and np.all(uneven.body[1, 2] == 0) and np.any(uneven.body[0, 2] != 0)
    assert "cam02 lacks 1 (numbers [2])" in caplog.text
    with pytest.raises(FileNotFoundError, match=r"nothing: OpenPose folder not found"):
        load_openpose(tmp_path / "nothing", fps=30, image_size=(1080, 1920))
    (tmp_path / "flat").mkdir()
    with pytest.raises(FileNotFoundError, match=r"flat: no camera sub-folders"):
        load_openpose(tmp_path / "flat", fps=30, image_size=(1080, 1920))
    write_openpose(tmp_path / "coco", num_frames=(1,))
    path = next((tmp_path / "coco" / "cam01").iterdir())
    data = json.loads(path.read_text())
    data["people"][0]["pose_keypoints_2d"] = data["people"][0]["pose_keypoints_2d"][:54]  # COCO-18 beside BODY_25
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"coco: files in several layouts: COCO \(18 keypoints, .*\), BODY_25 or "
                                         r"BODY_25B \(25 keypoints"):
        load_openpose(tmp_path / "coco", fps=30, image_size=(1080, 1920))
    data["people"][0]["pose_keypoints_2d"] = data["people"][0]["pose_keypoints_2d"][:51] + [0.0] * 6  # 19 points
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"people\[0\].pose_keypoints_2d: 57 numbers found, expected 75 \(BODY_25\), "
                                         r".*54 \(COCO\), 99 \(BLAZEPOSE\)"):
        load_openpose(tmp_path / "coco", fps=30, image_size=(1080, 1920))
    with pytest.raises(ValueError, match=r"3 camera_names given for 1 camera folders"):
        load_openpose(tmp_path / "coco", fps=30, image_size=(1080, 1920), camera_names=["a", "b", "c"])
