"""The landmarks floor: MediaPipe Holistic's layout (one owner) and which keypoint map belongs to a model.

Reference values are MediaPipe's documented counts (pose 33, hand 21, face mesh 468 + 10 iris) and the files the
maps come from, never values computed by the code under test.
"""

from __future__ import annotations

import shutil

import jax.numpy as jnp
import numpy as np
import pytest

import smplx_jax
from smplx_jax import landmarks
from smplx_jax.model import bundled_model_path

HOLISTIC_COUNTS = {"body": 33, "left_hand": 21, "right_hand": 21, "face": 468 + 10}


def test_layout_is_holistics():
    assert landmarks.PART_SIZES == HOLISTIC_COUNTS
    assert landmarks.PART_NAMES == ("body", "left_hand", "right_hand", "face")
    assert landmarks.PART_OFFSETS == {"body": 0, "left_hand": 33, "right_hand": 54, "face": 75}
    assert landmarks.NUM_LANDMARKS == 553


@pytest.mark.parametrize("batch", [(), (1,), (3, 2)])
def test_stack_and_split_are_inverse(batch):
    rng = np.random.default_rng(0)
    parts = {part: rng.normal(size=batch + (count, 3)) for part, count in HOLISTIC_COUNTS.items()}
    stacked = landmarks.stack_parts(parts)
    assert stacked.shape == batch + (553, 3)
    np.testing.assert_array_equal(stacked[..., 33:54, :], parts["left_hand"], err_msg="left hand after the body")
    for part, array in landmarks.split_parts(stacked).items():
        np.testing.assert_array_equal(array, parts[part], err_msg=part)
    split_jax = landmarks.split_parts(jnp.asarray(stacked))
    np.testing.assert_array_equal(np.asarray(split_jax["face"]), parts["face"], err_msg="face of a JAX array")


def test_stack_and_split_errors_name_the_problem():
    parts = {part: np.zeros((count, 3)) for part, count in HOLISTIC_COUNTS.items() if part != "face"}
    with pytest.raises(ValueError, match=r"parts \['face'\] missing"):
        landmarks.stack_parts(parts)
    with pytest.raises(ValueError, match="75 landmarks on axis -2.*expected the 553"):
        landmarks.split_parts(np.zeros((2, 75, 3)))


def test_bundled_model_has_its_shipped_map_once():
    model = smplx_jax.load_model()
    table = landmarks.keypoint_map(model)
    assert table is landmarks.keypoint_map(smplx_jax.load_model()), "one table object per file"
    assert table is landmarks.keypoint_map(smplx_jax.load_model(bundled_model_path())), "the same file by its path"
    assert (table.kind == landmarks.KIND_POINT).sum() > 478, "the open model places the face on its mesh"


def test_other_topology_reads_its_sidecar(tmp_path):
    model_file = tmp_path / "open_copy.npz"
    shutil.copyfile(bundled_model_path(), model_file)
    model = smplx_jax.load_model(model_file)
    assert landmarks.find_keypoint_map(model) is None
    with pytest.raises(ValueError, match=r"open_copy.npz has no MediaPipe keypoint map.*'<model>\.mediapipe\.json'"):
        landmarks.keypoint_map(model)

    shipped = landmarks.keypoint_map(smplx_jax.load_model())
    shutil.copyfile(bundled_model_path().with_name("open_model_mediapipe_map.json"),
                    tmp_path / "open_copy.mediapipe.json")
    table = landmarks.keypoint_map(model)
    np.testing.assert_array_equal(table.kind, shipped.kind, err_msg="sidecar kinds")
    np.testing.assert_array_equal(table.vertices, shipped.vertices, err_msg="sidecar vertices")

    (tmp_path / "open_copy.mediapipe.json").write_text("{}")
    with pytest.raises(ValueError, match=r"open_copy\.mediapipe\.json: not a keypoint-map JSON"):
        landmarks.keypoint_map(model)
