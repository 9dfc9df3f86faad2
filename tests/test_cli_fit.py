"""`smplx-jax fit` on files written by `smplx-jax demo` (one shared small fit: JAX compilation dominates)."""

from __future__ import annotations

import contextlib
import io
import os

import jax
import numpy as np
import pytest

from smplx_jax import Cameras
from smplx_jax.cli import main
from smplx_jax.io import load_cameras, save_cameras

NUM_CAMERAS, NUM_FRAMES = 3, 12
DEMO_ARGS = ("--cameras", str(NUM_CAMERAS), "--frames", str(NUM_FRAMES), "--no-video", "--quiet")
MAX_MEAN_REPROJECTION_PX = 30.0
"""Plausibility bound: 2.5 px noise, 5% gross outliers and a swapped view leave a mean body error well under this."""
MAX_BODY_MPJPE_M = 0.05

_DEMO = {}


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of one CLI call, run as a user runs it: JAX's default float32 (conftest turns
    x64 on), the persistent compilation cache off (tests stay hermetic)."""
    out, err = io.StringIO(), io.StringIO()
    previous = os.environ.get("SMPLX_JAX_CACHE")
    os.environ["SMPLX_JAX_CACHE"] = "off"
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), jax.enable_x64(False):
            code = main(argv)
    finally:
        if previous is None:
            del os.environ["SMPLX_JAX_CACHE"]
        else:
            os.environ["SMPLX_JAX_CACHE"] = previous
    return code, out.getvalue(), err.getvalue()


def demo_run(tmp_path_factory) -> dict:
    """One small `smplx-jax demo` per test session, shared by this module and test_demo.py."""
    if not _DEMO:
        folder = tmp_path_factory.mktemp("demo")
        code, out, err = run_cli(["demo", "--out", str(folder), *DEMO_ARGS])
        _DEMO.update(code=code, out=out, err=err, folder=folder)
    return _DEMO


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    result = demo_run(tmp_path_factory)
    assert result["code"] == 0, result["err"]
    return result


@pytest.fixture(scope="module")
def fitted(demo, tmp_path_factory):
    """`smplx-jax fit` on the demo's keypoints and calibration (same shapes as the demo's fit: no recompilation)."""
    out = tmp_path_factory.mktemp("fit") / "out"
    folder = demo["folder"]
    code, stdout, stderr = run_cli(["fit", "--calib", str(folder / "calibration.json"),
                                    "--keypoints", str(folder / "keypoints.npz"), "--out", str(out), "--quiet"])
    assert code == 0, stderr
    return out, stdout


def test_fit_writes_documented_keys(fitted, demo):
    out, stdout = fitted
    with np.load(out / "fit.npz") as fit:
        keys = set(fit.files)
        joints, error = fit["joints"], fit["reprojection_error_px"]
        swapped, interpolated = fit["extra/swapped"], fit["extra/interpolated"]
        frame_index = fit["extra/frame_index"]
    expected = {"betas", "expression", "global_orient", "transl", "body_pose", "jaw_pose", "leye_pose", "reye_pose",
                "left_hand_pose", "right_hand_pose", "joints", "reprojection_error_px", "camera_names", "fps",
                "model_name", "model_sha256", "format"}
    assert expected <= keys, f"fit.npz lacks {expected - keys}"
    assert joints.shape == (NUM_FRAMES, 127, 3)
    assert error.shape == (NUM_FRAMES, NUM_CAMERAS)
    assert swapped.shape == (NUM_CAMERAS, NUM_FRAMES) and interpolated.shape == (NUM_FRAMES,)
    np.testing.assert_array_equal(frame_index, np.arange(NUM_FRAMES))
    assert np.nanmean(error) < MAX_MEAN_REPROJECTION_PX, f"mean reprojection error {np.nanmean(error):.1f} px"
    with np.load(demo["folder"] / "gt.npz") as gt:
        mpjpe = np.linalg.norm(joints[:, :55] - gt["joints"][:, :55], axis=-1).mean()
    assert mpjpe < MAX_BODY_MPJPE_M, f"body MPJPE {1000 * mpjpe:.1f} mm"
    with np.load(out / "amass.npz") as amass:
        assert amass["poses"].shape == (NUM_FRAMES, 165) and amass["trans"].shape == (NUM_FRAMES, 3)
    assert load_cameras(out / "calibration.json").names == ("cam01", "cam02", "cam03")
    for text in ("fitted 12 frames x 3 views", "reprojection error", "frames/s", "swaps repaired", "interpolated"):
        assert text in stdout, f"summary lacks {text!r}:\n{stdout}"


def test_fit_by_order_with_other_names_and_glb(demo, tmp_path):
    folder = demo["folder"]
    cameras = load_cameras(folder / "calibration.json")
    renamed = Cameras(tuple(f"int_{name}_img" for name in cameras.names), cameras.image_size, cameras.K,
                      cameras.dist, cameras.R, cameras.t)
    save_cameras(renamed, tmp_path / "calib.json")
    code, stdout, stderr = run_cli(["fit", "--calib", str(tmp_path / "calib.json"),
                                    "--keypoints", str(folder / "keypoints.npz"), "--out", str(tmp_path / "out"),
                                    "--by-order", "--glb", "--quiet"])
    assert code == 0, stderr
    assert (tmp_path / "out" / "fit.glb").stat().st_size > 0
    assert (tmp_path / "out" / "fit.glb").read_bytes()[:4] == b"glTF"


def _one_error_line(code: int, stderr: str, *fragments: str, command: str = "fit") -> None:
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line, got:\n{stderr}"
    assert lines[0].startswith(f"smplx-jax {command}: error: ")
    for fragment in fragments:
        assert fragment in lines[0], f"{fragment!r} not in {lines[0]!r}"


def test_missing_keypoint_file(demo, tmp_path):
    missing = tmp_path / "nothing.npz"
    code, _, stderr = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"),
                               "--keypoints", str(missing), "--out", str(tmp_path / "out")])
    _one_error_line(code, stderr, str(missing))
    assert not (tmp_path / "out").exists()


def test_missing_calibration(demo, tmp_path):
    code, _, stderr = run_cli(["fit", "--calib", str(tmp_path / "calib.toml"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(tmp_path / "out")])
    _one_error_line(code, stderr, "calib.toml")


def test_camera_names_not_in_calibration(demo, tmp_path):
    cameras = load_cameras(demo["folder"] / "calibration.json")
    save_cameras(Cameras(("left", "middle", "right"), cameras.image_size, cameras.K, cameras.dist, cameras.R,
                         cameras.t), tmp_path / "calib.json")
    code, _, stderr = run_cli(["fit", "--calib", str(tmp_path / "calib.json"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(tmp_path / "out")])
    _one_error_line(code, stderr, "cam01", "do not pair with those of the calibration", "--by-order")


@pytest.mark.parametrize("frames", ["5:500", "8:3", "x:4", "-2:4", "12:"])
def test_wrong_frame_range(demo, tmp_path, frames):
    code, _, stderr = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(tmp_path / "out"),
                               f"--frames={frames}"])
    _one_error_line(code, stderr, f"--frames {frames}")


def test_unknown_camera_option(demo, tmp_path):
    code, _, stderr = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(tmp_path / "out"),
                               "--cameras", "cam01,cam09"])
    _one_error_line(code, stderr, "cam09")


def test_failed_fit_leaves_existing_fit_untouched(demo, tmp_path, monkeypatch):
    import smplx_jax

    def failing_fit(*args, **kwargs):
        raise ValueError("keypoints: nothing to fit (simulated failure)")

    monkeypatch.setattr(smplx_jax, "fit", failing_fit)
    out = tmp_path / "out"
    out.mkdir()
    (out / "fit.npz").write_bytes(b"an earlier good fit")
    code, _, stderr = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(out), "--quiet"])
    _one_error_line(code, stderr, "simulated failure")
    assert (out / "fit.npz").read_bytes() == b"an earlier good fit"
    assert sorted(p.name for p in out.iterdir()) == ["fit.npz"]


@pytest.mark.parametrize("command", ["fit", "demo"])
def test_out_under_a_file_fails_before_fitting(demo, tmp_path, monkeypatch, command):
    """`--out afile.txt/sub` is refused up front (it used to fail with NotADirectoryError after the whole fit)."""
    import smplx_jax

    calls = []
    monkeypatch.setattr(smplx_jax, "fit", lambda *args, **kwargs: calls.append(args))
    blocker = tmp_path / "afile.txt"
    blocker.write_text("not a folder")
    out = blocker / "sub"
    if command == "fit":
        argv = ["fit", "--calib", str(demo["folder"] / "calibration.json"),
                "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(out), "--quiet"]
    else:
        argv = ["demo", "--out", str(out), *DEMO_ARGS]
    code, _, stderr = run_cli(argv)
    _one_error_line(code, stderr, f"--out {out}", f"lies under {blocker}, which is a file", command=command)
    assert not calls, "the fit ran before the output folder was checked"
    assert blocker.read_text() == "not a folder"


def test_unusable_fit_is_flagged_and_exits_3(demo, tmp_path):
    """Two cameras' rotations exchanged: the fit is written but flagged unusable in fit.npz, the summary says so and
    the exit code is 3; `--accept-poor` exits 0 with the same flag."""
    import json

    from smplx_jax.io import load_fit

    cameras = load_cameras(demo["folder"] / "calibration.json")
    rotations = np.asarray(cameras.R).copy()
    rotations[[0, 1]] = rotations[[1, 0]]
    save_cameras(Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist, rotations, cameras.t),
                 tmp_path / "calib.json")
    argv = ["fit", "--calib", str(tmp_path / "calib.json"), "--keypoints", str(demo["folder"] / "keypoints.npz"),
            "--quiet"]
    code, stdout, stderr = run_cli([*argv, "--out", str(tmp_path / "out")])
    assert code == 3, stderr
    assert "fit quality: unusable" in stdout
    assert stderr.strip().splitlines()[-1].startswith("smplx-jax fit: error: the fit is unusable")
    quality = json.loads(str(load_fit(tmp_path / "out" / "fit.npz")["extra"]["quality"]))
    assert quality["verdict"] == "unusable" and quality["warnings"]
    code, stdout, _ = run_cli([*argv, "--out", str(tmp_path / "accepted"), "--accept-poor"])
    assert code == 0 and "fit quality: unusable" in stdout


def test_good_fit_says_so(fitted):
    _, stdout = fitted
    assert "fit quality: good" in stdout


def test_landmarks_from_an_earlier_fit(fitted, demo, tmp_path):
    """`--landmarks-from FIT` reuses the offsets that fit learnt (kept fixed: the same values come out)."""
    from smplx_jax.io import load_fit

    out, _ = fitted
    learnt = load_fit(out / "fit.npz")["extra"]["landmark_offsets"]
    assert learnt.shape == (33, 3) and np.isfinite(learnt).any()
    code, _, stderr = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(tmp_path / "again"),
                               "--landmarks-from", str(out / "fit.npz"), "--quiet"])
    assert code == 0, stderr
    reused = load_fit(tmp_path / "again" / "fit.npz")["extra"]["landmark_offsets"]
    np.testing.assert_allclose(reused, learnt, atol=1e-6)


def test_landmarks_from_a_file_without_offsets(fitted, demo, tmp_path):
    out, _ = fitted
    with np.load(out / "fit.npz") as data:
        kept = {key: data[key] for key in data.files if key != "extra/landmark_offsets"}
    np.savez(tmp_path / "old.npz", **kept)
    code, _, stderr = run_cli(["fit", "--calib", str(demo["folder"] / "calibration.json"),
                               "--keypoints", str(demo["folder"] / "keypoints.npz"), "--out", str(tmp_path / "out"),
                               "--landmarks-from", str(tmp_path / "old.npz")])
    _one_error_line(code, stderr, "--landmarks-from", "old.npz", "extra/landmark_offsets")


def test_fit_writes_a_report_picture(fitted):
    """report.png beside fit.npz: a picture (error per view over the frames, stage costs, betas)."""
    import cv2

    out, stdout = fitted
    image = cv2.imread(str(out / "report.png"))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 600
    assert image.std() > 10, "the picture is blank"
    assert str(out / "report.png") in stdout
