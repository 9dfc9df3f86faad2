"""Atomic writes leave nothing behind (issue 15, item 13): temporary files of killed runs are removed by the next
write into the folder, temporaries are never nested, and a folder as the target says so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from smplx_jax.io import atomic_write, save_amass, save_fit

ROOT = Path(__file__).resolve().parents[1]
NUM_FRAMES = 2


def params(num_frames: int = NUM_FRAMES) -> dict:
    shapes = {"betas": (10,), "expression": (num_frames, 10), "global_orient": (num_frames, 3),
              "transl": (num_frames, 3), "body_pose": (num_frames, 21, 3), "jaw_pose": (num_frames, 3),
              "leye_pose": (num_frames, 3), "reye_pose": (num_frames, 3), "left_hand_pose": (num_frames, 15, 3),
              "right_hand_pose": (num_frames, 15, 3)}
    return {name: np.zeros(shape) for name, shape in shapes.items()}


def killed_while_writing(folder: Path, name: str) -> None:
    """Run a process that SIGKILLs itself inside `atomic_write(folder / name)`, after writing some bytes."""
    script = textwrap.dedent(f"""
        import os, signal
        from smplx_jax.io import atomic_write
        with atomic_write({str(folder / name)!r}) as temp:
            temp.write_bytes(b"half a file")
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    result = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True)
    assert result.returncode == -signal.SIGKILL, result.stderr.decode()


def test_a_killed_write_leaves_a_temporary_that_the_next_write_removes(tmp_path):
    killed_while_writing(tmp_path, "fit.npz")
    left = sorted(path.name for path in tmp_path.iterdir())
    assert len(left) == 1 and left[0].startswith(".smplx-jax-tmp.") and left[0].endswith(".fit.npz"), left
    with atomic_write(tmp_path / "other.json") as temp:  # any later write into the folder
        temp.write_text("{}")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["other.json"]


def test_a_running_writers_temporary_is_kept(tmp_path):
    """Another live process's temporary (here: our parent's pid) is not stale, an old one is."""
    live = tmp_path / f".smplx-jax-tmp.{os.getppid()}.abcd1234.fit.npz"
    live.write_bytes(b"being written")
    old = tmp_path / f".smplx-jax-tmp.{os.getppid()}.0123abcd.amass.npz"
    old.write_bytes(b"forgotten")
    os.utime(old, (0, 0))  # 1970: older than STALE_AFTER_S
    with atomic_write(tmp_path / "x.txt") as temp:
        temp.write_text("x")
    assert sorted(path.name for path in tmp_path.iterdir()) == [live.name, "x.txt"]


def test_writes_inside_an_outer_atomic_write_are_not_nested(tmp_path):
    """What `fit` does: save_fit / save_amass (each atomic) write into the outer write's temporary name."""
    names = []
    with atomic_write(tmp_path / "amass.npz") as outer:
        save_amass(outer, params=params(), gender="neutral", fps=30.0)
        names = sorted(path.name for path in tmp_path.iterdir())
    assert names == [outer.name] and names[0].count(".smplx-jax-tmp.") == 1
    assert sorted(path.name for path in tmp_path.iterdir()) == ["amass.npz"]
    with np.load(tmp_path / "amass.npz") as data:
        assert data["poses"].shape == (NUM_FRAMES, 165)


def test_a_folder_as_the_target_is_named(tmp_path):
    (tmp_path / "out").mkdir()
    with pytest.raises(IsADirectoryError, match=r"out: is a directory; expected a file name"):
        with atomic_write(tmp_path / "out") as temp:
            temp.write_text("x")
    with pytest.raises(IsADirectoryError, match="is a directory"):
        save_fit(tmp_path / "out", params=params(), joints=np.zeros((NUM_FRAMES, 127, 3)),
                 reprojection_error_px=np.zeros((NUM_FRAMES, 1)), camera_names=["c"], fps=30.0, model_name="m",
                 model_sha256="0")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["out"]
    assert list((tmp_path / "out").iterdir()) == []
