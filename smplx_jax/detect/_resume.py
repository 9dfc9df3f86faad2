"""Resume state: each view's finished frames, cached in chunks next to the output until the whole file is written.

Layout: `<out>.partial/<index>-<camera>/meta.json` (what the chunks were computed from) and
`chunk-<first frame>.npz` (keys `body`, `left_hand`, `right_hand`, `face` as (n, K, 3) float32 in pixels of the
original video, and `track`, the subject tracker's state after the chunk). A view whose meta differs from the
current run (other video file, rotation, model settings, chunk size or first frame) is started again. Chunks are
written atomically, so an interrupted run leaves only whole chunks. A chunk shorter than the chunk size that ends
before the frames now asked for (the end of an earlier, shorter range) is detected again, so that chunks always lie
on the same grid as in an uninterrupted run.

A damaged chunk (truncated, empty, not an npz, other keys or shapes, a folder in its place) is never fatal: it is
named in one warning, removed, and its frames are detected again (`check_chunks`). Chunks are read without pickle.

One run owns a resume folder at a time (`owning`): `<out>.partial/lock` holds the owner's process id and an
advisory lock (`fcntl.flock`) that the kernel drops when the owner ends however it ends, so the lock of a dead run
is taken over and a second live run is refused with `Busy`.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from smplx_jax.io import atomic_write
from smplx_jax.landmarks import PART_NAMES, PART_SIZES

FORMAT_VERSION = 2
TRACK_SIZE = 5
"""Floats of a saved subject track (`SubjectTracker.state`: box x0, y0, x1, y1 and misses)."""


class Busy(ValueError):
    """Another live detection run owns the resume folder of this output."""


def partial_dir(out: Path) -> Path:
    """The folder of resume state for output file `out`."""
    return out.with_name(out.name + ".partial")


@contextlib.contextmanager
def owning(out: Path):
    """While inside, this process owns `<out>.partial/` (created if needed); raises `Busy` if another run does."""
    try:
        import fcntl
    except ImportError:  # no advisory locks on this platform: one run per output is the user's care
        partial_dir(out).mkdir(exist_ok=True)
        yield
        return
    lock = partial_dir(out) / "lock"
    while True:
        partial_dir(out).mkdir(exist_ok=True)
        try:
            descriptor = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except FileNotFoundError:  # the owner before removed the folder (its run ended) just now: make it again
            continue
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.read(descriptor, 64).decode(errors="replace").strip() or "unknown"
            os.close(descriptor)
            raise Busy(f"--out {out}: another detect run (pid {owner}) is writing it and owns {partial_dir(out)}; "
                       f"wait for it to end or stop it, then run again") from None
        try:  # the owner before may have removed the folder (its run ended) after this one opened the file
            same = os.stat(lock).st_ino == os.fstat(descriptor).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(descriptor)
    try:
        os.ftruncate(descriptor, 0)
        os.write(descriptor, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(descriptor)  # releases the lock; the file stays (or went with the folder) for the next owner


def view_dir(out: Path, index: int, name: str) -> Path:
    return partial_dir(out) / f"{index:02d}-{name}"


def view_meta(video: Path, *, start: int, rotation: int, settings: dict, fingerprint: str = "") -> dict:
    """What a view's chunks depend on: the video file (path, size, modification time and `fingerprint`, a digest
    of its content: `_video.fingerprint`), first frame, settings."""
    stat = video.stat()
    return {
        "format": FORMAT_VERSION, "video": str(video), "video_bytes": stat.st_size, "video_mtime_ns": stat.st_mtime_ns,
        "video_fingerprint": fingerprint, "start": start, "rotation": rotation, **settings,
    }


def _chunk_path(folder: Path, first: int) -> Path:
    return folder / f"chunk-{first:08d}.npz"


def prepare_view(folder: Path, meta: dict) -> None:
    """Make `folder` hold chunks for `meta`: keep it if its meta matches, otherwise empty it."""
    meta_path = folder / "meta.json"
    if folder.is_dir() and not folder.is_symlink() and meta_path.is_file():
        try:
            if json.loads(meta_path.read_text()) == meta:
                return
        except (ValueError, OSError):  # not JSON, not UTF-8, unreadable: start the view again
            pass
    _remove(folder)
    folder.mkdir(parents=True)
    meta_path.write_text(json.dumps(meta, indent=1))


def _remove(path: Path) -> None:
    """Remove a file, link or folder at `path` if there is one."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def load_chunk(path: Path, chunk_frames: int | None = None) -> dict[str, np.ndarray]:
    """Read one chunk: {part: (n, K, 3) float32, "track": (5,) float64}.

    Raises:
        ValueError: naming `path` and what is wrong, for anything that is not a whole chunk as `save_chunk` writes
            it (a folder, an empty, truncated or foreign file, pickled data, other keys, shapes or dtypes).
    """
    if not path.is_file():
        raise ValueError(f"{path}: expected a chunk file, found a folder or another non-file")
    try:
        with open(path, "rb") as file, np.load(file, allow_pickle=False) as data:
            arrays = {key: np.asarray(data[key]) for key in (*PART_NAMES, "track")}
    except Exception as error:  # any failure to read it (BadZipFile, EOFError, KeyError, pickled data...) is damage
        raise ValueError(f"{path}: not a readable chunk ({type(error).__name__}: {error})") from None
    count = arrays[PART_NAMES[0]].shape[0] if arrays[PART_NAMES[0]].ndim == 3 else 0
    for part in PART_NAMES:
        array = arrays[part]
        if array.dtype != np.float32 or array.shape != (count, PART_SIZES[part], 3) or count < 1:
            raise ValueError(f"{path}: {part} is {array.dtype} {array.shape}; expected float32 "
                             f"(n >= 1, {PART_SIZES[part]}, 3) with the same n for every part")
    if chunk_frames is not None and count > chunk_frames:
        raise ValueError(f"{path}: {count} frames; expected at most the chunk size {chunk_frames}")
    track = arrays["track"]
    if track.dtype.kind != "f" or track.shape != (TRACK_SIZE,):
        raise ValueError(f"{path}: track is {track.dtype} {track.shape}; expected ({TRACK_SIZE},) floats")
    return arrays


def check_chunks(folder: Path, start: int, stop: int, chunk_frames: int | None = None,
                 warn: Callable[[str], None] | None = None) -> list[Path]:
    """Remove the damaged chunks among those a run from `start` would resume from, naming each in `warn`.

    Walks the chunks start, start + n, ... like `finished_chunks`; the first damaged one is removed (so its frames and
    those after it are detected again) and the walk ends there. Returns the paths removed.
    """
    removed, frame = [], start
    while frame < stop:
        path = _chunk_path(folder, frame)
        if not (path.exists() or path.is_symlink()):
            break
        try:
            count = load_chunk(path, chunk_frames)["body"].shape[0]
        except ValueError as error:
            _remove(path)
            removed.append(path)
            if warn is not None:
                warn(f"damaged resume chunk {error}; removed, its frames are detected again")
            break
        frame += count
    return removed


def finished_chunks(folder: Path, start: int, stop: int, chunk_frames: int | None = None) -> list[tuple[int, int]]:
    """(first, count) of the chunks covering start.. without gaps, cut at `stop`; later chunks are ignored, and so
    is a chunk of fewer than `chunk_frames` frames that ends before `stop` (and all after it), and a damaged one
    (which `check_chunks` removes)."""
    chunks, frame = [], start
    while frame < stop:
        path = _chunk_path(folder, frame)
        if not path.is_file():
            break
        try:
            count = int(load_chunk(path, chunk_frames)["body"].shape[0])
        except ValueError:
            break
        if chunk_frames is not None and count < chunk_frames and frame + count < stop:
            break
        count = min(count, stop - frame)
        chunks.append((frame, count))
        frame += count
    return chunks


def resume_point(folder: Path, start: int, stop: int, chunk_frames: int | None = None
                 ) -> tuple[int, np.ndarray | None]:
    """The first frame still to detect and the tracker state to continue from (None: start a new track)."""
    chunks = finished_chunks(folder, start, stop, chunk_frames)
    if not chunks:
        return start, None
    first, count = chunks[-1]
    return first + count, load_chunk(_chunk_path(folder, first))["track"]


def save_chunk(folder: Path, first: int, arrays: dict[str, np.ndarray], track: np.ndarray) -> None:
    """Write one chunk atomically (`smplx_jax.io.atomic_write`: a temporary file in the same folder, then renamed);
    whatever is in its place (a damaged chunk, a folder) is replaced."""
    path = _chunk_path(folder, first)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    parts = {part: np.asarray(arrays[part], dtype=np.float32) for part in PART_NAMES}
    with atomic_write(path) as temporary, open(temporary, "wb") as file:
        np.savez(file, allow_pickle=False, track=np.asarray(track, dtype=np.float64), **parts)


def load_view(folder: Path, start: int, stop: int, chunk_frames: int | None = None) -> dict[str, np.ndarray]:
    """All frames start..stop-1 of one view as {part: (F, K, 3)}; raises if a chunk is missing."""
    chunks = finished_chunks(folder, start, stop, chunk_frames)
    done = sum(count for _, count in chunks)
    if done != stop - start:
        raise RuntimeError(f"{folder}: chunks cover {done} of frames {start}..{stop - 1}")
    pieces: dict[str, list[np.ndarray]] = {part: [] for part in PART_NAMES}
    for first, count in chunks:
        data = load_chunk(_chunk_path(folder, first))
        for part in PART_NAMES:
            pieces[part].append(data[part][:count])
    return {part: np.concatenate(pieces[part]) for part in PART_NAMES}
