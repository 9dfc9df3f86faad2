"""amass.npz read the way its consumers read it: the SMPL-X Blender add-on (poses reshaped to 55 joints, frame rate,
gender, surface model type), AMASS loaders such as human_body_prior and xrfeitoria (root_orient, pose_body,
pose_hand, pose_jaw, pose_eye, betas[:num_betas], mocap_time_length), and the model's provenance."""

import hashlib

import numpy as np
import pytest

from smplx_jax.io import full_pose, save_amass
from smplx_jax.model import bundled_model_path
from test_io_results import NUM_FRAMES, make_params

FPS = 30.0
SHA = "0123456789abcdef" * 4


@pytest.fixture
def written(tmp_path):
    params = make_params(seed=3)
    mean = np.linspace(-0.2, 0.2, 45)
    path = tmp_path / "amass.npz"
    save_amass(path, params=params, gender="neutral", fps=FPS, hand_mean_left=mean, hand_mean_right=mean[::-1],
               model_name="SMPLX_NEUTRAL.npz", model_sha256=SHA)
    with np.load(path) as data:
        return {key: data[key] for key in data.files}, params, mean


def test_read_as_the_blender_addon_reads_it(written):
    data, params, mean = written
    assert str(data["surface_model_type"]) == "smplx"
    assert str(data["gender"]) in ("neutral", "male", "female")
    assert float(data["mocap_frame_rate"]) == float(data["mocap_framerate"]) == FPS
    poses = data["poses"].reshape(-1, 55, 3)
    expected = full_pose(params, hand_mean_left=mean, hand_mean_right=mean[::-1])
    np.testing.assert_array_equal(poses, expected)
    assert data["trans"].shape == (NUM_FRAMES, 3)
    assert np.asarray(data["betas"]).reshape(-1).tolist() == params["betas"].tolist()


def test_read_as_an_amass_loader_reads_it(written):
    data, params, mean = written
    # human_body_prior / xrfeitoria: the per-part keys, betas cut to num_betas, duration from mocap_time_length
    assert data["root_orient"].shape == (NUM_FRAMES, 3) and data["pose_body"].shape == (NUM_FRAMES, 63)
    assert data["pose_hand"].shape == (NUM_FRAMES, 90) and data["pose_jaw"].shape == (NUM_FRAMES, 3)
    assert data["pose_eye"].shape == (NUM_FRAMES, 6)
    np.testing.assert_array_equal(data["root_orient"], params["global_orient"])
    np.testing.assert_array_equal(data["pose_body"], params["body_pose"].reshape(NUM_FRAMES, 63))
    np.testing.assert_array_equal(data["pose_jaw"], params["jaw_pose"])
    np.testing.assert_array_equal(data["pose_eye"], np.concatenate([params["leye_pose"], params["reye_pose"]], 1))
    hands = np.concatenate([params["left_hand_pose"].reshape(NUM_FRAMES, 45) + mean,
                            params["right_hand_pose"].reshape(NUM_FRAMES, 45) + mean[::-1]], 1)
    np.testing.assert_allclose(data["pose_hand"], hands, atol=1e-15)
    # AMASS's SMPL-X order of the parts is that of poses
    parts = [data[key] for key in ("root_orient", "pose_body", "pose_jaw", "pose_eye", "pose_hand")]
    np.testing.assert_array_equal(np.concatenate(parts, 1), data["poses"])
    num_betas = int(data["num_betas"])
    assert num_betas == len(params["betas"])
    np.testing.assert_array_equal(data["betas"][:num_betas], params["betas"])
    assert float(data["mocap_time_length"]) == pytest.approx(NUM_FRAMES / FPS)


def test_model_provenance(written, tmp_path):
    data, params, _ = written
    assert str(data["model_name"]) == "SMPLX_NEUTRAL.npz"
    assert str(data["model_sha256"]) == SHA
    assert str(data["model_family"]) == "smplx"
    bundled = hashlib.sha256(bundled_model_path().read_bytes()).hexdigest()
    save_amass(tmp_path / "open.npz", params=params, gender="neutral", fps=FPS, model_name="open_smplx.npz",
               model_sha256=bundled)
    with np.load(tmp_path / "open.npz") as open_data:
        assert str(open_data["model_family"]) == "smplx-jax open model"
    save_amass(tmp_path / "bare.npz", params=params, gender="neutral", fps=FPS)
    with np.load(tmp_path / "bare.npz") as bare:
        assert "model_sha256" not in bare.files and "root_orient" in bare.files


def test_errors(tmp_path):
    params = make_params()
    with pytest.raises(ValueError, match=r"model_sha256: 'abc' found, expected 64 lowercase hexadecimal digits"):
        save_amass(tmp_path / "a.npz", params=params, gender="neutral", fps=FPS, model_sha256="abc")
    with pytest.raises(ValueError, match=r"fps: 0.0 found, expected a positive frame rate"):
        save_amass(tmp_path / "a.npz", params=params, gender="neutral", fps=0.0)
    assert not (tmp_path / "a.npz").exists()
