"""`smplx-jax view`: the scene it builds from a fit's files (triangulated keypoints, rays, pairing, refusals), the
geometry helpers, and the page itself, loaded in headless Chromium and checked for the body where it must be.

The browser test needs Debian's Chromium (`apt-get install chromium`) and skips, saying so, where it is missing.
"""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

NUM_FRAMES = 3
TRIANGULATION_MM = 5.0
"""Exact detections triangulate to the true landmarks within this (float32 projection and posing)."""
ROOT = Path(__file__).resolve().parents[1]
BLUE_OVER_RED, BLUE_OVER_GREEN = 40, 15
"""A pixel of the body's colour (90, 160, 255) as the browser shades it: blue exceeds red and green by these."""
PANEL_WIDTH, PAGE_TOP, PAGE_BOTTOM = 350, 160, 60
"""Pixels of the page that are not the 3D view: viser's control panel (right), its notice (top left), the axes icon
(bottom left)."""


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from fit_rig import make_rig

    return make_rig(tmp_path_factory.mktemp("view"), num_frames=NUM_FRAMES)


@pytest.fixture(scope="module")
def scene(rig):
    from smplx_jax.cli._view import load_view_scene

    return load_view_scene(rig["fit"])  # calibration.json and keypoints.npz found beside it


def _tool():
    spec = importlib.util.spec_from_file_location("viewer_screenshot", ROOT / "tools" / "viewer_screenshot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow  # poses the bundled model
def test_scene_from_the_files_beside_the_fit(rig, scene):
    from smplx_jax.landmarks import PART_SLICES

    sequence = rig["sequence"]
    assert scene.num_frames == NUM_FRAMES and scene.cameras is not None
    assert scene.cameras.names == rig["cameras"].names
    assert scene.joints.shape == (NUM_FRAMES, 55, 3) and scene.parents[0] == -1
    np.testing.assert_allclose(scene.joints, sequence.joints[:, :55], atol=1e-4)  # re-posed = the fit's joints
    # Triangulated body and hand landmarks against the true 3D landmarks (an independent forward pass).
    truth = np.concatenate([sequence.mediapipe_3d[part] for part in ("body", "left_hand", "right_hand")], axis=1)
    both = np.isfinite(truth).all(-1) & np.isfinite(scene.triangulated).all(-1)
    assert both.sum() > 0.8 * np.isfinite(truth).all(-1).sum()
    error_mm = 1000 * np.linalg.norm(scene.triangulated[both] - truth[both], axis=-1)
    assert np.median(error_mm) < TRIANGULATION_MM
    # Each body ray leaves its camera centre towards the true landmark.
    assert scene.rays.shape == (3, NUM_FRAMES, PART_SLICES["body"].stop, 3)
    from smplx_jax.viz._viewer import camera_centres

    centres = camera_centres(scene.cameras)
    towards = truth[None, :, : PART_SLICES["body"].stop] - centres[:, None, None]
    towards /= np.linalg.norm(towards, axis=-1, keepdims=True)
    seen = np.isfinite(scene.rays).all(-1) & np.isfinite(towards).all(-1)
    cosine = np.einsum("...i,...i->...", scene.rays[seen], towards[seen])
    assert seen.sum() > 50 and np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() < 0.2


def test_detection_rays_invert_the_projection():
    from smplx_jax.cameras import project_np
    from smplx_jax.evaluation import ring_cameras
    from smplx_jax.viz import detection_rays
    from smplx_jax.viz._viewer import camera_centres

    cameras = ring_cameras(2, distortion=True, seed=5)  # with lens distortion
    rng = np.random.default_rng(0)
    points = rng.normal(scale=0.3, size=(20, 3)) + [0.0, 0.0, 1.0]
    pixels, _ = project_np(cameras, points)  # (C, N, 2)
    pixels[1, 3] = np.nan
    rays = detection_rays(cameras, pixels)
    towards = points[None] - camera_centres(cameras)[:, None]
    towards /= np.linalg.norm(towards, axis=-1, keepdims=True)
    np.testing.assert_allclose(rays[0], towards[0], atol=1e-6)
    assert np.isnan(rays[1, 3]).all()
    np.testing.assert_allclose(np.delete(rays[1], 3, axis=0), np.delete(towards[1], 3, axis=0), atol=1e-6)


def test_body_up_snaps_to_the_nearest_axis():
    from smplx_jax.viz._viewer import body_up

    joints = np.zeros((2, 55, 3))
    joints[:, 15] = [0.1, -0.05, 0.8]  # head above the pelvis, a little tilted: +z
    np.testing.assert_array_equal(body_up(joints), [0.0, 0.0, 1.0])
    joints[:, 15] = [0.0, -0.7, 0.1]  # Y down: the head along -y
    np.testing.assert_array_equal(body_up(joints), [0.0, -1.0, 0.0])
    joints[:, 15] = [0.5, 0.5, 0.0]  # 45 degrees from both: no snapping
    np.testing.assert_allclose(body_up(joints), [2**-0.5, 2**-0.5, 0.0])


@pytest.mark.slow  # poses the bundled model
def test_error_panel_lists_every_view(scene):
    from smplx_jax.viz._viewer import error_text

    text = error_text(scene, 1)
    assert "**frame 1** (video frame 1), mean 1.0 px" in text
    for name in scene.view_names:
        assert f"| {name} | 1.0 |" in text


@pytest.mark.slow  # poses the bundled model
def test_view_refuses_a_calibration_that_is_not_the_fit_s(rig, tmp_path):
    from smplx_jax.cameras import Cameras
    from smplx_jax.cli._view import load_view_scene
    from smplx_jax.io import save_cameras

    cameras = rig["cameras"]
    other = Cameras(("a", "b", "c"), cameras.image_size, cameras.K, cameras.dist, cameras.R, cameras.t)
    save_cameras(other, tmp_path / "other.json")
    with pytest.raises(ValueError, match=r"the fit .* do not pair with those of the calibration .* \['a', 'b', 'c'\]"):
        load_view_scene(rig["fit"], calib=tmp_path / "other.json")
    assert load_view_scene(rig["fit"], calib=tmp_path / "other.json", by_order=True).cameras.names == cameras.names
    with pytest.raises(ValueError, match="--keypoints-start -1"):
        load_view_scene(rig["fit"], keypoints_start=-1)


@pytest.mark.slow  # starts the viewer in a new process (poses the bundled model) and a browser
def test_view_page_shows_the_body_in_headless_chromium(rig, scene, tmp_path):
    """The page, rendered by the browser's WebGL: the body's colour fills the screen box that the viewer's
    declared start camera puts it in (projected here with a pinhole model), and nowhere far from it."""
    tool = _tool()
    if tool.chromium() is None:
        pytest.skip("Chromium is not installed (apt-get install chromium): the viewer's page is not checked")
    from smplx_jax.viz._viewer import MESH_COLOR, VIEW_FOV_DEG, body_up, camera_centres, initial_view

    width, height = 1000, 700
    shot = tmp_path / "view.png"
    url = tool.screenshot_viewer(rig["fit"], shot, size=(width, height))
    assert url.startswith("http://127.0.0.1:")
    image = cv2.imread(str(shot))
    assert image.shape == (height, width, 3)
    # Where the start camera sees the body's vertices (three.js: vertical fov, the camera's up from `up`).
    up = body_up(scene.joints)
    position, look_at = initial_view(scene.joints[0], camera_centres(scene.cameras), up)
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    above = np.cross(right, forward)
    relative = scene.vertices[0] - position
    depth = relative @ forward
    focal = (height / 2) / np.tan(np.radians(VIEW_FOV_DEG) / 2)
    u = width / 2 + focal * (relative @ right) / depth
    v = height / 2 - focal * (relative @ above) / depth
    box = (int(u.min()), int(u.max()), int(v.min()), int(v.max()))
    assert 50 < box[0] < box[1] < width - 350 and 0 < box[2] < box[3] < height  # left of the panel, on screen
    # Pixels of the mesh's hue: blue above red and green (shading and the lights change brightness and wash the
    # colour out, but keep its order); the grid is grey, the frusta dark grey, the keypoints green.
    b, g, r = (image[..., i].astype(int) for i in range(3))
    assert MESH_COLOR[2] > MESH_COLOR[1] > MESH_COLOR[0]  # RGB: the order the test looks for
    body = (b - r > BLUE_OVER_RED) & (b - g > BLUE_OVER_GREEN) & (b > 120)
    inside = np.zeros_like(body)
    inside[box[2]:box[3] + 1, box[0]:box[1] + 1] = True
    margin = np.zeros_like(body)
    pad = 25
    margin[max(box[2] - pad, 0):box[3] + pad, max(box[0] - pad, 0):box[1] + pad] = True
    area = (box[1] - box[0] + 1) * (box[3] - box[2] + 1)
    assert body[inside].sum() > 0.15 * area, f"the body's colour covers {body[inside].sum()} of {area} pixels"
    # Away from the body, in the 3D view (not the panel on the right, whose buttons are blue, nor the corners' notice
    # and axes icon), the body's colour does not show.
    scene_area = np.zeros_like(body)
    scene_area[PAGE_TOP:height - PAGE_BOTTOM, : width - PANEL_WIDTH] = True
    stray = body & scene_area & ~margin
    assert stray.sum() < 0.02 * body[inside].sum(), f"the body's colour shows at {stray.sum()} pixels far from it"


@pytest.mark.slow  # poses the bundled model
def test_view_scene_reads_the_videos_into_the_frusta(rig, tmp_path):
    from smplx_jax.cli._view import load_view_scene
    from smplx_jax.viz import VideoWriter

    def write(path, fps, shade):
        with VideoWriter(path, fps) as writer:
            for frame in range(NUM_FRAMES):
                writer.write(np.full((480, 270, 3), shade + 40 * frame, np.uint8))
        return path

    names = rig["cameras"].names
    videos = [write(tmp_path / f"{name}.mp4", 30.0, 20 * i) for i, name in enumerate(names)]
    scene = load_view_scene(rig["fit"], videos=videos[::-1])  # any order: paired by name
    assert scene.read_image is not None
    second = scene.read_image(1, 2)  # camera cam02, fit frame 2
    assert second.shape == (480, 270, 3) and abs(int(second[100, 100, 0]) - (20 + 80)) <= 6
    first = scene.read_image(0, 0)  # a seek back
    assert abs(int(first[100, 100, 0]) - 0) <= 6
    slow = [write(tmp_path / f"slow_{name}.mp4", 24.0, 0) for name in names]
    with pytest.raises(ValueError, match="videos .* do not pair"):
        load_view_scene(rig["fit"], videos=slow)
    renamed = [tmp_path / f"{name}.mp4" for name in names]
    for source, target in zip(slow, renamed):
        target.write_bytes(source.read_bytes())
    with pytest.raises(ValueError, match=r"cam01.mp4: 24 frames/s, but the fit .* is at 30 frames/s"):
        load_view_scene(rig["fit"], videos=renamed)
    with pytest.raises(ValueError, match="--videos are shown inside the camera frusta: pass --calib too"):
        load_view_scene(_fit_alone(rig, tmp_path), videos=renamed)


def _fit_alone(rig, tmp_path):
    """The rig's fit.npz in a folder with no calibration beside it."""
    folder = tmp_path / "alone"
    folder.mkdir()
    (folder / "fit.npz").write_bytes(rig["fit"].read_bytes())
    return folder / "fit.npz"


FRAME_LABEL_JS = "(document.body.innerText.match(/frame (\\d+) \\(video frame/) || [null, null])[1]"
"""The frame the page's error panel shows (its "**frame N** (video frame M)" line), or null before the scene came."""
BROWSER_PLAY_S = 30.0
"""The longest the browser test waits for a frame it expects (software WebGL on a loaded machine)."""


@pytest.mark.slow  # starts the viewer in a new process (poses the bundled model) and a browser
def test_view_plays_and_steps_in_headless_chromium(rig):
    """In a real browser: playing, the page's frame changes through every frame of the fit; the buttons pause it and
    step one frame forwards and back."""
    import time

    tool = _tool()
    if tool.chromium() is None:
        pytest.skip("Chromium is not installed (apt-get install chromium): the viewer is not played in a browser")

    def frame_shown(page) -> int | None:
        value = page.evaluate(FRAME_LABEL_JS)
        return None if value is None else int(value)

    def wait_for(page, condition, what: str) -> int | None:
        deadline = time.monotonic() + BROWSER_PLAY_S
        while time.monotonic() < deadline:
            frame = frame_shown(page)
            if condition(frame):
                return frame
            time.sleep(0.1)
        pytest.fail(f"the page did not show {what} within {BROWSER_PLAY_S:.0f} s (last: frame {frame_shown(page)})")

    def click(page, label: str) -> None:
        found = page.evaluate(f"(() => {{ const b = Array.from(document.querySelectorAll('button'))"
                              f".find(b => b.innerText.trim() === {label!r}); if (b) b.click(); return !!b; }})()")
        assert found, f"no button {label!r} on the page"

    with tool.running_view(rig["fit"]) as url, tool.DevToolsPage(tool.chromium(), (1000, 700)) as page:
        page.open(url)
        seen: set[int] = set()
        wait_for(page, lambda frame: frame is not None and (seen.add(frame) or len(seen) == NUM_FRAMES),
                 f"each of the {NUM_FRAMES} frames in turn")
        click(page, "next frame")  # pauses, then steps
        play_checked = "Array.from(document.querySelectorAll('input[type=checkbox]')).find(i => i.labels && " \
                       "i.labels[0] && i.labels[0].innerText.trim() === 'play').checked"
        deadline = time.monotonic() + BROWSER_PLAY_S
        while page.evaluate(play_checked) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert page.evaluate(play_checked) is False, "'next frame' did not pause the playback"
        time.sleep(1.0)  # whatever was on its way arrives
        paused = frame_shown(page)
        time.sleep(1.0)
        assert frame_shown(page) == paused, "paused, yet the page's frame changed"
        for label, step in (("next frame", 1), ("next frame", 1), ("previous frame", -1)):
            expected = (paused + step) % NUM_FRAMES
            click(page, label)
            wait_for(page, lambda frame: frame == expected, f"frame {expected} after {label!r}")
            paused = expected
