"""`smplx-jax eval` refuses what would give a silently wrong number (issue 15, items 5, 9, 13): ground truth in
millimetres read as metres, non-finite values in the fit, a damaged archive, a folder as `--json`; and converts
millimetres when told (`--gt-units mm`)."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from smplx_jax.cli import main
from smplx_jax.evaluation import BODY_EXTENT_RANGE_M, body_extent, ground_truth_in_metres

NUM_FRAMES, NUM_JOINTS = 5, 127
NOISE_M = 0.01


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def files(tmp_path):
    """fit.npz: a 1.7 m tall column of joints; gt.npz: the same moved by noise of NOISE_M; and the expected MPJPE."""
    rng = np.random.default_rng(0)
    joints = np.zeros((NUM_FRAMES, NUM_JOINTS, 3))
    joints[..., 1] = np.linspace(0.0, 1.7, NUM_JOINTS)  # head to toe
    joints[..., 0] = rng.uniform(-0.3, 0.3, (NUM_FRAMES, NUM_JOINTS))
    gt = joints + rng.normal(0, NOISE_M, joints.shape)
    np.savez(tmp_path / "fit.npz", joints=joints)
    np.savez(tmp_path / "gt.npz", joints=gt, fps=np.float64(30.0))
    np.savez(tmp_path / "gt_mm.npz", joints=gt * 1000.0, fps=np.float64(30.0))
    expected_mm = 1000.0 * np.linalg.norm(joints[:, :55] - gt[:, :55], axis=-1).mean()
    return tmp_path, expected_mm


def one_error_line(err: str, *fragments: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def test_metres_evaluate(files):
    folder, expected_mm = files
    code, out, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "gt.npz"),
                          "--json", str(folder / "m.json")])
    assert code == 0, err
    assert json.loads((folder / "m.json").read_text())["groups"]["body"]["mpjpe_mm"] == pytest.approx(expected_mm)


def test_millimetres_are_refused_with_a_hint(files):
    folder, _ = files
    code, out, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "gt_mm.npz"),
                          "--json", str(folder / "m.json")])
    assert code == 2
    one_error_line(err, "gt_mm.npz: joints: read as m, the body is", "looks like mm", "--gt-units mm")
    assert not (folder / "m.json").exists() and "MPJPE" not in out


def test_millimetres_are_converted_when_told(files):
    folder, expected_mm = files
    code, out, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "gt_mm.npz"),
                          "--gt-units", "mm", "--json", str(folder / "mm.json")])
    assert code == 0, err
    assert "converted from mm to metres" in out
    assert json.loads((folder / "mm.json").read_text())["groups"]["body"]["mpjpe_mm"] == pytest.approx(expected_mm)
    code, _, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "gt.npz"), "--gt-units", "mm"])
    assert code == 2
    one_error_line(err, "gt.npz: joints: read as mm", "looks like m ", "--gt-units m)")


def test_non_finite_fit_values_are_refused(files):
    folder, _ = files
    with np.load(folder / "fit.npz") as data:
        joints = data["joints"].copy()
    joints[2, 7, 1] = np.inf
    np.savez(folder / "bad_fit.npz", joints=joints)
    code, out, err = run(["eval", "--fit", str(folder / "bad_fit.npz"), "--gt", str(folder / "gt.npz")])
    assert code == 2
    one_error_line(err, "bad_fit.npz: joints: 1 non-finite values (NaN or inf) in frames 2")


def test_ground_truth_nan_is_missing_but_inf_is_refused(files):
    folder, _ = files
    with np.load(folder / "gt.npz") as data:
        gt = data["joints"].copy()
    gt[1, 3] = np.nan
    np.savez(folder / "gap.npz", joints=gt)
    code, _, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "gap.npz"),
                        "--json", str(folder / "gap.json")])
    assert code == 0, err
    body = json.loads((folder / "gap.json").read_text())["groups"]["body"]
    assert body["valid_fraction"] == pytest.approx(1 - 1 / (NUM_FRAMES * 55))
    gt[1, 3] = np.inf
    np.savez(folder / "inf.npz", joints=gt)
    code, _, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "inf.npz")])
    assert code == 2
    one_error_line(err, "inf.npz: joints: 3 infinite values")


def test_truncated_fit_is_named(files):
    folder, _ = files
    data = (folder / "fit.npz").read_bytes()
    (folder / "cut.npz").write_bytes(data[: len(data) // 2])
    code, _, err = run(["eval", "--fit", str(folder / "cut.npz"), "--gt", str(folder / "gt.npz")])
    assert code == 2
    one_error_line(err, "cut.npz: not a readable .npz file")


def test_json_folder_is_refused_before_any_work(files):
    folder, _ = files
    (folder / "out").mkdir()
    code, _, err = run(["eval", "--fit", str(folder / "absent.npz"), "--gt", str(folder / "gt.npz"),
                        "--json", str(folder / "out")])
    assert code == 2
    one_error_line(err, "--json", "out: is a directory; expected a file name")
    (folder / "afile").write_text("x")
    code, _, err = run(["eval", "--fit", str(folder / "fit.npz"), "--gt", str(folder / "gt.npz"),
                        "--json", str(folder / "afile" / "m.json")])
    assert code == 2
    one_error_line(err, "afile is a file")
    assert sorted(p.name for p in (folder / "out").iterdir()) == []


def test_extent_of_a_person():
    """The size used for the unit check: the box diagonal of the kinematic joints, median over frames."""
    joints = np.zeros((3, 55, 3))
    joints[:, 1] = [0.3, 1.2, 0.4]  # |(0.3, 1.2, 0.4)| = 1.3
    joints[1, 2] = [np.nan, 0, 0]  # a missing joint does not count
    assert body_extent(joints) == pytest.approx(1.3)
    assert BODY_EXTENT_RANGE_M[0] <= 1.3 <= BODY_EXTENT_RANGE_M[1]
    with pytest.raises(ValueError, match=r"ground-truth units 'cm': expected one of \['m', 'mm'\]"):
        ground_truth_in_metres(joints, units="cm")
    with pytest.raises(ValueError, match=r"g.npz: joints: no frame has 2 finite kinematic joints"):
        ground_truth_in_metres(np.full((2, 55, 3), np.nan), source="g.npz")
    with pytest.raises(ValueError, match=r"read as m, the body is 0.013 m across .*expected a person, 0.25-4.0 m$"):
        ground_truth_in_metres(joints / 100)  # centimetres read as metres, not millimetres: no hint
    metres, vertices = ground_truth_in_metres(joints * 1000, np.ones((3, 4, 3)), units="mm")
    np.testing.assert_allclose(metres, joints)
    np.testing.assert_allclose(vertices, 1e-3)


def test_per_joint_error_plot(files, tmp_path):
    """`eval --plot PNG` draws the 55 joints' errors; one joint made 10 cm worse stands out as the tallest bar."""
    import cv2

    folder, _ = files
    with np.load(folder / "fit.npz") as data:
        joints = data["joints"].copy()
    joints[:, 20, 0] += 0.1  # left wrist 10 cm off in every frame
    np.savez(folder / "fit_wrist.npz", joints=joints)
    code, out, err = run(["eval", "--fit", str(folder / "fit_wrist.npz"), "--gt", str(folder / "gt.npz"),
                          "--plot", str(tmp_path / "joints.png")])
    assert code == 0, err
    image = cv2.imread(str(tmp_path / "joints.png"))
    assert image is not None and image.shape[1] > 600
    blue = (image[..., 0] > 150) & (image[..., 2] < 120)  # tab:blue bars
    columns = np.flatnonzero(blue.any(0))
    heights = blue.sum(0)
    tallest = int(np.argmax(heights))
    bars = np.split(columns, np.flatnonzero(np.diff(columns) > 1) + 1)
    assert len(bars) >= 50, f"expected a bar per joint, found {len(bars)}"
    index = next(i for i, bar in enumerate(bars) if tallest in bar)
    assert index == 20, f"the tallest bar is joint {index}, expected the left wrist (20)"
