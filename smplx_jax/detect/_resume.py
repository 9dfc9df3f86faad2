"""Resume state: each view's finished frames, cached in chunks next to the output until the whole file is written.

Layout: `<out>.partial/<index>-<camera>/meta.json` (what the chunks were computed from) and
`chunk-<first frame>.npz` (keys `body`, `left_hand`, `right_hand`, `face` as (n, K, 3) float32 in pixels of the
original video, and `track`, the subject tracker's state after the chunk). A view whose meta differs from the
current run (other video file, rotation, model settings, chunk size or first frame) is started again. Chunks are
written atomically, so an interrupted run leaves only whole chunks. A chunk shorter than the chunk size that ends
before the frames now asked for (the end of an earlier, shorter range) is detected again, so that chunks always lie
on the same grid as in an uninterrupted run.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from smplx_jax.io import atomic_write
from smplx_jax.landmarks import PART_NAMES

FORMAT_VERSION = 1


def partial_dir(out: Path) -> Path:
    """The folder of resume state for output file `out`."""
    return out.with_name(out.name + ".partial")


def view_dir(out: Path, index: int, name: str) -> Path:
    return partial_dir(out) / f"{index:02d}-{name}"


def view_meta(video: Path, *, start: int, rotation: int, settings: dict) -> dict:
    """What a view's chunks depend on: the video file (path, size, modification time), first frame, settings."""
    stat = video.stat()
    return {
        "format": FORMAT_VERSION, "video": str(video), "video_bytes": stat.st_size, "video_mtime_ns": stat.st_mtime_ns,
        "start": start, "rotation": rotation, **settings,
    }


def _chunk_path(folder: Path, first: int) -> Path:
    return folder / f"chunk-{first:08d}.npz"


def prepare_view(folder: Path, meta: dict) -> None:
    """Make `folder` hold chunks for `meta`: keep it if its meta matches, otherwise empty it."""
    meta_path = folder / "meta.json"
    if meta_path.is_file():
        try:
            if json.loads(meta_path.read_text()) == meta:
                return
        except json.JSONDecodeError:
            pass
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    meta_path.write_text(json.dumps(meta, indent=1))


def finished_chunks(folder: Path, start: int, stop: int, chunk_frames: int | None = None) -> list[tuple[int, int]]:
    """(first, count) of the chunks covering start.. without gaps, cut at `stop`; later chunks are ignored, and so
    is a chunk of fewer than `chunk_frames` frames that ends before `stop` (and all after it)."""
    chunks, frame = [], start
    while frame < stop:
        path = _chunk_path(folder, frame)
        if not path.is_file():
            break
        with np.load(path) as data:
            count = int(data["body"].shape[0])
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
    with np.load(_chunk_path(folder, first)) as data:
        return first + count, np.asarray(data["track"])


def save_chunk(folder: Path, first: int, arrays: dict[str, np.ndarray], track: np.ndarray) -> None:
    """Write one chunk atomically (`smplx_jax.io.atomic_write`: a temporary file in the same folder, then renamed)."""
    with atomic_write(_chunk_path(folder, first)) as temporary, open(temporary, "wb") as file:
        np.savez(file, allow_pickle=True, track=track, **{part: arrays[part].astype(np.float32) for part in PART_NAMES})


def load_view(folder: Path, start: int, stop: int, chunk_frames: int | None = None) -> dict[str, np.ndarray]:
    """All frames start..stop-1 of one view as {part: (F, K, 3)}; raises if a chunk is missing."""
    chunks = finished_chunks(folder, start, stop, chunk_frames)
    done = sum(count for _, count in chunks)
    if done != stop - start:
        raise RuntimeError(f"{folder}: chunks cover {done} of frames {start}..{stop - 1}")
    pieces: dict[str, list[np.ndarray]] = {part: [] for part in PART_NAMES}
    for first, count in chunks:
        with np.load(_chunk_path(folder, first)) as data:
            for part in PART_NAMES:
                pieces[part].append(data[part][:count])
    return {part: np.concatenate(pieces[part]) for part in PART_NAMES}
