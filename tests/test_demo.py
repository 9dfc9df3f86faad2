"""`smplx-jax demo` (small options, the fit shared with test_cli_fit.py) and the argument errors of `run`."""

from __future__ import annotations

import json
import types
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_cli_fit import NUM_CAMERAS, NUM_FRAMES, demo_run, run_cli

from smplx_jax.io import load_cameras, load_keypoints

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "pose2sim_demo"
"""The shared real sequence, next to the repository (``../shared``), as in CI."""
MAX_BODY_MPJPE_MM = 50.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    result = demo_run(tmp_path_factory)
    assert result["code"] == 0, result["err"]
    return result


def test_demo_writes_its_files_and_prints_metrics(demo):
    folder = demo["folder"]
    for name in ("fit.npz", "gt.npz", "keypoints.npz", "calibration.json", "amass.npz", "contact_sheet.png",
                 "metrics.json"):
        assert (folder / name).stat().st_size > 0, f"{name} missing"
    assert not (folder / "overlay.mp4").exists(), "--no-video still wrote the video"
    assert load_keypoints(folder / "keypoints.npz").body.shape == (NUM_CAMERAS, NUM_FRAMES, 33, 3)
    assert len(load_cameras(folder / "calibration.json").names) == NUM_CAMERAS
    sheet = cv2.imread(str(folder / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 0
    for text in ("MPJPE", "PA-MPJPE", "left_hand", "reprojection error", "frames/s", "swap"):
        assert text in demo["out"], f"demo output lacks {text!r}:\n{demo['out']}"
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["groups"]["body"]["mpjpe_mm"] < MAX_BODY_MPJPE_MM
    assert set(metrics["reprojection_error_px"]) == {"cam01", "cam02", "cam03"}


def test_overlay_video(demo, tmp_path):
    """The overlay writer on the demo's fit (ground-truth meshes stand in for the fitted ones)."""
    import smplx_jax
    from smplx_jax.cli._demo import write_overlay_video

    folder = demo["folder"]
    with np.load(folder / "fit.npz") as fit, np.load(folder / "gt.npz") as gt:
        result = types.SimpleNamespace(num_frames=NUM_FRAMES, fps=float(fit["fps"]), joints=fit["joints"],
                                       reprojection_error_px=fit["reprojection_error_px"],
                                       swapped=fit["extra/swapped"])
        vertices = gt["vertices"]
    model = smplx_jax.load_model()
    written = write_overlay_video(tmp_path / "overlay.mp4", result, load_cameras(folder / "calibration.json"),
                                  load_keypoints(folder / "keypoints.npz"), vertices, np.asarray(model.faces),
                                  quiet=True)
    capture = cv2.VideoCapture(str(tmp_path / "overlay.mp4"))
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = capture.read()
    capture.release()
    assert written == NUM_FRAMES and count == NUM_FRAMES and ok
    assert frame.std() > 5, "the video frames are blank"
    from smplx_jax.viz import video_codec

    assert video_codec(tmp_path / "overlay.mp4") == "h264", "the demo's overlay is not H.264 (browsers need it)"


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--cameras", "1"], "--cameras 1"),
    (["--frames", "2"], "--frames 2"),
    (["--noise", "-1"], "--noise -1"),
    (["--held-out", "cam01"], "--real"),
    (["--real", "/nonexistent/folder"], "/nonexistent/folder"),
])
def test_demo_bad_options(tmp_path, argv, fragment):
    code, _, stderr = run_cli(["demo", "--out", str(tmp_path / "out"), *argv])
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1 and fragment in stderr, stderr


def test_run_missing_video(tmp_path):
    code, _, stderr = run_cli(["run", "--calib", str(SHARED / "calibration" / "Calib_scene.toml"),
                               "--videos", str(tmp_path / "cam01.mp4"), str(tmp_path / "cam02.mp4"),
                               "--out", str(tmp_path / "out")])
    assert code == 2 and "cam01.mp4" in stderr and len(stderr.strip().splitlines()) == 1, stderr


@pytest.mark.skipif(not SHARED.is_dir(), reason="needs the shared Pose2Sim sequence")
@pytest.mark.parametrize(("extra", "fragment"), [
    ([], "--by-order"),  # video names cam01, cam02 pair with none of north, east, south, west
    (["--by-order"], "the same number"),  # 2 videos, 4 calibrated cameras
    (["--frames", "9:3"], "--frames"),
    (["--iterations", "0"], "--iterations"),
])
def test_run_argument_errors(tmp_path, extra, fragment):
    """Refused before detection. The calibration's cameras carry names that no pairing rule pairs with the videos'
    (the TOML's own int_cam01_img.. pair with cam01.. since the one camera-pairing rule)."""
    from smplx_jax import Cameras
    from smplx_jax.io import load_cameras, save_cameras

    cameras = load_cameras(SHARED / "calibration" / "Calib_scene.toml")
    calibration = tmp_path / "other_names.json"
    save_cameras(Cameras(("north", "east", "south", "west"), cameras.image_size, cameras.K, cameras.dist, cameras.R,
                         cameras.t), calibration)
    videos = [str(SHARED / "videos" / f"cam0{i}.mp4") for i in (1, 2)]
    code, _, stderr = run_cli(["run", "--calib", str(calibration), "--videos", *videos, "--out", str(tmp_path / "out"),
                               *extra])
    assert code == 2 and fragment in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert not (tmp_path / "out" / "keypoints.npz").exists(), "detection ran despite the bad arguments"
