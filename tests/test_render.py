"""The headless rasteriser: coverage against the analytic projection, occlusion, culling, wireframe, tiling, labels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from smplx_jax.viz import (draw_keypoints, project_vertices, put_label, rasterize, render_mesh, tile_views,
                           video_codec)

HEIGHT, WIDTH = 120, 160
K = np.array([[100.0, 0.0, 80.0], [0.0, 100.0, 60.0], [0.0, 0.0, 1.0]])
NO_DIST = np.zeros(5)
IDENTITY = np.eye(3)
BORDER_PX = 1.5  # pixels near a projected edge may go either way
BACKGROUND = 40


def _cube(center, half: float) -> tuple[np.ndarray, np.ndarray]:
    """An axis-aligned cube, 12 triangles counter-clockwise seen from outside."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    vertices = np.asarray(center, dtype=np.float64) + half * corners
    faces = []
    for axis in range(3):
        for sign in (-1, 1):
            quad = [i for i, c in enumerate(corners) if c[axis] == sign]  # 4 corners of the face, any order
            u, v = [a for a in range(3) if a != axis]
            quad.sort(key=lambda i: np.arctan2(corners[i][v], corners[i][u]))
            a, b, c, d = quad
            tri = [[a, b, c], [a, c, d]]
            normal = np.cross(corners[b] - corners[a], corners[c] - corners[a])
            if normal[axis] * sign < 0:
                tri = [t[::-1] for t in tri]
            faces += tri
    return vertices, np.array(faces)


def _background() -> np.ndarray:
    return np.full((HEIGHT, WIDTH, 3), BACKGROUND, dtype=np.uint8)


def _changed(before: np.ndarray, after: np.ndarray) -> np.ndarray:
    return (before != after).any(axis=-1)


def test_cube_covers_exactly_its_projection():
    # Cube centred on the optical axis, 4 m away, 0.5 m half-size: its front face projects to a square of
    # half-width 100 * 0.5 / 3.5 px around the principal point; the back face's corners lie inside it.
    vertices, faces = _cube([0.0, 0.0, 4.0], 0.5)
    image = render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), alpha=1.0)
    half = 100.0 * 0.5 / 3.5
    u, v = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    distance = np.maximum(np.abs(u - 80.0), np.abs(v - 60.0))  # Chebyshev distance to the principal point
    covered = _changed(_background(), image)
    assert covered[distance < half - BORDER_PX].all()
    assert not covered[distance > half + BORDER_PX].any()


def test_shading_is_brightest_facing_the_camera():
    vertices, faces = _cube([0.0, 0.0, 4.0], 0.5)
    rotation = cv2.Rodrigues(np.array([0.0, 0.6, 0.0]))[0]  # turn the cube so two faces show
    rotated = (vertices - [0.0, 0.0, 4.0]) @ rotation.T + [0.0, 0.0, 4.0]
    image = render_mesh(
        _background(), rotated, faces, K, NO_DIST, IDENTITY, np.zeros(3), color=(255, 255, 255), alpha=1.0
    )
    # The face turned 0.6 rad towards the camera is brighter than the one turned 0.97 rad away.
    left, right = image[60, 70].astype(int), image[60, 95].astype(int)
    assert abs(left[0] - right[0]) > 20


def test_nearer_mesh_occludes_farther_in_either_order():
    near, near_faces = _cube([0.0, 0.0, 3.0], 0.2)
    far, far_faces = _cube([0.0, 0.0, 6.0], 1.0)
    for first, second in ((0, 1), (1, 0)):
        parts = [(near, near_faces), (far, far_faces)]
        a, b = parts[first], parts[second]
        vertices = np.concatenate([a[0], b[0]])
        faces = np.concatenate([a[1], b[1] + len(a[0])])
        pixels, depth = project_vertices(vertices, K, NO_DIST, IDENTITY, np.zeros(3))
        fragments = rasterize(pixels, depth, faces, (HEIGHT, WIDTH))
        face_map = fragments.face_map()
        near_offset = 0 if first == 0 else len(far_faces)
        assert near_offset <= face_map[60, 80] < near_offset + len(near_faces)  # the centre shows the near cube
        assert fragments.depth.min() == pytest.approx(2.8, abs=1e-6)


def test_back_faces_are_culled_and_meshes_behind_the_camera_skipped():
    # One triangle in the plane z = 4; counter-clockwise seen from the camera (normal towards it) with this order.
    vertices = np.array([[-0.5, -0.5, 4.0], [-0.5, 0.5, 4.0], [0.5, 0.0, 4.0]])
    facing = np.array([[0, 1, 2]])
    normal = np.cross(vertices[1] - vertices[0], vertices[2] - vertices[0])
    assert normal[2] < 0  # points back at the camera (which looks along +z)
    drawn = render_mesh(_background(), vertices, facing, K, NO_DIST, IDENTITY, np.zeros(3))
    assert _changed(_background(), drawn)[60, 75]
    culled = render_mesh(_background(), vertices, facing[:, ::-1], K, NO_DIST, IDENTITY, np.zeros(3))
    assert not _changed(_background(), culled).any()
    cube, faces = _cube([0.0, 0.0, -4.0], 0.5)
    behind = render_mesh(_background(), cube, faces, K, NO_DIST, IDENTITY, np.zeros(3))
    assert not _changed(_background(), behind).any()


def test_camera_pose_and_distortion_match_opencv():
    rng = np.random.default_rng(0)
    rvec = np.array([0.1, -0.2, 0.05])
    R = cv2.Rodrigues(rvec)[0]
    t = np.array([0.1, -0.05, 0.3])
    dist = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
    points = rng.normal(scale=0.3, size=(20, 3)) + [0.0, 0.0, 4.0]
    pixels, depth = project_vertices(points, K, dist, R, t)
    expected, _ = cv2.projectPoints(points, rvec, t, K, dist)
    np.testing.assert_allclose(pixels, expected.reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(depth, (points @ R.T + t)[:, 2], atol=1e-12)


def test_wireframe_draws_edges_not_interiors():
    vertices, faces = _cube([0.0, 0.0, 4.0], 0.5)
    image = render_mesh(
        _background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), mode="wireframe", color=(0, 0, 255),
        alpha=1.0,
    )
    covered = _changed(_background(), image)
    half = 100.0 * 0.5 / 3.5
    assert covered[60, int(round(80 + half))]  # the right edge of the front face
    assert not covered[60 - 5, 80 + 7]  # inside the square, off its diagonal
    assert not covered[5, 5]
    assert covered.sum() < 0.6 * (2 * half) ** 2  # anti-aliased lines are about 3 px wide


def test_alpha_blends_with_the_background():
    vertices, faces = _cube([0.0, 0.0, 4.0], 0.5)
    opaque = render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), alpha=1.0)
    half = render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), alpha=0.5)
    expected = 0.5 * opaque[60, 80].astype(float) + 0.5 * BACKGROUND
    np.testing.assert_allclose(half[60, 80], expected, atol=1.0)


def test_render_mesh_errors():
    vertices, faces = _cube([0.0, 0.0, 4.0], 0.5)
    with pytest.raises(ValueError, match="mode is 'solid'"):
        render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), mode="solid")
    with pytest.raises(ValueError, match=r"image has shape \(120, 160\)"):
        render_mesh(_background()[..., 0], vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3))
    with pytest.raises(ValueError, match="indices into 8 vertices"):
        render_mesh(_background(), vertices, faces + 1, K, NO_DIST, IDENTITY, np.zeros(3))
    with pytest.raises(ValueError, match="alpha is 2"):
        render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), alpha=2)


def test_large_mesh_renders_quickly():
    import time

    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.4)  # 5120 triangles
    vertices = np.concatenate([sphere.vertices + [x, 0.0, 3.0] for x in (-0.5, 0.5)])
    faces = np.concatenate([sphere.faces, sphere.faces + len(sphere.vertices)])  # 10240 triangles
    camera = np.array([[1400.0, 0.0, 960.0], [0.0, 1400.0, 540.0], [0.0, 0.0, 1.0]])
    image = np.zeros((1080, 1920, 3), dtype=np.uint8)
    render_mesh(image, vertices, faces, camera, NO_DIST, IDENTITY, np.zeros(3))
    start = time.perf_counter()
    out = render_mesh(image, vertices, faces, camera, NO_DIST, IDENTITY, np.zeros(3))
    assert time.perf_counter() - start < 2.0  # typically 0.1-0.3 s; generous for a loaded CI machine
    assert out[540, 960 - 350].any() and not out[540, 960].any()  # two spheres, a gap between them


def test_draw_keypoints_respects_confidence():
    points = np.array([[20.0, 20.0], [100.0, 80.0], [np.nan, 3.0]])
    image = draw_keypoints(_background(), points, np.array([0.9, 0.0, 1.0]), (0, 255, 0), radius=2)
    assert tuple(image[20, 20]) == (0, 255, 0)
    assert tuple(image[80, 100]) == (BACKGROUND,) * 3
    crosses = draw_keypoints(_background(), points[:1], None, (0, 0, 255), marker="cross")
    assert crosses[20, 20, 2] > 200 and crosses[20, 20, 1] < 50
    with pytest.raises(ValueError, match="conf has 2 values for 3 points"):
        draw_keypoints(_background(), points, np.ones(2))


@pytest.mark.parametrize(("count", "shape"), [(1, (120, 160)), (2, (120, 320)), (4, (240, 320)), (5, (240, 480))])
def test_tile_views_shapes(count, shape):
    views = [np.full((HEIGHT, WIDTH, 3), 10 * (i + 1), dtype=np.uint8) for i in range(count)]
    grid = tile_views(views)
    assert grid.shape == (*shape, 3)
    assert grid[0, 0, 0] == 10 and grid[-1, -1, 0] == (0 if count in (5,) else 10 * count)


def test_tile_views_resizes_and_limits_width():
    views = [np.zeros((HEIGHT, WIDTH, 3), np.uint8), np.zeros((60, 80, 3), np.uint8)]
    assert tile_views(views).shape == (120, 320, 3)
    assert tile_views(views, max_width=100).shape == (38, 100, 3)  # 37.5 rounded, then even
    assert tile_views(views, columns=1).shape == (240, 160, 3)
    with pytest.raises(ValueError, match="at least one image"):
        tile_views([])


def test_put_label_writes_in_the_corner():
    image = put_label(_background(), "frame 12\nerr 3.1 px")
    changed = _changed(_background(), image)
    assert changed[:30, :60].any() and not changed[60:, 100:].any()
    bottom = put_label(_background(), "x", corner="bottom-left")
    assert _changed(_background(), bottom)[-10:, :20].any()


# ---- the `smplx-jax render` command ------------------------------------------------------------------------------

VIDEO_W, VIDEO_H = 160, 120
NUM_FRAMES = 5
CAMERA_NAMES = ("front", "side")


def _look_at_cameras(centers: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World->camera R, t of OpenCV cameras at `centers` looking at `target`, world y up (image y down)."""
    rotations, translations = [], []
    for center in centers:
        z = target - center
        z = z / np.linalg.norm(z)
        x = np.cross([0.0, -1.0, 0.0], z)
        x = x / np.linalg.norm(x)
        y = np.cross(z, x)
        rotation = np.stack([x, y, z])
        rotations.append(rotation)
        translations.append(-rotation @ center)
    return np.array(rotations), np.array(translations)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A synthetic model, a two-camera calibration, two short videos and a fit of the model standing still."""
    import jax
    import jax.numpy as jnp
    import synthetic_model

    import smplx_jax
    from smplx_jax.cameras import Cameras
    from smplx_jax.io import save_cameras, save_fit

    folder = tmp_path_factory.mktemp("render")
    model_path = synthetic_model.write_synthetic_model(folder / "SMPLX_SYNTH.npz")
    model = smplx_jax.load_model(model_path, dtype=jnp.float64)
    R, t = _look_at_cameras(np.array([[0.0, -0.4, 3.5], [3.5, -0.4, 0.0]]), np.array([0.0, -0.4, 0.0]))
    K = np.array([[90.0, 0.0, 79.5], [0.0, 90.0, 59.5], [0.0, 0.0, 1.0]])
    cameras = Cameras(CAMERA_NAMES, np.array([[VIDEO_W, VIDEO_H]] * 2), np.stack([K, K]),
                                np.zeros((2, 5)), R, t)
    calib = folder / "calib.json"
    save_cameras(cameras, calib)
    zeros = smplx_jax.BodyParams.zeros(model, (NUM_FRAMES,))
    params = {name: np.asarray(value) for name, value in zeros.as_dict().items()}
    params["betas"] = params["betas"][0]
    params["transl"] = np.linspace([0.0, 0.0, 0.0], [0.2, 0.0, 0.0], NUM_FRAMES)  # walks 20 cm to its left
    posed = smplx_jax.BodyParams(**{**zeros.as_dict(), "transl": jnp.asarray(params["transl"])})
    output = jax.vmap(smplx_jax.forward, in_axes=(None, 0))(model, posed)
    fit_path = folder / "fit.npz"
    save_fit(fit_path, params=params, joints=np.asarray(output.joints),
             reprojection_error_px=np.full((NUM_FRAMES, 2), 2.5), camera_names=CAMERA_NAMES, fps=10.0,
             model_name=model.name, model_sha256=model.sha256)
    videos = []
    for name in CAMERA_NAMES:
        path = folder / f"{name}.mp4"
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (VIDEO_W, VIDEO_H))
        for frame in range(NUM_FRAMES + 2):  # the videos are a little longer than the fit
            writer.write(np.full((VIDEO_H, VIDEO_W, 3), 30 + 10 * frame, dtype=np.uint8))
        writer.release()
        videos.append(path)
    return {"folder": folder, "model": model_path, "calib": calib, "fit": fit_path, "videos": videos}


def _render_args(scene, *extra):
    return ["render", "--fit", str(scene["fit"]), "--calib", str(scene["calib"]), "--model", str(scene["model"]),
            "--videos", *map(str, scene["videos"]), *extra]


def _frame_count(path) -> int:
    capture = cv2.VideoCapture(str(path))
    count = 0
    while capture.read()[0]:
        count += 1
    capture.release()
    return count


@pytest.mark.slow  # poses the model: JAX compiles the forward pass
def test_render_command_writes_video_and_png(scene, tmp_path):
    from smplx_jax import cli

    out, png = tmp_path / "overlay.mp4", tmp_path / "still.png"
    assert cli.main(_render_args(scene, "--out", str(out), "--png", str(png), "--frame", "2")) == 0
    assert _frame_count(out) == NUM_FRAMES
    assert video_codec(out) == "h264"  # browsers play H.264; OpenCV's mp4v (MPEG-4 Part 2) they do not
    capture = cv2.VideoCapture(str(out))
    assert (capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (2 * VIDEO_W, VIDEO_H)
    capture.release()
    still = cv2.imread(str(png))
    assert still.shape == (VIDEO_H, 2 * VIDEO_W, 3)
    background = 30 + 10 * 2
    # The body covers the middle of each view (not the corners, where the labels or nothing are drawn).
    for view in (still[:, :VIDEO_W], still[:, VIDEO_W:]):
        assert np.abs(view[40:80, 70:90].astype(int) - background).max() > 20
        assert np.abs(view[60:100, 2:10].astype(int) - background).max() <= 8  # lossy coding shifts colours a little
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary files left behind


@pytest.mark.slow  # poses the model: JAX compiles the forward pass
def test_render_command_png_only_wireframe(scene, tmp_path):
    from smplx_jax import cli

    png = tmp_path / "wire.png"
    assert cli.main(_render_args(scene, "--png", str(png), "--frame", "4", "--wireframe")) == 0
    assert cv2.imread(str(png)).shape == (VIDEO_H, 2 * VIDEO_W, 3)


@pytest.mark.slow  # poses the model: JAX compiles the forward pass
def test_render_command_pairs_videos_by_order_and_names(scene, tmp_path, capsys):
    import shutil

    from smplx_jax import cli

    renamed = [tmp_path / f"cam{i}.mp4" for i in range(2)]
    for source, target in zip(scene["videos"], renamed):
        shutil.copy(source, target)
    args = _render_args(scene, "--png", str(tmp_path / "a.png"))
    args[args.index("--videos") + 1 : args.index("--videos") + 3] = map(str, renamed)
    assert cli.main(args) == 2  # names that are not the fit's: refused without --by-order, as `fit` does
    assert "the videos (file names without suffix) ['cam0', 'cam1'] do not pair with those of the fit" in capsys.readouterr().err
    assert cli.main([*args, "--by-order"]) == 0
    assert cli.main(_render_args(scene, "--png", str(tmp_path / "b.png"))) == 0  # by name


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ((), "nothing to write"),
        (("--out", "x.avi"), "expected a .mp4 file name"),
        (("--png", "x.png", "--frame", "9"), "has frames 0..4"),
        (("--png", "x.png", "--alpha", "3"), r"--alpha 3.0: expected a value in \[0, 1\]"),
    ],
)
def test_render_command_errors(scene, capsys, extra, message):
    import re

    from smplx_jax import cli

    assert cli.main(_render_args(scene, *extra)) == 2
    assert re.search(message, capsys.readouterr().err)


def test_render_command_unpairable_videos(scene, tmp_path, capsys):
    import shutil

    from smplx_jax import cli

    args = _render_args(scene, "--png", str(tmp_path / "a.png"))
    extra = tmp_path / "extra.mp4"
    shutil.copy(scene["videos"][0], extra)
    args.insert(args.index("--videos") + 1, str(extra))  # three videos, one not named after a camera
    assert cli.main(args) == 2
    assert "the videos (file names without suffix) ['extra', 'front', 'side'] do not pair with those of the fit" in capsys.readouterr().err
    twice = _render_args(scene, "--png", str(tmp_path / "a.png"))
    twice[twice.index("--videos") + 2] = twice[twice.index("--videos") + 1]
    assert cli.main(twice) == 2
    assert "given more than once" in capsys.readouterr().err


def test_shared_normals_draw_the_same_picture():
    from smplx_jax.viz._render import mesh_normals

    vertices, faces = _cube([0.0, 0.0, 4.0], 0.5)
    rotation = cv2.Rodrigues(np.array([0.3, 0.6, 0.1]))[0]
    turned = (vertices - [0.0, 0.0, 4.0]) @ rotation.T + [0.0, 0.0, 4.0]
    R = cv2.Rodrigues(np.array([0.0, 0.2, 0.0]))[0]
    t = np.array([0.5, 0.0, 0.3])
    alone = render_mesh(_background(), turned, faces, K, NO_DIST, R, t)
    shared = render_mesh(_background(), turned, faces, K, NO_DIST, R, t, normals=mesh_normals(turned, faces))
    np.testing.assert_array_equal(alone, shared)
    assert _changed(_background(), alone).sum() > 500


def test_small_circles_are_set_by_indexing():
    points = np.array([[10.0, 10.0], [0.0, 5.0], [159.4, 119.6], [-3.0, 50.0]])
    image = draw_keypoints(_background(), points, None, (0, 0, 255), radius=1)
    changed = _changed(_background(), image)
    for x, y in ((10, 10), (11, 10), (9, 10), (10, 11), (10, 9), (0, 5), (1, 5), (159, 119)):
        assert tuple(image[y, x]) == (0, 0, 255), (x, y)
    assert not changed[11, 11] and not changed[50, :2].any()  # a plus, not a square; off-image points skipped
    assert changed.sum() == 5 + 4 + 1
    # (10, 10) whole; (0, 5) loses its left arm; (159.4, 119.6) rounds to (159, 120), below the image: only its arm
    # (159, 119) lands inside.


# --------------------------------------------------------------------------------------------------------------------
# Lights, vertex colours and backgrounds (synthetic scenes for the real detector)

GREY_TOLERANCE = 1.5  # grey levels: uint8 truncation of the shaded value


def _quad(center, half: float, normal_towards) -> tuple[np.ndarray, np.ndarray]:
    """A flat square of half-size `half` around `center`, facing `normal_towards` (a point), two triangles wound so
    that their normal points at it: every vertex normal equals the face normal, so shading is uniform."""
    center = np.asarray(center, dtype=np.float64)
    normal = np.asarray(normal_towards, dtype=np.float64) - center
    normal /= np.linalg.norm(normal)
    u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    vertices = center + half * np.array([-u - v, u - v, u + v, -u + v])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    if np.cross(vertices[1] - vertices[0], vertices[2] - vertices[0]) @ normal < 0:
        faces = faces[:, ::-1]
    return vertices, faces


@pytest.mark.parametrize("angle, intensity, ambient", [(0.0, 1.0, 0.25), (1.0, 1.0, 0.25), (0.6, 0.5, 0.1),
                                                       (2.0, 1.0, 0.3), (np.pi, 0.8, 0.2)])
def test_directional_light_follows_lambert(angle, intensity, ambient):
    from smplx_jax.viz import Light

    vertices, faces = _quad([0.0, 0.0, 4.0], 0.5, [0.0, 0.0, 0.0])  # facing the camera: normal -z
    # The light travels along +z turned by `angle` about y: towards-light . normal = cos(angle).
    light = Light(direction=(np.sin(angle), 0.0, np.cos(angle)), intensity=intensity, ambient=ambient)
    image = render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), color=(200, 200, 200),
                        alpha=1.0, light=light)
    expected = 200 * (ambient + (1 - ambient) * intensity * max(0.0, np.cos(angle)))
    assert abs(float(image[60, 80, 0]) - expected) <= GREY_TOLERANCE, (image[60, 80], expected)


def test_directional_light_stays_in_the_world_when_the_camera_moves():
    from smplx_jax.viz import Light

    target = np.array([0.0, 0.0, 4.0])
    vertices, faces = _quad(target, 0.4, [0.0, 0.0, 0.0])
    light = Light(direction=(0.3, -0.2, 1.0))
    values, default = [], []
    for yaw in (0.0, 0.35):  # the camera turns and moves on a circle about the quad, still seeing its front
        R = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0].T  # world -> camera
        centre = target - 4.0 * (R.T @ [0.0, 0.0, 1.0])
        t = -R @ centre
        pixel = project_vertices(target[None], K, NO_DIST, R, t)[0][0].round().astype(int)
        for out, kwargs in ((values, {"light": light}), (default, {})):
            image = render_mesh(_background(), vertices, faces, K, NO_DIST, R, t, color=(255, 255, 255), alpha=1.0,
                                **kwargs)
            out.append(float(image[pixel[1], pixel[0], 0]))
    assert abs(values[0] - values[1]) <= GREY_TOLERANCE  # a world light: the surface keeps its brightness
    assert default[0] - default[1] > 5  # the camera's own light: turned away, the quad darkens


def test_vertex_colors_are_interpolated_and_shaded():
    vertices, faces = _quad([0.0, 0.0, 4.0], 0.5, [0.0, 0.0, 0.0])
    colors = np.array([[255.0, 0.0, 0.0], [0.0, 255.0, 0.0], [0.0, 255.0, 0.0], [255.0, 0.0, 0.0]])  # by u
    image = render_mesh(_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3), alpha=1.0,
                        vertex_colors=colors)
    pixels, _ = project_vertices(vertices, K, NO_DIST, IDENTITY, np.zeros(3))
    blue_side = pixels[[0, 3]].mean(0)  # the edge of vertices 0 and 3, pulled a few pixels inside
    green_side = pixels[[1, 2]].mean(0)
    inner_blue = np.round(blue_side + 0.1 * (green_side - blue_side)).astype(int)
    inner_green = np.round(green_side + 0.1 * (blue_side - green_side)).astype(int)
    b = image[inner_blue[1], inner_blue[0]].astype(int)
    g = image[inner_green[1], inner_green[0]].astype(int)
    assert b[0] > 200 and b[1] < 50 and g[1] > 200 and g[0] < 50
    middle = image[60, 80].astype(int)  # half way: an even mix, fully lit (the quad faces the camera's light)
    assert abs(middle[0] - 127.5) < 6 and abs(middle[1] - 127.5) < 6 and middle[2] == 0


def test_light_and_color_errors():
    from smplx_jax.viz import Light, lambert_intensity

    vertices, faces = _quad([0.0, 0.0, 4.0], 0.5, [0.0, 0.0, 0.0])
    args = (_background(), vertices, faces, K, NO_DIST, IDENTITY, np.zeros(3))
    with pytest.raises(ValueError, match=r"vertex_colors have shape \(3, 3\), expected \(4, 3\)"):
        render_mesh(*args, vertex_colors=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="light direction is .* expected a non-zero vector"):
        render_mesh(*args, light=Light(direction=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="intensity is -1.0, expected a value >= 0"):
        lambert_intensity(np.eye(3), np.eye(3), intensity=-1.0)
    with pytest.raises(ValueError, match=r"ambient is 1.5, expected a value in \[0, 1\]"):
        lambert_intensity(np.eye(3), np.eye(3), ambient=1.5)


def test_noise_background_is_seeded_and_cluttered():
    from smplx_jax.viz import noise_background

    size = (480, 640)
    first = noise_background(size, seed=3, base=(100, 120, 140), contrast=50.0)
    assert first.shape == (480, 640, 3) and first.dtype == np.uint8
    np.testing.assert_array_equal(first, noise_background(size, seed=3, base=(100, 120, 140), contrast=50.0))
    assert (first != noise_background(size, seed=4, base=(100, 120, 140), contrast=50.0)).mean() > 0.9
    # Around the base colour: the coarsest layer has about 35 cells of standard deviation 50 / sqrt(3), so its mean
    # wanders by about 5 grey levels; 20 is four of those.
    np.testing.assert_allclose(first.reshape(-1, 3).mean(0), (100, 120, 140), atol=20)
    assert 20 < first.astype(float).std() < 80
    # Structure at a fine scale (neighbouring pixels differ) and a coarse one (distant blocks differ).
    assert np.abs(np.diff(first.astype(float), axis=1)).mean() > 0.5
    blocks = first.astype(float).reshape(2, 240, 2, 320, 3).mean(axis=(1, 3))
    assert np.ptp(blocks) > 3
    plain = noise_background((10, 12), contrast=0.0, base=(7, 8, 9))
    assert (plain == np.array([7, 8, 9], np.uint8)).all()
    with pytest.raises(ValueError, match=r"shape is \(0, 5\), expected positive"):
        noise_background((0, 5))
    with pytest.raises(ValueError, match="contrast is -1.0"):
        noise_background((5, 5), contrast=-1.0)
    with pytest.raises(ValueError, match=r"saturation is 2.0, expected a value in \[0, 1\]"):
        noise_background((5, 5), saturation=2.0)


@pytest.mark.parametrize("saturation", [0.0, 0.5, 1.0])
def test_noise_background_saturation_sets_the_colour_share(saturation):
    from smplx_jax.viz import noise_background

    image = noise_background((480, 640), seed=1, base=(128, 128, 128), contrast=30.0, saturation=saturation)
    channels = image.reshape(-1, 3).astype(np.float64).T
    correlation = np.corrcoef(channels)[np.triu_indices(3, 1)].mean()
    # Channels share the grey part: correlation 1 - saturation^2 (clipping is rare at this contrast).
    assert abs(correlation - (1.0 - saturation**2)) < 0.05, correlation
