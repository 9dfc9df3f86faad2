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


# ---------------------------------------------------------------------------------------------------------------------
# Name limits and caught signals (issue 23)

NAME_MAX = 255
"""The name limit of the file systems the tests run on (ext4, tmpfs, overlayfs)."""


@pytest.mark.parametrize("length", [200, 223, 224, 245, NAME_MAX])
def test_a_name_that_fits_gets_a_temporary_that_fits(tmp_path, length):
    """The temporary name is shortened to the end of the final name (its suffix kept) when the prefix would push it
    over the limit: a legal 245-character name used to fail with 'File name too long'."""
    from smplx_jax.io import is_temporary_for
    from smplx_jax.io._atomic import is_temporary, name_max

    assert name_max(tmp_path) == NAME_MAX
    name = "n" * (length - len(".o.mp4")) + ".o.mp4"
    seen = []
    with atomic_write(tmp_path / name) as temp:
        seen.append(temp.name)
        temp.write_bytes(b"video")
    assert len(seen[0]) <= NAME_MAX and seen[0].endswith(".o.mp4") and is_temporary(seen[0])
    assert is_temporary_for(seen[0], name)
    assert not is_temporary_for(seen[0], "other.o.mp4")
    assert sorted(path.name for path in tmp_path.iterdir()) == [name]
    assert (tmp_path / name).read_bytes() == b"video"


def test_shortened_temporaries_of_killed_writers_are_removed(tmp_path):
    name = "k" * 240 + ".npz"
    killed_while_writing(tmp_path, name)
    left = [path.name for path in tmp_path.iterdir()]
    assert len(left) == 1 and "~" in left[0] and left[0].endswith(".npz"), left
    with atomic_write(tmp_path / "next.txt") as temp:
        temp.write_text("x")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["next.txt"]


def test_a_shortened_temporary_stands_only_for_names_ending_like_it(tmp_path):
    from smplx_jax.io import is_temporary_for, temporary_path

    short = temporary_path(tmp_path, "s1")
    assert is_temporary_for(short, "s1") and not is_temporary_for(short, "xs1"), "exact names match exactly"
    long = temporary_path(tmp_path, "a" * 300)
    assert len(long.name) == NAME_MAX and is_temporary_for(long, "a" * 300) and is_temporary_for(long, "b" + "a" * 300)
    assert not is_temporary_for(long, "a" * 10) and not is_temporary_for(tmp_path / "plain", "plain")


def test_a_name_over_the_limit_is_an_oserror_naming_the_final_path(tmp_path):
    final = tmp_path / ("z" * (NAME_MAX + 1))
    with pytest.raises(OSError, match="File name too long") as caught:
        with atomic_write(final) as temp:
            temp.write_text("x")
    assert caught.value.filename == str(final), "the error names the file asked for, not the temporary one"
    assert list(tmp_path.iterdir()) == []


def test_a_failing_writer_names_the_final_path(tmp_path):
    """An OSError raised on the temporary file (a full disk, a permission taken away) names the final path."""
    import errno

    final = tmp_path / "fit.npz"
    with pytest.raises(OSError) as caught:
        with atomic_write(final) as temp:
            raise OSError(errno.ENOSPC, "No space left on device", str(temp))
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(final)
    assert list(tmp_path.iterdir()) == []


SIGNALLED = """
import os, signal, sys, time
from pathlib import Path
from smplx_jax.cli._main import _signals_end_cleanly
from smplx_jax.io import atomic_write
try:
    with _signals_end_cleanly():
        with atomic_write(Path({folder!r}) / "o.mp4") as temp:
            temp.write_bytes(b"half a video")
            os.kill(os.getpid(), signal.{signal})
            time.sleep(30)
except KeyboardInterrupt as error:
    sys.exit(getattr(error, "exit_code", 130))
"""


@pytest.mark.parametrize("name, code", [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_caught_signal_removes_this_process_temporaries(tmp_path, name, code):
    result = subprocess.run([sys.executable, "-c", SIGNALLED.format(folder=str(tmp_path), signal=name)], cwd=ROOT,
                            capture_output=True, timeout=60)
    assert result.returncode == code, result.stderr.decode()
    assert list(tmp_path.iterdir()) == [], "the temporary file of the interrupted write is gone"


def test_own_temporaries_outside_a_with_block_are_removed_on_request(tmp_path):
    """What the CLI's signal guard does last: a temporary whose `finally` did not run (a generator left open) is
    deleted by `remove_own_temporaries`; other processes' are not touched."""
    from smplx_jax.io import remove_own_temporaries

    other = tmp_path / f".smplx-jax-tmp.{os.getppid()}.abcd1234.fit.npz"
    other.write_bytes(b"someone else's")
    writing = atomic_write(tmp_path / "a.npz")
    temp = writing.__enter__()
    temp.write_bytes(b"open")
    assert remove_own_temporaries() == [temp]
    assert sorted(path.name for path in tmp_path.iterdir()) == [other.name]
    assert remove_own_temporaries() == []
