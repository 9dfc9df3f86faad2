"""`render_fit` (what `smplx-jax render` and `run` call): H.264 output, videos and calibration paired with the fit's
cameras like `fit` pairs them, and refused when they are not the fit's; frames drawn in parallel; the layout; the
video writer; the fit report.

The rig (`fit_rig.py`): the bundled model moving for a few frames, three portrait cameras, exact detections, a fit
file holding the true parameters, and plain videos.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from fit_rig import IMAGE_SIZE

NUM_FRAMES = 6
FPS = 30.0
EXACT_PX = 1.5
"""Exact detections (the model's own landmarks projected): the reprojection check must find about 0 px (float32
posing, the videos' camera model equal to the fit's)."""


def _write_video(path: Path, num_frames: int, fps: float, size=IMAGE_SIZE) -> Path:
    from smplx_jax.viz import VideoWriter

    with VideoWriter(path, fps) as writer:
        for frame in range(num_frames):
            writer.write(np.full((size[1], size[0], 3), 40 + 8 * frame, np.uint8))
    return path


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from fit_rig import make_rig

    rig = make_rig(tmp_path_factory.mktemp("render_fit"), num_frames=NUM_FRAMES, fps=FPS)
    rig["videos"] = [_write_video(rig["folder"] / f"{name}.mp4", NUM_FRAMES + 1, FPS) for name in rig["cameras"].names]
    return rig


def _calibration(rig, tmp_path, name: str, cameras) -> Path:
    from smplx_jax.io import save_cameras

    path = tmp_path / name
    save_cameras(cameras, path)
    return path


@pytest.mark.slow  # poses the bundled model (compiles its forward pass)
def test_render_writes_h264_and_finds_exact_detections(rig, tmp_path, capfd):
    from smplx_jax.cli._render import render_fit
    from smplx_jax.viz import video_codec

    out = tmp_path / "overlay.mp4"
    summary = render_fit(rig["fit"], rig["calib"], rig["videos"], out=out, keypoints=rig["keypoints"], workers=2)
    assert summary.frames == NUM_FRAMES and summary.views == rig["cameras"].names
    assert video_codec(out) == "h264"
    capture = cv2.VideoCapture(str(out))
    frames = 0
    while capture.read()[0]:
        frames += 1
    width, height = capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT)
    capture.release()
    assert frames == NUM_FRAMES
    assert (width, height) == (3 * IMAGE_SIZE[0], IMAGE_SIZE[1])  # three portrait views in one row (nearest 16:9)
    assert summary.reprojection_px is not None and max(summary.reprojection_px) < EXACT_PX
    progress = capfd.readouterr().err
    assert f"render [" in progress and f"{NUM_FRAMES}/{NUM_FRAMES} frames" in progress and "frames/s" in progress


@pytest.mark.slow  # poses the bundled model (compiles its forward pass)
def test_render_by_order_like_fit(rig, tmp_path, capsys):
    import shutil

    from smplx_jax import cli
    from smplx_jax.cameras import Cameras
    from smplx_jax.cli._render import render_fit

    cameras = rig["cameras"]
    renamed = Cameras(tuple(f"side_{name}" for name in cameras.names), cameras.image_size, cameras.K,
                      cameras.dist, cameras.R, cameras.t)  # names that do not pair (int_cam01_img would)
    calib = _calibration(rig, tmp_path, "scene.json", renamed)
    with pytest.raises(ValueError, match=r"the fit .* \['cam01', 'cam02', 'cam03'\] do not pair.*--by-order"):
        render_fit(rig["fit"], calib, rig["videos"], png=tmp_path / "a.png")
    videos = [tmp_path / f"view{i}.mp4" for i in range(3)]
    for source, target in zip(rig["videos"], videos):
        shutil.copy(source, target)
    with pytest.raises(ValueError, match=r"videos \(file names without suffix\) \['view0', 'view1', 'view2'\] do not pair"):
        render_fit(rig["fit"], rig["calib"], videos, png=tmp_path / "a.png")
    args = ["render", "--fit", str(rig["fit"]), "--calib", str(calib), "--videos", *map(str, videos),
            "--png", str(tmp_path / "b.png"), "--by-order", "--keypoints", str(rig["keypoints"])]
    assert cli.main(args) == 0, capsys.readouterr().err
    assert cv2.imread(str(tmp_path / "b.png")).shape == (IMAGE_SIZE[1], 3 * IMAGE_SIZE[0], 3)


def test_render_by_order_needs_the_fit_s_camera_count(rig, tmp_path):
    from smplx_jax.cli._render import render_fit

    calib = _calibration(rig, tmp_path, "two.json", rig["cameras"].select(rig["cameras"].names[:2]))
    with pytest.raises(ValueError, match=r"--by-order\): the calibration .* has 2 cameras .* the fit .* 3"):
        render_fit(rig["fit"], calib, rig["videos"], png=tmp_path / "a.png", by_order=True)
    with pytest.raises(ValueError, match=r"--by-order: 2 videos .* for the fit's 3 cameras"):
        render_fit(rig["fit"], rig["calib"], rig["videos"][:2], png=tmp_path / "a.png", by_order=True)


@pytest.mark.slow  # poses the bundled model (compiles its forward pass)
def test_render_refuses_cameras_in_another_order(rig, tmp_path):
    """Issue 15 item 4: two cameras' poses exchanged (names kept) reproject the body far off the detections."""
    from smplx_jax.cameras import Cameras
    from smplx_jax.cli._render import render_fit

    cameras = rig["cameras"]
    order = np.array([1, 0, 2])
    swapped = Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist, np.asarray(cameras.R)[order],
                      np.asarray(cameras.t)[order])
    calib = _calibration(rig, tmp_path, "swapped.json", swapped)
    with pytest.raises(ValueError, match=r"reprojects far from the detections .* cam01 \d+ px \(the fit recorded 1.0 px"):
        render_fit(rig["fit"], calib, rig["videos"], png=tmp_path / "a.png", keypoints=rig["keypoints"])
    assert not (tmp_path / "a.png").exists()


def test_render_refuses_a_calibration_that_does_not_see_the_body(rig, tmp_path):
    from smplx_jax.cameras import Cameras
    from smplx_jax.cli._render import render_fit

    cameras = rig["cameras"]
    turn = np.diag([-1.0, 1.0, -1.0])  # half a turn about each camera's own y axis: it looks away from the body
    away = Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist,
                   np.einsum("ij,cjk->cik", turn, np.asarray(cameras.R)), np.asarray(cameras.t) @ turn.T)
    calib = _calibration(rig, tmp_path, "away.json", away)
    with pytest.raises(ValueError, match=r"does not see the fitted body: .*cam01 \(0 % of frames\)"):
        render_fit(rig["fit"], calib, rig["videos"], png=tmp_path / "a.png")


def test_render_refuses_videos_at_another_frame_rate(rig, tmp_path):
    from smplx_jax.cli._render import render_fit

    videos = [_write_video(tmp_path / f"{name}.mp4", 3, 25.0) for name in rig["cameras"].names]
    with pytest.raises(ValueError, match=r"cam01.mp4: 25 frames/s, but the fit .* is at 30 frames/s"):
        render_fit(rig["fit"], rig["calib"], videos, png=tmp_path / "a.png")


@pytest.mark.parametrize(("options", "message"), [
    ({}, "nothing to write"),
    ({"out": "x.avi"}, "expected a .mp4 file name"),
    ({"png": "x.png", "report": "r.jpg"}, r"--report .*r.jpg: expected a .png"),
    ({"png": "x.png", "workers": 0}, "--workers 0: expected at least 1"),
    ({"png": "x.png", "columns": 0}, "--columns 0: expected at least 1"),
    ({"png": "x.png", "keypoints_start": -1}, "--keypoints-start -1"),
])
def test_render_option_errors(rig, tmp_path, options, message):
    from smplx_jax.cli._render import render_fit

    options = {key: tmp_path / value if isinstance(value, str) else value for key, value in options.items()}
    with pytest.raises(ValueError, match=message):
        render_fit(rig["fit"], rig["calib"], rig["videos"], **options)


def test_render_report(rig, tmp_path):
    from smplx_jax.cli._render import render_fit

    report = tmp_path / "report.png"
    summary = render_fit(rig["fit"], rig["calib"], rig["videos"], png=tmp_path / "still.png", frame=2,
                         report=report)
    assert report in summary.written
    picture = cv2.imread(str(report))
    assert picture is not None and picture.shape[1] > 800 and picture.std() > 10


# ---- pieces -------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("views", "aspect", "columns"), [
    (4, 9 / 16, 4), (4, 16 / 9, 2), (1, 9 / 16, 1), (3, 9 / 16, 3), (2, 4 / 3, 2), (9, 16 / 9, 3), (8, 9 / 16, 6),  # 8 portrait: 6 x 2 is 1.69:1
])
def test_grid_columns_nearest_16_9(views, aspect, columns):
    from smplx_jax.viz import grid_columns

    assert grid_columns(views, aspect) == columns


def test_frames_drawn_in_parallel_equal_serial():
    import trimesh

    from smplx_jax.viz import OverlayFrame, OverlayStyle, draw_overlays

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    K = np.array([[300.0, 0.0, 79.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])
    style = OverlayStyle(names=("a", "b"), K=np.stack([K, K]), dist=np.zeros((2, 5)), R=np.stack([np.eye(3)] * 2),
                         t=np.array([[0.0, 0.0, 3.0], [0.2, 0.0, 3.5]]), faces=np.asarray(sphere.faces),
                         cell_width=80, columns=2, last_frame=5)
    rng = np.random.default_rng(0)
    frames = [OverlayFrame(number=f, images=tuple(rng.integers(0, 255, (240, 160, 3), np.uint8) for _ in range(2)),
                           vertices=np.asarray(sphere.vertices) + [0.02 * f, 0.0, 0.0],
                           points=np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]), errors=np.array([1.0, np.nan]))
              for f in range(6)]
    serial = list(draw_overlays(style, frames, workers=1))
    parallel = list(draw_overlays(style, frames, workers=3))
    assert len(serial) == len(parallel) == 6
    for a, b in zip(serial, parallel):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(serial[0], serial[5])  # the sphere moved


def test_video_writer_pads_odd_sizes_and_checks_frames(tmp_path):
    from smplx_jax.viz import VideoWriter, video_codec

    path = tmp_path / ".temporary-name"  # the container is MP4 whatever the name (atomic_write's temporaries)
    with VideoWriter(path, 12.5) as writer:
        for value in (60, 120, 180):
            writer.write(np.full((31, 45, 3), value, np.uint8))
        with pytest.raises(ValueError, match=r"frame 3 is 44x30, the first was 46x32"):
            writer.write(np.zeros((30, 44, 3), np.uint8))
        with pytest.raises(ValueError, match=r"expected \(H, W, 3\) uint8 BGR"):
            writer.write(np.zeros((31, 45), np.uint8))
    assert video_codec(path) == "h264"
    capture = cv2.VideoCapture(str(path))
    ok, frame = capture.read()
    assert ok and frame.shape == (32, 46, 3)  # padded to even sides for 4:2:0
    assert abs(capture.get(cv2.CAP_PROP_FPS) - 12.5) < 1e-6
    assert abs(int(frame[10, 10, 0]) - 60) <= 6  # lossy (4:2:0, limited range), but close
    capture.release()
    with pytest.raises(ValueError, match="fps: 0"):
        VideoWriter(tmp_path / "x.mp4", 0.0)


def test_video_codec_errors(tmp_path):
    from smplx_jax.viz import video_codec

    with pytest.raises(FileNotFoundError, match="does not exist"):
        video_codec(tmp_path / "missing.mp4")
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"not a video" * 100)
    with pytest.raises(ValueError, match="garbage.mp4: FFmpeg cannot read it"):
        video_codec(garbage)


def test_resize_image_matches_area_average():
    from smplx_jax.viz._render import resize_image

    y, x = np.mgrid[0:1920, 0:1080]
    image = np.stack([(x / 5) % 255, (y / 7) % 255, (x + y) / 12 % 255], axis=-1).astype(np.uint8)
    fast = resize_image(image, (480, 853))
    reference = cv2.resize(image, (480, 853), interpolation=cv2.INTER_AREA)
    assert fast.shape == reference.shape
    assert np.abs(fast.astype(int) - reference.astype(int)).mean() < 1.5


def test_report_errors():
    from smplx_jax.viz import plot_fit_report

    with pytest.raises(ValueError, match=r"errors: shape \(4, 2\) found, expected \(F, 3\)"):
        plot_fit_report(np.zeros((4, 2)), ["a", "b", "c"])
    with pytest.raises(ValueError, match=r"frame_numbers: shape \(3,\) found, expected \(4,\)"):
        plot_fit_report(np.zeros((4, 1)), ["a"], frame_numbers=np.arange(3))


def test_report_draws_the_stages():
    from smplx_jax.viz import StageCost, plot_fit_report

    errors = np.column_stack([np.linspace(5, 10, 20), np.full(20, np.nan)])
    plain = plot_fit_report(errors, ["a", "b"])
    staged = plot_fit_report(errors, ["a", "b"], betas=np.linspace(-1, 1, 10),
                             stages=[StageCost("start", 1e6, 1e3, 12, 1.5), StageCost("joint", 5e4, 2e3, 30, 2.0)],
                             swapped=np.zeros((2, 20), bool), interpolated=np.arange(20) == 4)
    a = cv2.imdecode(np.frombuffer(plain, np.uint8), cv2.IMREAD_COLOR)
    b = cv2.imdecode(np.frombuffer(staged, np.uint8), cv2.IMREAD_COLOR)
    assert a.shape == b.shape  # one figure size
    # The extra panels put ink in the right part of the page, which the single panel spans with its plot only.
    right = slice(int(0.8 * a.shape[1]), None)
    assert (b[:, right] < 128).sum() > (a[:, right] < 128).sum()


def test_stage_costs_from_fit_extras():
    from smplx_jax.cli._plots import stage_costs

    assert stage_costs({}) == []
    stages = stage_costs({"stage_names": np.array(["start", "joint"]), "stage_initial_cost": np.array([4.0, 3.0]),
                          "stage_cost": np.array([2.0, 1.0]), "stage_steps": np.array([5, 7])})
    assert [dataclasses.astuple(s) for s in stages] == [("start", 4.0, 2.0, 5, 0.0), ("joint", 3.0, 1.0, 7, 0.0)]
    with pytest.raises(ValueError, match=r"extra/stage_cost: shape \(3,\) found, expected \(2,\)"):
        stage_costs({"stage_names": np.array(["a", "b"]), "stage_initial_cost": np.ones(2),
                     "stage_cost": np.ones(3)})


@pytest.mark.slow  # poses the bundled model (compiles its forward pass)
def test_render_check_skips_the_view_frames_the_fit_found_swapped(rig, tmp_path):
    """A still of a frame where one view's labels were swapped (its detections far off the body) is not refused:
    the check leaves out the view-frames the fit marked swapped, and spreads over the fit's frames."""
    import dataclasses as dc

    from smplx_jax.cli._render import render_fit
    from smplx_jax.io import load_fit, load_keypoints, save_fit, save_keypoints

    detected = load_keypoints(rig["keypoints"])
    body = detected.body.copy()
    body[0, :4, :, :2] += 150.0  # cam01, frames 0-3: far off the body (as mirrored labels are)
    save_keypoints(dc.replace(detected, body=body), tmp_path / "keypoints.npz")
    with pytest.raises(ValueError, match=r"reprojects far from the detections .* cam01"):
        render_fit(rig["fit"], rig["calib"], rig["videos"], png=tmp_path / "a.png", frame=1,
                   keypoints=tmp_path / "keypoints.npz")
    fitted = load_fit(rig["fit"])
    swapped = np.zeros((3, NUM_FRAMES), bool)
    swapped[0, :4] = True
    save_fit(tmp_path / "fit.npz", params=fitted["params"], joints=fitted["joints"],
             reprojection_error_px=fitted["reprojection_error_px"], camera_names=fitted["camera_names"],
             fps=fitted["fps"], model_name=fitted["model_name"], model_sha256=fitted["model_sha256"],
             extra={**fitted["extra"], "swapped": swapped})
    summary = render_fit(tmp_path / "fit.npz", rig["calib"], rig["videos"], png=tmp_path / "b.png", frame=1,
                         keypoints=tmp_path / "keypoints.npz")
    assert summary.reprojection_px is not None and max(summary.reprojection_px) < EXACT_PX
