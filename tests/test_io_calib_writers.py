"""Calibration writers: every format read -> write -> read exactly, the files read the way Pose2Sim and EasyMocap
read them (their own key layout, projected with OpenCV), the real Pose2Sim demo calibrations written back, and
every error."""

import tomllib
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import cv2
import numpy as np
import pytest

from smplx_jax.cameras import Cameras, project
from smplx_jax.cli._main import main
from smplx_jax.io import load_cameras, save_cameras
from test_cameras import random_cameras
from test_io_calibration import DEMO, assert_same_cameras

ROUND_TRIP_TOL = 1e-9
PROJECTION_TOL_PX = 1e-6
FORMAT_PATHS = {"json": "calib.json", "pose2sim": "calib.toml", "easymocap": "yml", "qualisys": "calib.qca.txt"}


@pytest.fixture
def cameras():
    return random_cameras(np.random.default_rng(30), num_cameras=3)


@pytest.fixture
def points():
    return np.random.default_rng(31).normal(0, 0.4, (20, 3)) + [0, 0, 1]


def output_path(tmp_path: Path, format: str) -> Path:
    path = tmp_path / FORMAT_PATHS[format]
    if format == "easymocap":
        path.mkdir()
    return path


@pytest.mark.parametrize("format", list(FORMAT_PATHS))
@pytest.mark.parametrize("by", ["suffix", "format"])
def test_round_trip(cameras, tmp_path, format, by):
    path = output_path(tmp_path, format)
    save_cameras(cameras, path, **({"format": format} if by == "format" else {}))
    assert_same_cameras(load_cameras(path), cameras, ROUND_TRIP_TOL)
    again = tmp_path / "again"
    again.mkdir()
    second = output_path(again, format)
    save_cameras(load_cameras(path), second)
    assert_same_cameras(load_cameras(second), cameras, ROUND_TRIP_TOL)
    leftovers = [p.name for p in tmp_path.rglob(".*tmp*")]
    assert leftovers == [], f"temporary files left behind: {leftovers}"


@pytest.mark.parametrize("source", ["Calib_scene.toml", "Calib.qca.txt"])
@pytest.mark.parametrize("format", list(FORMAT_PATHS))
def test_demo_calibrations_round_trip(tmp_path, source, format):
    cameras = load_cameras(DEMO / source)
    path = output_path(tmp_path, format)
    save_cameras(cameras, path)
    assert_same_cameras(load_cameras(path), cameras, ROUND_TRIP_TOL)


def test_demo_toml_written_back_equals_the_original(tmp_path):
    """Pose2Sim's demo calibration, read and written again, holds the same tables and values as the file itself."""
    save_cameras(load_cameras(DEMO / "Calib_scene.toml"), tmp_path / "calib.toml")
    original = tomllib.loads((DEMO / "Calib_scene.toml").read_text())
    written = tomllib.loads((tmp_path / "calib.toml").read_text())
    assert list(written) == list(original)
    assert written["metadata"] == original["metadata"]
    for section in original:
        if section == "metadata":
            continue
        assert set(written[section]) == set(original[section]), section
        assert written[section]["name"] == original[section]["name"]
        assert written[section]["fisheye"] is False
        for key in ("size", "matrix", "distortions", "translation"):
            np.testing.assert_allclose(written[section][key], original[section][key], rtol=0, atol=1e-12,
                                       err_msg=f"{section}.{key}")
        # the rotation goes through a matrix and back: the same rotation, to Rodrigues' round-off
        np.testing.assert_allclose(written[section]["rotation"], original[section]["rotation"], atol=1e-12)


def test_demo_qca_written_back_equals_the_original(tmp_path):
    """Qualisys attributes written from the demo rig equal the original file's (window, intrinsics, pose)."""
    save_cameras(load_cameras(DEMO / "Calib.qca.txt"), tmp_path / "calib.qca.txt")

    def attributes(path):
        root = ElementTree.parse(path).getroot()
        return {camera.get("serial"): {tag: camera.find(tag).attrib for tag in ("fov_video", "transform", "intrinsic")}
                for camera in root.findall("cameras/camera")}

    original, written = attributes(DEMO / "Calib.qca.txt"), attributes(tmp_path / "calib.qca.txt")
    assert list(written) == list(original)
    for serial in original:
        assert written[serial]["fov_video"] == original[serial]["fov_video"], serial
        for tag in ("transform", "intrinsic"):
            for key, value in written[serial][tag].items():
                if key == "skew":
                    continue
                expected = float(original[serial][tag][key])
                assert float(value) == pytest.approx(expected, rel=1e-12, abs=1e-9), f"{serial} <{tag} {key}>"


def test_pose2sim_toml_reads_as_pose2sim_reads_it(cameras, points, tmp_path):
    """Pose2Sim's reader: the tables other than metadata, `size`, `matrix`, `distortions`, `rotation` (Rodrigues)
    and `translation` given to OpenCV; the projections equal ours."""
    save_cameras(cameras, tmp_path / "calib.toml")
    calib = tomllib.loads((tmp_path / "calib.toml").read_text())
    keys = [key for key in calib if key != "metadata" and isinstance(calib[key], dict)]
    assert keys == list(cameras.names)
    ours, _ = project(cameras, points)
    for c, key in enumerate(keys):
        table = calib[key]
        assert table["size"] == np.asarray(cameras.image_size[c], float).tolist()
        pixels, _ = cv2.projectPoints(points, np.array(table["rotation"]), np.array(table["translation"]),
                                      np.array(table["matrix"]), np.array(table["distortions"]))
        np.testing.assert_allclose(pixels[:, 0], ours[c], atol=PROJECTION_TOL_PX, err_msg=key)


def test_easymocap_reads_as_easymocap_reads_it(cameras, points, tmp_path):
    """EasyMocap's read_camera: `names`, then per camera K_, dist_, H_, W_ (intri) and Rot_ / R_, T_ (extri)
    through OpenCV's FileStorage; the projections equal ours."""
    save_cameras(cameras, tmp_path)
    intri = cv2.FileStorage(str(tmp_path / "intri.yml"), cv2.FILE_STORAGE_READ)
    extri = cv2.FileStorage(str(tmp_path / "extri.yml"), cv2.FILE_STORAGE_READ)
    names = intri.getNode("names")
    assert [names.at(i).string() for i in range(names.size())] == list(cameras.names)
    ours, _ = project(cameras, points)
    for c, name in enumerate(cameras.names):
        K, dist = intri.getNode(f"K_{name}").mat(), intri.getNode(f"dist_{name}").mat()
        assert dist.shape == (1, 5)
        assert (intri.getNode(f"W_{name}").real(), intri.getNode(f"H_{name}").real()) == \
            tuple(float(v) for v in cameras.image_size[c])
        rvec, rot, T = (extri.getNode(f"{key}_{name}").mat() for key in ("R", "Rot", "T"))
        assert rvec.shape == (3, 1) and T.shape == (3, 1)
        np.testing.assert_allclose(cv2.Rodrigues(rvec)[0], rot, atol=1e-12)
        pixels, _ = cv2.projectPoints(points, rvec, T, K, dist)
        np.testing.assert_allclose(pixels[:, 0], ours[c], atol=PROJECTION_TOL_PX, err_msg=name)


@pytest.mark.parametrize("name", ["intri.yml", "extri.yml"])
def test_easymocap_by_file_name(cameras, tmp_path, name):
    save_cameras(cameras, tmp_path / name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["extri.yml", "intri.yml"]
    assert_same_cameras(load_cameras(tmp_path), cameras, ROUND_TRIP_TOL)


def test_writer_errors(cameras, tmp_path):
    with pytest.raises(ValueError, match=r"calib.txt: cannot tell the calibration format from the name; expected a "
                                         r"\.json, \.toml, \.qca\.txt"):
        save_cameras(cameras, tmp_path / "calib.txt")
    with pytest.raises(ValueError, match=r"format: 'opencv' found, expected one of \['json', 'pose2sim'"):
        save_cameras(cameras, tmp_path / "calib.json", format="opencv")
    with pytest.raises(FileNotFoundError, match=r"new: folder .*nowhere does not exist; create it first"):
        save_cameras(cameras, tmp_path / "nowhere" / "new", format="easymocap")
    assert not (tmp_path / "nowhere").exists()
    (tmp_path / "afile").write_text("a file where the folder goes")
    with pytest.raises(NotADirectoryError, match=r"afile is a file; expected a folder for intri.yml"):
        save_cameras(cameras, tmp_path / "afile", format="easymocap")
    skewed = Cameras(cameras.names, cameras.image_size, cameras.K.at[1, 0, 1].set(0.5), cameras.dist, cameras.R,
                     cameras.t)
    with pytest.raises(ValueError, match=r"calib.qca.txt: camera 'cam1' field 'K': skew 0.5 found, expected 0"):
        save_cameras(skewed, tmp_path / "calib.qca.txt")
    reserved = Cameras(("cam0", "metadata", "cam2"), cameras.image_size, cameras.K, cameras.dist, cameras.R,
                       cameras.t)
    with pytest.raises(ValueError, match=r"a camera is named 'metadata', which Pose2Sim reserves"):
        save_cameras(reserved, tmp_path / "calib.toml")
    assert not (tmp_path / "calib.qca.txt").exists() and not (tmp_path / "calib.toml").exists()


def test_convert_command(tmp_path, capsys):
    assert main(["convert", str(DEMO / "Calib.qca.txt"), str(tmp_path / "calib.toml")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert_same_cameras(load_cameras(tmp_path / "calib.toml"), load_cameras(DEMO / "Calib.qca.txt"),
                        ROUND_TRIP_TOL)
    (tmp_path / "easymocap").mkdir()
    assert main(["convert", str(tmp_path / "calib.toml"), str(tmp_path / "easymocap")]) == 0
    assert_same_cameras(load_cameras(tmp_path / "easymocap"), load_cameras(DEMO / "Calib.qca.txt"),
                        ROUND_TRIP_TOL)
    assert main(["convert", str(tmp_path / "calib.toml"), str(tmp_path / "new"), "--format", "easymocap"]) == 0
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["extri.yml", "intri.yml"]  # folder created
    assert_same_cameras(load_cameras(tmp_path / "new"), load_cameras(DEMO / "Calib.qca.txt"), ROUND_TRIP_TOL)
    assert main(["convert", str(tmp_path / "calib.toml"), str(tmp_path / "out.dat"), "--format", "json"]) == 0
    assert_same_cameras(load_cameras(tmp_path / "out.dat"), load_cameras(DEMO / "Calib.qca.txt"), ROUND_TRIP_TOL)
    assert main(["convert", str(tmp_path / "missing.toml"), str(tmp_path / "x.json")]) == 2
    assert "missing.toml: calibration file not found" in capsys.readouterr().err
