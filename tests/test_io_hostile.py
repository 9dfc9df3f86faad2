"""Hostile input to the readers (issue 15, items 7, 8, 9, 11, 12): each case raises ValueError / FileNotFoundError
naming the file and the field, never another exception; and random corruptions of valid files (bit flips, truncations,
renamed keys, scaled arrays) either load a valid object or raise one of those two."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from smplx_jax.cameras import Cameras
from smplx_jax.io import load_cameras, load_fit, load_keypoints, save_cameras, save_fit, save_keypoints
from smplx_jax.io._npz import read_npz
from test_cameras import random_cameras
from test_io_calibration import assert_same_cameras, write_easymocap, write_pose2sim_toml, write_qualisys
from test_io_keypoints import make_keypoints
from test_io_results import fit_kwargs

DOCUMENTED_ERRORS = (ValueError, FileNotFoundError)
CORRUPTIONS_PER_FILE = 24
"""Random corruptions tried per valid file in the property test (seeded)."""


@pytest.fixture
def cameras() -> Cameras:
    return random_cameras(np.random.default_rng(3), num_cameras=2)


# --- calibrations -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.8])
def test_truncated_easymocap_names_the_file(cameras, tmp_path, fraction):
    """OpenCV reports a broken YAML as cv2.error wrapped in SystemError; both become a ValueError."""
    write_easymocap(cameras, tmp_path)
    text = (tmp_path / "intri.yml").read_text()
    (tmp_path / "intri.yml").write_text(text[:int(fraction * len(text))])
    with pytest.raises(ValueError, match=r"intri.yml: "):
        load_cameras(tmp_path)


def test_qualisys_non_numeric_optional_attribute_names_it(cameras, tmp_path):
    path = tmp_path / "calib.qca.txt"
    write_qualisys(cameras, path)
    text = path.read_text()
    assert 'radialDistortion3="' in text
    path.write_text(re.sub(r'radialDistortion3="[^"]*"', 'radialDistortion3="abc"', text, count=1))
    with pytest.raises(ValueError, match=r"calib.qca.txt: camera 'cam0': <intrinsic radialDistortion3='abc'> is not "
                                         r"a number"):
        load_cameras(path)
    path.write_text(re.sub(r' radialDistortion3="[^"]*"', "", text))  # optional: k3 = 0 without it
    assert np.all(np.asarray(load_cameras(path).dist)[:, 4] == 0)


@pytest.mark.parametrize("header", ["# Pose2Sim calibration\n", "\n# a\n  # b\n\n"])
def test_toml_with_leading_comments_is_recognised(cameras, tmp_path, header):
    path = tmp_path / "calib.toml"
    write_pose2sim_toml(cameras, path)
    expected = load_cameras(path)
    path.write_text(header + path.read_text())
    assert_same_cameras(load_cameras(path), expected)


def zero_camera_files(folder: Path) -> dict[str, Path]:
    """A calibration with no cameras in each format."""
    (folder / "empty.json").write_text('{"cameras": []}')
    (folder / "empty.toml").write_text("# no cameras\n[metadata]\nadjusted = false\nerror = 0.0\n")
    (folder / "empty.qca.txt").write_text("<calibration><cameras></cameras></calibration>")
    easymocap = folder / "easymocap"
    easymocap.mkdir()
    for name in ("intri.yml", "extri.yml"):
        (easymocap / name).write_text("%YAML:1.0\n---\nnames: []\n")
    return {"json": folder / "empty.json", "toml": folder / "empty.toml", "qualisys": folder / "empty.qca.txt",
            "easymocap": easymocap}


@pytest.mark.parametrize("kind", ["json", "toml", "qualisys", "easymocap"])
def test_zero_cameras_is_named(tmp_path, kind):
    path = zero_camera_files(tmp_path)[kind]
    with pytest.raises(ValueError, match=rf"{re.escape(path.name)}.*(no cameras found|no <cameras><camera>|"
                                         rf"missing key 'names')"):
        load_cameras(path)


# --- keypoint and fit files ---------------------------------------------------------------------------------------

def saved_arrays(tmp_path: Path) -> dict[str, np.ndarray]:
    save_keypoints(make_keypoints(num_frames=3), tmp_path / "good.npz")
    with np.load(tmp_path / "good.npz") as data:
        return {key: data[key] for key in data.files}


def drop_cameras(arrays: dict) -> dict:
    return {key: value[:0] if key not in ("fps",) else value for key, value in arrays.items()}


@pytest.mark.parametrize("change, message", [
    (lambda a: {**a, "body": a["body"].astype(str)}, r"body: dtype <U\d+ found, expected numbers"),
    (lambda a: {**a, "fps": np.array([30.0, 30.0])}, r"fps: shape \(2,\) found, expected a single number"),
    (lambda a: {**a, "fps": np.array("thirty")}, r"fps: dtype <U6 found, expected numbers"),
    (lambda a: {**a, "image_size": a["image_size"].astype(str)}, r"image_size: dtype <U\d+ found, expected numbers"),
    (lambda a: {**a, "camera_names": np.array([1, 2])}, r"camera_names: dtype int64 found, expected text"),
    (lambda a: {**a, "camera_names": np.array("cam01")}, r"camera_names: shape \(\) found, expected a list"),
    (drop_cameras, r"camera_names: no cameras found; expected at least one"),
    (lambda a: {**a, **{p: a[p][:, :0] for p in ("body", "left_hand", "right_hand", "face")}},
     r"body: shape \(2, 0, 33, 3\) found, no frames; expected at least one"),
])
def test_malformed_keypoint_arrays_are_named(tmp_path, change, message):
    path = tmp_path / "bad.npz"
    np.savez(path, **change(saved_arrays(tmp_path)))
    with pytest.raises(ValueError, match=rf"bad.npz: {message}"):
        load_keypoints(path)


def saved_fit(tmp_path: Path) -> dict[str, np.ndarray]:
    save_fit(tmp_path / "fit.npz", **fit_kwargs())
    with np.load(tmp_path / "fit.npz") as data:
        return {key: data[key] for key in data.files}


@pytest.mark.parametrize("change, message", [
    (lambda a: {**a, "fps": np.array([60.0, 60.0])}, r"fps: shape \(2,\) found, expected a single number"),
    (lambda a: {**a, "fps": np.array(-1.0)}, r"fps: -1.0 found, expected a positive frame rate"),
    (lambda a: {**a, "joints": a["joints"].astype(str)}, r"joints: dtype <U\d+ found, expected numbers"),
    (lambda a: {**a, "joints": a["joints"][:, :55]}, r"joints: shape \(4, 55, 3\) found, expected \(4, 127, 3\)"),
    (lambda a: {**a, "joints": np.full_like(a["joints"], np.inf)}, r"joints: 1524 non-finite values"),
    (lambda a: {**a, "camera_names": np.array([1, 2])}, r"camera_names: dtype int64 found, expected text"),
    (lambda a: {**a, "reprojection_error_px": a["reprojection_error_px"][:, :1]},
     r"reprojection_error_px: shape \(4, 1\) found, expected \(4, 2\)"),
    (lambda a: {**a, "model_name": np.array(["a", "b"])}, r"model_name: shape \(2,\) found, expected one string"),
    (lambda a: {**a, "betas": a["betas"].astype(str)}, r"betas: expected finite floating-point values"),
])
def test_malformed_fit_arrays_are_named(tmp_path, change, message):
    path = tmp_path / "bad.npz"
    np.savez(path, **change(saved_fit(tmp_path)))
    with pytest.raises(ValueError, match=rf"bad.npz: {message}"):
        load_fit(path)


@pytest.mark.parametrize("reader", [read_npz, load_keypoints, load_fit])
def test_truncated_and_folder_npz(tmp_path, reader):
    save_keypoints(make_keypoints(num_frames=3), tmp_path / "good.npz")
    data = (tmp_path / "good.npz").read_bytes()
    for cut in (0, 10, len(data) // 3, len(data) - 30):
        (tmp_path / "cut.npz").write_bytes(data[:cut])
        with pytest.raises(ValueError, match=r"cut.npz: not a readable .npz file"):
            reader(tmp_path / "cut.npz")
    with pytest.raises(FileNotFoundError, match=r"absent.npz: .*not found"):
        reader(tmp_path / "absent.npz")


def test_folder_for_an_npz_is_named(tmp_path):
    with pytest.raises(IsADirectoryError, match=r"is a directory; expected an .npz file"):
        read_npz(tmp_path)


# --- property: random corruptions of valid files ------------------------------------------------------------------

def flip_bits(data: bytes, rng) -> bytes:
    out = bytearray(data)
    for position in rng.integers(0, len(out), rng.integers(1, 8)):
        out[position] ^= 1 << int(rng.integers(0, 8))
    return bytes(out)


def corrupt_bytes(data: bytes, rng) -> bytes:
    if rng.random() < 0.5:
        return flip_bits(data, rng)
    return data[:int(rng.integers(0, len(data)))]


def corrupt_npz(path: Path, out: Path, rng) -> None:
    """Bit flips or a truncation of the file, or an archive with a key renamed, dropped or one array scaled,
    reshaped or retyped."""
    kind = rng.integers(0, 4)
    if kind < 2:
        out.write_bytes(corrupt_bytes(path.read_bytes(), rng))
        return
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    keys = sorted(arrays)
    key = keys[int(rng.integers(0, len(keys)))]
    action = rng.integers(0, 5)
    if action == 0:
        arrays[key + "_renamed"] = arrays.pop(key)
    elif action == 1:
        del arrays[key]
    elif action == 2 and arrays[key].dtype.kind in "biuf":
        arrays[key] = arrays[key] * rng.choice([-1.0, 0.0, 1e3, np.nan, np.inf])
    elif action == 3:
        arrays[key] = arrays[key].reshape(-1)
    else:
        arrays[key] = arrays[key].astype(str)
    np.savez(out, **arrays)


def valid_files(cameras: Cameras, folder: Path) -> dict[str, Path]:
    save_cameras(cameras, folder / "calib.json")
    write_pose2sim_toml(cameras, folder / "calib.toml")
    write_qualisys(cameras, folder / "calib.qca.txt")
    (folder / "easymocap").mkdir()
    write_easymocap(cameras, folder / "easymocap")
    save_keypoints(make_keypoints(num_frames=3), folder / "keypoints.npz")
    save_fit(folder / "fit.npz", **fit_kwargs())
    return {"calib.json": folder / "calib.json", "calib.toml": folder / "calib.toml",
            "calib.qca.txt": folder / "calib.qca.txt", "intri.yml": folder / "easymocap" / "intri.yml",
            "extri.yml": folder / "easymocap" / "extri.yml", "keypoints.npz": folder / "keypoints.npz",
            "fit.npz": folder / "fit.npz"}


def check_loaded(name: str, value) -> None:
    """A reader that did not raise returned a valid object of its type."""
    if name.startswith(("calib", "intri", "extri")):
        assert isinstance(value, Cameras) and len(value.names) >= 1
        assert np.all(np.isfinite(np.asarray(value.K))) and np.all(np.isfinite(np.asarray(value.t)))
    elif name == "keypoints.npz":
        assert value.num_cameras >= 1 and value.num_frames >= 1
        assert all(np.all(np.isfinite(part)) for part in value.parts().values())
    else:
        assert value["joints"].shape[1:] == (127, 3) and np.all(np.isfinite(value["joints"]))


@pytest.mark.parametrize("name", ["calib.json", "calib.toml", "calib.qca.txt", "intri.yml", "extri.yml",
                                  "keypoints.npz", "fit.npz"])
def test_random_corruptions_load_or_raise_the_documented_error(cameras, tmp_path, name):
    path = valid_files(cameras, tmp_path)[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    original = path.read_bytes()
    reader = {"keypoints.npz": load_keypoints, "fit.npz": load_fit}.get(name, load_cameras)
    outcomes = {"loaded": 0, "refused": 0}
    for trial in range(CORRUPTIONS_PER_FILE):
        if name.endswith(".npz"):
            target = tmp_path / f"corrupt{trial}.npz"
            corrupt_npz(path, target, rng)
        else:
            target = path
            target.write_bytes(corrupt_bytes(original, rng))
        try:
            value = reader(target)
        except DOCUMENTED_ERRORS as error:
            assert str(target.name) in str(error) or str(target.parent) in str(error), str(error)
            outcomes["refused"] += 1
        except Exception as error:  # noqa: BLE001 - the point of the test
            pytest.fail(f"{name}, corruption {trial}: {type(error).__name__}: {error}")
        else:
            check_loaded(name, value)
            outcomes["loaded"] += 1
    assert outcomes["refused"] > 0, outcomes  # the corruptions do reach the checks


def test_zip_directory_naming_a_missing_member(tmp_path):
    """An archive whose member is not a .npy (zipfile reads it; numpy refuses it): a ValueError naming the file."""
    with zipfile.ZipFile(tmp_path / "odd.npz", "w") as archive:
        archive.writestr("body.npy", b"not an array")
    with pytest.raises(ValueError, match=r"odd.npz: not a readable .npz file"):
        read_npz(tmp_path / "odd.npz")


# --- the same through the command line: exit code 2, one line naming the file, nothing written ----------------------

def run_cli(argv: list[str]) -> tuple[int, str]:
    import contextlib
    import io

    from smplx_jax.cli import main

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, err.getvalue()


def bad_inputs(cameras: Cameras, folder: Path) -> dict[str, tuple[Path, Path, str]]:
    """Name -> (calibration, keypoints, what the error line must contain), each with one bad file."""
    good_calib = folder / "calib.json"
    save_cameras(cameras, good_calib)
    good_keypoints = folder / "keypoints.npz"
    save_keypoints(make_keypoints(camera_names=cameras.names, num_frames=3), good_keypoints)
    arrays = saved_arrays(folder)
    cases = {}
    (folder / "easymocap").mkdir()
    write_easymocap(cameras, folder / "easymocap")
    text = (folder / "easymocap" / "intri.yml").read_text()
    (folder / "easymocap" / "intri.yml").write_text(text[: len(text) // 2])
    cases["truncated intri.yml"] = (folder / "easymocap", good_keypoints, "intri.yml: ")
    write_qualisys(cameras, folder / "calib.qca.txt")
    text = (folder / "calib.qca.txt").read_text()
    (folder / "calib.qca.txt").write_text(re.sub(r'radialDistortion3="[^"]*"', 'radialDistortion3="abc"', text))
    cases["qca radialDistortion3=abc"] = (folder / "calib.qca.txt", good_keypoints, "radialDistortion3='abc'")
    for name, change, message in [
        ("body as strings", lambda a: {**a, "body": a["body"].astype(str)}, "body: dtype"),
        ("fps of shape (2,)", lambda a: {**a, "fps": np.array([30.0, 30.0])}, "fps: shape (2,)"),
        ("zero cameras", drop_cameras, "camera_names: no cameras found"),
    ]:
        path = folder / f"{name.replace(' ', '_')}.npz"
        np.savez(path, **change(arrays))
        cases[name] = (good_calib, path, f"{path.name}: {message}")
    data = good_keypoints.read_bytes()
    (folder / "cut.npz").write_bytes(data[: len(data) // 2])
    cases["truncated keypoints"] = (good_calib, folder / "cut.npz", "cut.npz: not a readable .npz file")
    (folder / "empty.toml").write_text("# no cameras\n[metadata]\nadjusted = false\n")
    cases["calibration without cameras"] = (folder / "empty.toml", good_keypoints, "empty.toml: no cameras found")
    return cases


CLI_CASES = ["truncated intri.yml", "qca radialDistortion3=abc", "body as strings", "fps of shape (2,)",
             "zero cameras", "truncated keypoints", "calibration without cameras"]


@pytest.mark.parametrize("case", CLI_CASES)
def test_fit_refuses_bad_input_in_one_line(cameras, tmp_path, case):
    calib, keypoints, expected = bad_inputs(cameras, tmp_path)[case]
    out = tmp_path / "out"
    code, err = run_cli(["fit", "--calib", str(calib), "--keypoints", str(keypoints), "--out", str(out), "--quiet"])
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("smplx-jax fit: error: ") and expected in lines[0], lines[0]
    assert not out.exists() or not any(out.iterdir()), "nothing may be written for bad input"
