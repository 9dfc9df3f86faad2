"""The Pose2Sim side of ``benchmarks/peer_pose2sim.py``: our keypoints written as a Pose2Sim project, Pose2Sim's own
triangulation and filtering run on it, and its Y-up TRC read back into our Z-up world.

The reference is geometric: known 3D points moving slowly, projected into three ideal pinhole cameras by
``cv2.projectPoints`` (Pose2Sim's default ignores lens distortion), must come back where they were. A wrong landmark
order, camera pairing or axis conversion moves them by decimetres. Skips when pose2sim is not installed (the optional
``peer`` extra plus ``pip install --no-deps pose2sim==0.10.49``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

from smplx_jax.evaluation import ring_cameras

pytest.importorskip("Pose2Sim", reason="pose2sim is not installed (pip install -e '.[peer]' && pip install --no-deps "
                                       "pose2sim==0.10.49)")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import peer_pose2sim  # noqa: E402

NUM_FRAMES = 20
FPS = 60.0
SEED = 5
ROUND_TRIP_TOL_M = 2e-3
"""Exact pixels, so triangulation is exact; the Butterworth filter (6 Hz at 60 fps) and the 6-decimal TRC change a
0.5 Hz motion by well under a millimetre."""
MISSED = (27, 14)
"""(landmark, frame) with confidence 0 in every view: Pose2Sim cannot triangulate it and interpolates it."""


@pytest.fixture(scope="module")
def rig():
    """Three ideal pinholes (no distortion), a 33-point cloud swaying 5 cm at 0.5 Hz, its pixels (C, F, 33, 3)."""
    cameras = ring_cameras(3, distortion=False, seed=SEED, dtype=jnp.float64)
    rng = np.random.default_rng(SEED)
    rest = np.stack([rng.uniform(-0.3, 0.3, 33), rng.uniform(-0.3, 0.3, 33), rng.uniform(0.2, 1.7, 33)], -1)
    sway = 0.05 * np.sin(2 * np.pi * 0.5 * np.arange(NUM_FRAMES) / FPS)
    points = rest[None] + np.stack([sway, 0.5 * sway, np.zeros_like(sway)], -1)[:, None]  # (F, 33, 3)
    body = np.empty((3, NUM_FRAMES, 33, 3))
    for c in range(3):
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c]))
        pixels, _ = cv2.projectPoints(points.reshape(-1, 3), rvec, np.asarray(cameras.t[c]), np.asarray(cameras.K[c]),
                                      np.zeros(5))
        body[c, ..., :2] = pixels.reshape(NUM_FRAMES, 33, 2)
    body[..., 2] = 0.9
    landmark, frame = MISSED
    body[:, frame, landmark] = 0.0
    return cameras, body, points


@pytest.fixture(scope="module")
def triangulated(rig, tmp_path_factory):
    cameras, body, _ = rig
    project = peer_pose2sim.write_project(tmp_path_factory.mktemp("pose2sim") / "peer", cameras, body)
    run = peer_pose2sim.run_pose2sim(project, FPS)
    return project, run, peer_pose2sim.read_trc_points(run["trc"], NUM_FRAMES)


def test_blazepose_order_is_mediapipe_body_11_to_32_plus_face():
    order = peer_pose2sim.blazepose_order()
    indices = [index for _, index in order]
    assert len(set(indices)) == len(indices)
    assert set(range(11, 33)) <= set(indices), "Pose2Sim's BLAZEPOSE must triangulate every scored landmark 11-32"
    names = dict((index, name) for name, index in order)
    assert (names[11], names[12], names[27], names[32]) == ("LShoulder", "RShoulder", "LAnkle", "RBigToe")


def test_project_files_hold_the_keypoints(rig, triangulated):
    import json

    _, body, _ = rig
    project, _, _ = triangulated
    data = json.loads((project / "pose" / "cam02_json" / "cam02_000007.json").read_text())
    written = np.asarray(data["people"][0]["pose_keypoints_2d"]).reshape(33, 3)
    np.testing.assert_allclose(written, body[1, 7], atol=1e-9, err_msg="cam02 frame 7 pose_keypoints_2d")


def test_pose2sim_round_trip_returns_the_points(rig, triangulated):
    _, _, truth = rig
    _, run, points = triangulated
    placed = sorted(index for _, index in peer_pose2sim.blazepose_order())
    others = [k for k in range(33) if k not in placed]
    assert np.isnan(points[:, others]).all(), "landmarks outside BLAZEPOSE must stay NaN"
    written = np.isfinite(points[:, placed]).all(axis=(1, 2))
    assert written.sum() >= NUM_FRAMES - 1, f"Pose2Sim wrote {written.sum()} of {NUM_FRAMES} frames"
    error = np.linalg.norm(points[written][:, placed] - truth[written][:, placed], axis=-1)
    assert error.max() < ROUND_TRIP_TOL_M, f"round trip off by {error.max() * 1000:.1f} mm (landmark order, camera " \
                                           f"pairing or Y-up conversion)"
    assert set(run["seconds"]) == {"triangulation", "filtering"}


def test_write_project_rejects_a_body_of_the_wrong_shape(rig, tmp_path):
    cameras, body, _ = rig
    expected = r"write_project: body: shape \(2, 20, 33, 3\) found, expected \(3, F, 33, 3\)"
    with pytest.raises(ValueError, match=expected):
        peer_pose2sim.write_project(tmp_path / "peer", cameras, body[:2])


def test_write_project_rejects_names_pose2sim_would_pair_in_another_order(rig, tmp_path):
    from smplx_jax import Cameras

    cameras, body, _ = rig
    renamed = Cameras(("cam3", "cam1", "cam2"), cameras.image_size, cameras.K, cameras.dist, cameras.R, cameras.t)
    with pytest.raises(ValueError, match=r"cameras \['cam3', 'cam1', 'cam2'\]: Pose2Sim would pair"):
        peer_pose2sim.write_project(tmp_path / "peer", renamed, body)
