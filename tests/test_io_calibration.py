"""Calibration readers and writer: round trips for every format, the real Pose2Sim demo rig, and every error."""

import json
import logging
import re
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from smplx_jax.cameras import Cameras, project
from smplx_jax.io import check_image_sizes, load_cameras, match_cameras, rescale_cameras, save_cameras
from test_cameras import random_cameras

DEMO = Path(__file__).resolve().parent / "data" / "pose2sim_demo"
"""The Pose2Sim demo calibrations, copied with their licence (tests/data/pose2sim_demo/README.md)."""
ROUND_TRIP_TOL = 1e-12
TEXT_ROUND_TRIP_TOL = 1e-9  # formats written as decimal text by the test's own writer


@pytest.fixture
def cameras():
    return random_cameras(np.random.default_rng(10), num_cameras=3)


def assert_same_cameras(a: Cameras, b: Cameras, tol=ROUND_TRIP_TOL):
    assert a.names == b.names
    for field in ("image_size", "K", "dist", "R", "t"):
        np.testing.assert_allclose(getattr(a, field), getattr(b, field), atol=tol, err_msg=field)


# --- writers used by the tests (independent of the readers under test) ---

def write_pose2sim_toml(cameras: Cameras, path: Path):
    lines = []
    for c, name in enumerate(cameras.names):
        rvec, _ = cv2.Rodrigues(np.asarray(cameras.R[c]))
        K = np.asarray(cameras.K[c])
        lines += [f"[{name}]", f'name = "{name}"', f"size = {np.asarray(cameras.image_size[c], float).tolist()}",
                  f"matrix = {K.tolist()}", f"distortions = {np.asarray(cameras.dist[c])[:4].tolist()}",
                  f"rotation = {rvec.ravel().tolist()}", f"translation = {np.asarray(cameras.t[c]).tolist()}",
                  "fisheye = false", ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0"]
    path.write_text("\n".join(lines))


def write_easymocap(cameras: Cameras, folder: Path, *, rotation="both"):
    intri = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    extri = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    intri.write("names", list(cameras.names))
    extri.write("names", list(cameras.names))
    for c, name in enumerate(cameras.names):
        intri.write(f"K_{name}", np.asarray(cameras.K[c]))
        intri.write(f"dist_{name}", np.asarray(cameras.dist[c]).reshape(1, 5))
        intri.write(f"W_{name}", int(cameras.image_size[c, 0]))
        intri.write(f"H_{name}", int(cameras.image_size[c, 1]))
        if rotation in ("both", "rvec"):
            extri.write(f"R_{name}", cv2.Rodrigues(np.asarray(cameras.R[c]))[0])
        if rotation in ("both", "matrix"):
            extri.write(f"Rot_{name}", np.asarray(cameras.R[c]))
        extri.write(f"T_{name}", np.asarray(cameras.t[c]).reshape(3, 1))
    intri.release()
    extri.release()


def write_qualisys(cameras: Cameras, path: Path, left=0, top=0):
    """Qualisys XML by the documented convention: position (mm), M = diag(1,-1,-1) R, intrinsics × 64 + window."""
    cams = []
    for c, name in enumerate(cameras.names):
        R, K, d = np.asarray(cameras.R[c]), np.asarray(cameras.K[c]), np.asarray(cameras.dist[c])
        M = (np.diag([1.0, -1.0, -1.0]) @ R).tolist()
        position = (np.asarray(cameras.centers[c]) * 1000).tolist()
        K, d = K.tolist(), d.tolist()
        w, h = (int(v) for v in cameras.image_size[c])
        rot = " ".join(f'r{i + 1}{j + 1}="{M[i][j]!r}"' for i in range(3) for j in range(3))
        cams.append(
            f'<camera active="1" serial="{name}" model="none">'
            f'<fov_video left="{left}" top="{top}" right="{left + w - 1}" bottom="{top + h - 1}"/>'
            f'<transform x="{position[0]!r}" y="{position[1]!r}" z="{position[2]!r}" {rot}/>'
            f'<intrinsic focalLengthU="{K[0][0] * 64!r}" focalLengthV="{K[1][1] * 64!r}" '
            f'centerPointU="{(K[0][2] + left) * 64!r}" centerPointV="{(K[1][2] + top) * 64!r}" '
            f'radialDistortion1="{d[0]!r}" radialDistortion2="{d[1]!r}" radialDistortion3="{d[4]!r}" '
            f'tangentalDistortion1="{d[2]!r}" tangentalDistortion2="{d[3]!r}"/></camera>')
    path.write_text(f'<?xml version="1.0"?><calibration><cameras>{"".join(cams)}</cameras></calibration>')


# --- round trips ---

def test_json_round_trip(cameras, tmp_path):
    save_cameras(cameras, tmp_path / "cams.json")
    assert_same_cameras(load_cameras(tmp_path / "cams.json"), cameras)
    assert [p.name for p in tmp_path.iterdir()] == ["cams.json"]  # no temporary file left behind


def test_pose2sim_toml_round_trip(tmp_path):
    cameras = random_cameras(np.random.default_rng(11), distortion_scale=1.0)
    cameras = Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist.at[:, 4].set(0), cameras.R,
                      cameras.t)  # Pose2Sim TOML has no k3
    write_pose2sim_toml(cameras, tmp_path / "calib.toml")
    assert_same_cameras(load_cameras(tmp_path / "calib.toml"), cameras, TEXT_ROUND_TRIP_TOL)


@pytest.mark.parametrize("rotation", ["both", "rvec", "matrix"])
@pytest.mark.parametrize("which", [".", "intri.yml", "extri.yml"])
def test_easymocap_round_trip(cameras, tmp_path, rotation, which):
    write_easymocap(cameras, tmp_path, rotation=rotation)
    assert_same_cameras(load_cameras(tmp_path / which), cameras, TEXT_ROUND_TRIP_TOL)


def test_easymocap_without_image_size_estimates_it(cameras, tmp_path):
    write_easymocap(cameras, tmp_path)
    text = (tmp_path / "intri.yml").read_text()
    lines = [line for line in text.splitlines() if not line.startswith(("W_", "H_"))]
    (tmp_path / "intri.yml").write_text("\n".join(lines) + "\n")
    loaded = load_cameras(tmp_path)
    np.testing.assert_array_equal(loaded.image_size, np.round(2 * np.asarray(cameras.K[:, :2, 2])))


def test_qualisys_round_trip(cameras, tmp_path):
    write_qualisys(cameras, tmp_path / "calib.qca.txt", left=16, top=8)
    assert_same_cameras(load_cameras(tmp_path / "calib.qca.txt"), cameras, TEXT_ROUND_TRIP_TOL)


# --- the real demo rig: two independent calibrations of the same four cameras ---

def rotation_angle_deg(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(np.asarray(a).T @ np.asarray(b)) - 1) / 2, -1, 1)))


def test_demo_calibrations_agree():
    toml = load_cameras(DEMO / "Calib_scene.toml")
    qca = load_cameras(DEMO / "Calib.qca.txt")
    assert toml.num_cameras == qca.num_cameras == 4
    assert qca.names == ("cam01", "cam02", "cam03", "cam04")
    np.testing.assert_array_equal(toml.image_size, [[1088, 1920]] * 4)
    np.testing.assert_array_equal(qca.image_size, [[1088, 1920]] * 4)
    distance_cm = np.linalg.norm(np.asarray(toml.centers - qca.centers), axis=1) * 100
    angle_deg = [rotation_angle_deg(toml.R[c], qca.R[c]) for c in range(4)]
    # measured: 5.4, 14.4, 9.7, 7.1 cm and 1.78, 1.21, 2.68, 0.91 deg; a convention error gives metres / tens of deg
    assert np.all((distance_cm > 4) & (distance_cm < 15)), distance_cm
    assert np.all((np.array(angle_deg) > 0.5) & (np.array(angle_deg) < 3)), angle_deg
    # cameras stand 1.7-2.1 m high in the Z-up world and look at the subject near the origin
    assert np.all((np.asarray(qca.centers[:, 2]) > 1.6) & (np.asarray(qca.centers[:, 2]) < 2.2))
    _, depth = project(qca, np.array([[0.0, 0.0, 1.0]]))
    assert np.all(np.asarray(depth) > 2)


REAL = Path(__file__).resolve().parent / "data" / "pose2sim_real" / "S00_Demo_Session" / "S00_Calibration"
"""Pose2Sim's own conversion of its demo's Calib.qca.txt (Calib_qualisys.toml) beside that .qca.txt (BSD-3, a948c20)."""


def _image_grid_points(cameras: Cameras, c: int, depth: float = 3.0) -> np.ndarray:
    """World points `(N, 3)` seen by camera `c` on a grid over its whole image (to the corners), `depth` m away."""
    w, h = (int(v) for v in np.asarray(cameras.image_size[c]))
    u, v = np.meshgrid(np.linspace(0, w - 1, 9), np.linspace(0, h - 1, 15))
    pixels = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    rays = pixels @ np.linalg.inv(np.asarray(cameras.K[c])).T  # camera frame, z = 1
    R, t = np.asarray(cameras.R[c]), np.asarray(cameras.t[c])
    return (depth * rays - t) @ R  # X = Rᵀ (x_cam - t)


def _cv2_project(points, K, dist, R, t) -> np.ndarray:
    projected, _ = cv2.projectPoints(points, cv2.Rodrigues(np.asarray(R, np.float64))[0], np.asarray(t, np.float64),
                                     np.asarray(K, np.float64), np.asarray(dist, np.float64))
    return projected.reshape(-1, 2)


def test_pose2sim_qca_conversion_distortion_is_multiplied_back(caplog):
    """Pose2Sim's qca -> TOML converter divides k1 k2 p1 p2 by 64 (every version, 2022-2026): the TOML reader
    multiplies them back, so that the TOML projects (cv2.projectPoints) as the .qca.txt it came from does."""
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        toml = load_cameras(REAL / "Calib_qualisys.toml")
    qca = load_cameras(REAL / "Calib.qca.txt")
    assert toml.names == qca.names == ("cam_01", "cam_02", "cam_03", "cam_04")
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 1 and "Calib_qualisys.toml: read as Pose2Sim's conversion of a Qualisys .qca.txt" in \
        messages[0] and "distortion multiplied by 64" in messages[0], messages
    np.testing.assert_allclose(toml.dist, qca.dist, atol=1e-12, err_msg="dist")
    np.testing.assert_allclose(toml.K, qca.K, atol=1e-9, err_msg="K")
    written = tomllib.loads((REAL / "Calib_qualisys.toml").read_text())  # the file's own numbers, not our reader's
    for c, name in enumerate(qca.names):
        points = _image_grid_points(qca, c)
        reference = _cv2_project(points, qca.K[c], qca.dist[c], qca.R[c], qca.t[c])
        ours = _cv2_project(points, toml.K[c], toml.dist[c], toml.R[c], toml.t[c])
        as_written = _cv2_project(points, written[name]["matrix"], written[name]["distortions"],
                                  toml.R[c], toml.t[c])
        np.testing.assert_allclose(ours, reference, atol=1e-6, err_msg=name)
        # measured: the distortion as written (divided by 64) moves the image edges 5.6-9.6 px
        assert np.max(np.linalg.norm(as_written - reference, axis=1)) > 4, name


def test_toml_distortion_read_as_written_otherwise(tmp_path, caplog):
    """A TOML that is not Pose2Sim's /64 conversion keeps its distortion: Pose2Sim's own (scene) calibration, and
    the .qca.txt written as TOML by `save_cameras` (its six-decimal coefficients undivided)."""
    qca = load_cameras(REAL / "Calib.qca.txt")
    save_cameras(qca, tmp_path / "ours.toml")
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        assert_same_cameras(load_cameras(tmp_path / "ours.toml"), qca, 1e-9)
        scene = load_cameras(DEMO / "Calib_scene.toml")
    written = tomllib.loads((DEMO / "Calib_scene.toml").read_text())
    np.testing.assert_array_equal(scene.dist[:, :4], [written[n]["distortions"] for n in scene.names])
    assert caplog.records == []


def _toml_with_centres(tmp_path: Path, centres: np.ndarray) -> Path:
    """A TOML of three cameras at `centres (3, 3)` looking along +y, +x, -y (distinct rotations)."""
    base = random_cameras(np.random.default_rng(12), num_cameras=3)
    R = np.stack([cv2.Rodrigues(np.array([-np.pi / 2, 0.0, 0.0]))[0] @ cv2.Rodrigues(np.array([0, 0, a]))[0]
                  for a in (0.0, np.pi / 2, np.pi)])
    t = -np.einsum("cij,cj->ci", R, centres)
    write_pose2sim_toml(Cameras(base.names, base.image_size, base.K, base.dist, R, t), tmp_path / "calib.toml")
    return tmp_path / "calib.toml"


@pytest.mark.parametrize("centres, what", [
    (np.zeros((3, 3)), r"every camera centre is at z = 0"),  # rotation and translation left at zero
    (np.array([[1.0, 0, 0], [0, 2.0, 0], [-3.0, 0, 0]]), r"every camera centre is at z = 0"),
    (np.array([[0.5, 0.5, 1.5]] * 3), r"every camera centre is at the same point \[0.5, 0.5, 1.5\]"),
])
def test_toml_placeholder_extrinsics_load_with_a_warning(tmp_path, caplog, centres, what):
    path = _toml_with_centres(tmp_path, centres)
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        cameras = load_cameras(path)
    np.testing.assert_allclose(cameras.centers, centres, atol=1e-9)
    assert len(caplog.records) == 1
    assert re.search(r"calib.toml: the extrinsics look like placeholders \(" + what + r", within 1 mm",
                     caplog.records[0].getMessage()), caplog.records[0].getMessage()


def test_toml_real_extrinsics_do_not_warn(tmp_path, caplog):
    centres = np.array([[3.0, 0.0, 1.8], [0.0, 3.0, 0.0005], [-3.0, 0.0, 1.7]])  # one camera on the floor
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        load_cameras(_toml_with_centres(tmp_path, centres))
        load_cameras(DEMO / "Calib_scene.toml")
    assert caplog.records == []


def test_demo_video_sizes_are_flagged_and_rescaled():
    cameras = load_cameras(DEMO / "Calib.qca.txt")
    sizes = [[1080, 1920], [1080, 1920], [1088, 1920], [1088, 1920]]
    warnings = check_image_sizes(cameras, sizes)
    assert len(warnings) == 2 and "camera 'cam01': video is 1080×1920 but its calibration is 1088×1920" in warnings[0]
    assert check_image_sizes(cameras, {"cam03": (1088, 1920)}) == []
    rescaled = rescale_cameras(cameras, sizes)
    assert check_image_sizes(rescaled, sizes) == []
    point = np.array([[0.1, -0.2, 1.2]])
    before, _ = project(cameras, point)
    after, _ = project(rescaled, point)
    scale = 1080 / 1088  # image edges: x_edge' = s x_edge + letterbox offset; pixel centres are edges - 0.5
    expected_x = (np.asarray(before[0, 0, 0]) + 0.5) * scale - 0.5
    expected_y = (np.asarray(before[0, 0, 1]) + 0.5) * scale + (1920 - 1920 * scale) / 2 - 0.5
    np.testing.assert_allclose(after[0, 0], [expected_x, expected_y], atol=1e-9)
    np.testing.assert_allclose(after[2:], before[2:], atol=1e-12)
    with pytest.raises(ValueError, match=r"sizes: shape \(2, 2\) found, expected \(4, 2\)"):
        check_image_sizes(cameras, sizes[:2])


def test_match_cameras():
    from test_io_keypoints import make_keypoints

    cameras = load_cameras(DEMO / "Calib_scene.toml")
    keypoints = make_keypoints(camera_names=("int_cam03_img", "int_cam01_img"))
    matched = match_cameras(cameras, keypoints)
    assert matched.names == ("int_cam03_img", "int_cam01_img")
    np.testing.assert_array_equal(matched.K[0], cameras.K[2])
    keypoints = make_keypoints(camera_names=("cam04", "cam02", "cam03", "cam01"))  # paired once normalised
    paired = match_cameras(cameras, keypoints)
    assert paired.names == ("cam04", "cam02", "cam03", "cam01")
    np.testing.assert_array_equal(paired.R[0], cameras.R[3])
    keypoints = make_keypoints(camera_names=("front", "left", "back", "right"))
    with pytest.raises(ValueError, match=r"cameras of the keypoints \['front', .*\] do not pair with those of the "
                                         r"calibration \['int_cam01_img'.*--by-order \(by_order=True"):
        match_cameras(cameras, keypoints)
    by_order = match_cameras(cameras, keypoints, by_order=True)
    assert by_order.names == ("front", "left", "back", "right")
    np.testing.assert_array_equal(by_order.R, cameras.R)
    with pytest.raises(ValueError, match=r"by position \(--by-order\): the calibration has 4 cameras .* the "
                                         r"keypoints 2"):
        match_cameras(cameras, make_keypoints(camera_names=("a", "b")), by_order=True)


# --- bad input ---

def json_calibration(cameras, **changes):
    entries = []
    for c, name in enumerate(cameras.names):
        entries.append({"name": name, "image_size": np.asarray(cameras.image_size[c]).tolist(),
                        "K": np.asarray(cameras.K[c]).tolist(), "dist": np.asarray(cameras.dist[c]).tolist(),
                        "R": np.asarray(cameras.R[c]).tolist(), "t": np.asarray(cameras.t[c]).tolist()})
    for key, value in changes.items():
        if value is None:
            del entries[1][key]
        else:
            entries[1][key] = value
    return {"cameras": entries}


@pytest.mark.parametrize("changes, message", [
    ({"K": None}, r"cameras\[1\] \('cam1'\) lacks keys \['K'\]; expected keys \['name', 'image_size', 'K'"),
    ({"R": [[1, 0], [0, 1]]}, r"camera 'cam1' field 'R': shape \(2, 2\) found, expected 3×3"),
    ({"t": [0.0, float("nan"), 1.0]}, r"camera 'cam1' field 't': non-finite values \[0.0, nan, 1.0\]"),
    ({"R": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, r"camera 'cam1' field 'R' is not a rotation: .* det = -1"),
    ({"R": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}, r"camera 'cam1' field 'R' is not a rotation: max \|RᵀR - I\| = 3"),
    ({"name": "cam0"}, r"duplicate camera names \['cam0'\]"),
    ({"dist": [0.1, 0.2, 0.3]}, r"camera 'cam1' field 'dist': 3 distortion coefficients .* expected 4"),
    ({"K": [[100, 0, 5], [0, 100, 5], [0, 0, 2]]}, r"camera 'cam1' field 'K': .* is not a camera matrix"),
    ({"image_size": [1088.5, 1920]}, r"camera 'cam1' field 'image_size': \[1088.5, 1920.0\] found, expected two"),
    ({"skew": 0}, r"cameras\[1\] \('cam1'\) has unknown keys \['skew'\]"),
    ({"t": "far"}, r"camera 'cam1' field 't': 'far' is not numeric"),
])
def test_json_errors(cameras, tmp_path, changes, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(json_calibration(cameras, **changes)))
    with pytest.raises(ValueError, match=f"{path.name}: .*{message}"):
        load_cameras(path)


def test_missing_and_unrecognised_files(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope.json: calibration file not found"):
        load_cameras(tmp_path / "nope.json")
    (tmp_path / "odd.txt").write_text("hello")
    with pytest.raises(ValueError, match=r"odd.txt: calibration format not recognised \(starts with 'hello'\)"):
        load_cameras(tmp_path / "odd.txt")
    (tmp_path / "bin.dat").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match=r"bin.dat: not a text file"):
        load_cameras(tmp_path / "bin.dat")
    (tmp_path / "list.json").write_text("{\"cams\": []}")
    with pytest.raises(ValueError, match=r"list.json: expected an object with a 'cameras' list, found \['cams'\]"):
        load_cameras(tmp_path / "list.json")
    (tmp_path / "empty.json").write_text("{\"cameras\": []}")
    with pytest.raises(ValueError, match=r"empty.json: no cameras found"):
        load_cameras(tmp_path / "empty.json")
    with pytest.raises(ValueError, match=r"is a folder without intri.yml/extri.yml; found \["):
        load_cameras(tmp_path)


def test_toml_errors(cameras, tmp_path):
    path = tmp_path / "calib.toml"
    write_pose2sim_toml(cameras, path)
    text = path.read_text()
    path.write_text(text.replace("fisheye = false", "fisheye = true", 1))
    with pytest.raises(ValueError, match=r"section \[cam0\] has fisheye = true"):
        load_cameras(path)
    path.write_text("\n".join(line for line in text.splitlines() if not line.startswith("matrix")))
    with pytest.raises(ValueError, match=r"calib.toml: section \[cam0\] lacks keys \['matrix'\]"):
        load_cameras(path)
    path.write_text(text.replace("rotation = [", "rotation = [ 1.0,", 1))
    with pytest.raises(ValueError, match=r"camera 'cam0' field 'rotation': shape \(4,\) found, expected 3"):
        load_cameras(path)
    path.write_text("[cam0\nname = 1")
    with pytest.raises(ValueError, match=r"calib.toml: not valid TOML"):
        load_cameras(path)


def test_easymocap_errors(cameras, tmp_path):
    write_easymocap(cameras, tmp_path)
    (tmp_path / "extri.yml").unlink()
    with pytest.raises(FileNotFoundError, match=r"needs intri.yml and extri.yml .* missing \['extri.yml'\]"):
        load_cameras(tmp_path / "intri.yml")
    bad = Cameras(cameras.names, cameras.image_size, cameras.K, cameras.dist,
                  cameras.R.at[1].set(np.asarray(cameras.R[1]).T), cameras.t)
    write_easymocap(cameras, tmp_path)
    rot_only = tmp_path / "rot"
    rot_only.mkdir()
    write_easymocap(bad, rot_only, rotation="matrix")
    text = (rot_only / "extri.yml").read_text()
    (tmp_path / "extri.yml").write_text(text.replace("R_", "XX_"))  # rotation matrices differ from R_ vectors
    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_APPEND)
    for c, name in enumerate(cameras.names):
        fs.write(f"R_{name}", cv2.Rodrigues(np.asarray(cameras.R[c]))[0])
    fs.release()
    with pytest.raises(ValueError, match=r"camera 'cam1': Rot_cam1 and Rodrigues\(R_cam1\) differ by"):
        load_cameras(tmp_path)
    write_easymocap(cameras, tmp_path)
    text = (tmp_path / "intri.yml").read_text()
    (tmp_path / "intri.yml").write_text(text.replace("K_cam2", "KK_cam2"))
    with pytest.raises(ValueError, match=r"intri.yml: camera 'cam2': missing key 'K_cam2'"):
        load_cameras(tmp_path)
    write_easymocap(cameras, tmp_path)
    fs = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("names", ["other"])
    fs.release()
    with pytest.raises(ValueError, match=r"no camera is in both files: intri.yml names \['cam0', 'cam1', 'cam2'\], "
                                         r"extri.yml \['other'\]"):
        load_cameras(tmp_path)


def test_easymocap_uses_the_cameras_both_files_name(tmp_path, caplog):
    """EasyMocap keeps every camera it calibrated in intri.yml (32 here) and one session's in extri.yml (11): the 11
    load, in intri.yml's order, and one warning names the 21 left out."""
    many = random_cameras(np.random.default_rng(11), num_cameras=32)
    session = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31]
    write_easymocap(many, tmp_path)
    extri_only = tmp_path / "session"
    extri_only.mkdir()
    write_easymocap(many.select([many.names[c] for c in session[::-1]]), extri_only)  # another order
    (tmp_path / "extri.yml").write_text((extri_only / "extri.yml").read_text())
    with caplog.at_level(logging.WARNING, logger="smplx_jax.io"):
        loaded = load_cameras(tmp_path)
    assert_same_cameras(loaded, many.select([many.names[c] for c in session]))
    left_out = [name for c, name in enumerate(many.names) if c not in session]
    assert [r.getMessage().split(": ", 1)[1] for r in caplog.records] == [
        f"using the 11 cameras both files name; left out 21 only in intri.yml: {left_out}"]


def test_qualisys_errors(cameras, tmp_path):
    path = tmp_path / "calib.qca.txt"
    write_qualisys(cameras, path)
    text = path.read_text()
    path.write_text(re.sub(r'r11="[^"]*"', 'r11="2.5"', text, count=1))
    with pytest.raises(ValueError, match=r"camera 'cam0' field 'transform r11..r33' is not a rotation"):
        load_cameras(path)
    path.write_text(text.replace("focalLengthU=", "focalU=", 1))
    with pytest.raises(ValueError, match=r"camera 'cam0': <intrinsic> lacks attribute 'focalLengthU'"):
        load_cameras(path)
    path.write_text(text.replace('x="', 'x="abc', 1))
    with pytest.raises(ValueError, match=r"camera 'cam0': <transform x='abc[^']*'> is not a number"):
        load_cameras(path)
    path.write_text("<calibration><cameras></cameras></calibration>")
    with pytest.raises(ValueError, match=r"no <cameras><camera> elements"):
        load_cameras(path)
    path.write_text("<calibration><cameras>")
    with pytest.raises(ValueError, match=r"calib.qca.txt: not valid XML"):
        load_cameras(path)
