"""Detection over synchronized videos: one worker process per view, resumable, written once complete.

Each view runs in its own process (spawned, so no JAX state is forked), with two Holistic graphs: a tracking one for
consecutive frames and a single-image one for choosing and re-finding the main subject (`_subject`). Results go to
resume chunks (`_resume`) as they are made; the keypoint file is assembled and written atomically at the end, and the
resume folder is then removed.

Every chunk starts with new Holistic graphs and the subject track read back from its saved state, in a first run and
in a resumed one alike, so a resumed detection equals an uninterrupted one bit for bit (MediaPipe's tracking state
cannot be saved). Workers end with their parent however it ends (on Linux the kernel sends them SIGKILL,
`PR_SET_PDEATHSIG`, `smplx_jax._children`; elsewhere, and as a fallback, a watchdog thread polls the parent's id); SIGTERM to the parent
stops the workers and raises `Terminated`, keeping the finished chunks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import multiprocessing
import os
import queue as queue_module
import shutil
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from smplx_jax._children import die_with_parent
from smplx_jax.landmarks import PART_NAMES, PART_SIZES

from . import _resume, _video
from ._subject import Landmarks, SubjectTracker

if TYPE_CHECKING:
    from multiprocessing.context import SpawnProcess

    from smplx_jax.landmarks import Keypoints

CHUNK_FRAMES = 25
"""Frames per resume chunk: an interrupted run loses at most this many frames per view. Each chunk starts MediaPipe's
tracking afresh (module docstring)."""


class Terminated(KeyboardInterrupt):
    """Detection stopped by SIGTERM; the workers are stopped and the finished chunks kept for the next run."""

    exit_code = 128 + signal.SIGTERM
    """The shell's code for a process ended by SIGTERM (143)."""


@dataclasses.dataclass(frozen=True)
class DetectSettings:
    """MediaPipe Holistic settings (a change restarts cached views)."""

    model_complexity: int = 1
    """0 lite, 1 full, 2 heavy pose model; the wheel ships only 1 (0 and 2 are downloads)."""
    min_detection_confidence: float = 0.5
    """Holistic's person-detector threshold, in [0, 1]."""
    min_tracking_confidence: float = 0.5
    """Holistic's landmark-tracking threshold, in [0, 1]; below it the person detector runs again."""


@dataclasses.dataclass(frozen=True)
class DetectSummary:
    """What a detection run did."""

    keypoints: Keypoints
    """The `smplx_jax.landmarks.Keypoints` written."""
    frames_detected: int
    """Images detected in this run (not taken from resume files)."""
    seconds: float
    """Wall time of the detection part."""

    @property
    def images_per_second(self) -> float:
        return self.frames_detected / self.seconds if self.seconds > 0 else 0.0


@dataclasses.dataclass(frozen=True)
class _ViewJob:
    video: _video.VideoInfo
    folder: Path
    start: int
    stop: int
    rotation: int
    settings: DetectSettings
    chunk_frames: int


_progress_queue = None  # set in worker processes: where to report frames done


def to_original_pixels(part: np.ndarray, detector_size: tuple[int, int], size: tuple[int, int],
                       rotation: int) -> np.ndarray:
    """(K, 3) continuous pixels of the rotated detector image -> pixels of the original video; zeros where missing."""
    out = np.zeros_like(part)
    uv = part[:, :2] / np.asarray(detector_size, dtype=np.float64)
    out[:, :2] = _video.normalized_to_pixels(uv, size, rotation)
    out[:, 2] = part[:, 2]
    out[part[:, 2] <= 0] = 0.0
    return out


def _empty_chunk(count: int) -> dict[str, np.ndarray]:
    return {part: np.zeros((count, PART_SIZES[part], 3)) for part in PART_NAMES}


def _detect_view(job: _ViewJob) -> int:
    """Worker: detect frames of one view from its resume point to `stop`; returns the number of frames detected.

    Chunks lie on the grid `start + k * chunk_frames`; each starts with new Holistic graphs and the track read back
    from its saved state, so that where a run was interrupted does not change any result.
    """
    from ._holistic import HolisticDetector

    first, state = _resume.resume_point(job.folder, job.start, job.stop, job.chunk_frames)
    if first >= job.stop:
        return 0
    track = SubjectTracker().state() if state is None else state
    detector = functools.partial(HolisticDetector, model_complexity=job.settings.model_complexity,
                                 min_detection_confidence=job.settings.min_detection_confidence,
                                 min_tracking_confidence=job.settings.min_tracking_confidence)
    frames = _video.read_frames(job.video, first, job.stop)
    for chunk_first in range(first, job.stop, job.chunk_frames):
        count = min(job.chunk_frames, job.stop - chunk_first)
        tracker = SubjectTracker.from_state(track)
        chunk = _empty_chunk(count)
        tracking, single = detector(tracking=True), detector(tracking=False)
        try:
            for row, frame in zip(range(count), frames):
                image = _video.rotate_image(frame, job.rotation)
                person: Landmarks | None = tracker.step(image, tracking, single)
                if person is not None:
                    detector_size = (image.shape[1], image.shape[0])
                    for part in PART_NAMES:
                        chunk[part][row] = to_original_pixels(getattr(person, part), detector_size, job.video.size,
                                                              job.rotation)
                if _progress_queue is not None:
                    _progress_queue.put(1)
        finally:
            tracking.close()
            single.close()
        track = tracker.state()
        _resume.save_chunk(job.folder, chunk_first, chunk, track)
    return job.stop - first


def _check_views(videos: Sequence[_video.VideoInfo]) -> None:
    names = [video.name for video in videos]
    if len(set(names)) != len(names):
        raise ValueError(f"videos {names}: camera names (file names without suffix) must be distinct")
    rates = {video.name: video.fps for video in videos}
    if max(rates.values()) - min(rates.values()) > 1e-3 * max(rates.values()):
        raise ValueError(f"videos have different frame rates {rates}; expected synchronized videos of one rate")


def detect_videos(
    videos: Sequence[str | Path],
    out: str | Path,
    *,
    frames: tuple[int | None, int | None] = (None, None),
    rotations: Sequence[int] | None = None,
    settings: DetectSettings = DetectSettings(),
    workers: int | None = None,
    show_progress: bool = True,
    chunk_frames: int = CHUNK_FRAMES,
    warn: Callable[[str], None] | None = None,
) -> DetectSummary:
    """Run MediaPipe Holistic on frames `frames` of every video and write the keypoint file `out` (.npz).

    Args:
        videos: synchronized video files, one per camera (camera name = file name without suffix).
        out: keypoint file to write; `<out>.partial/` holds resume state until it is written.
        frames: (start, stop) frame range, either None; all views must have equal length if both are None.
        rotations: per-view clockwise rotation in degrees (0, 90, 180, 270) applied before detection; landmarks
            are returned in pixels of the original video.
        settings: MediaPipe settings.
        workers: processes (views in parallel); default min(views, CPU cores).
        show_progress: draw a progress line on stderr.
        chunk_frames: frames per resume chunk.
        warn: called with one line for each thing repaired on the way (a damaged resume chunk, removed and
            detected again); default: printed on stderr.

    Returns:
        A `DetectSummary`; the keypoints are (C, F, K, 3) x, y pixels and confidence, missing = 0.

    Raises:
        ValueError: bad input, checked before any detection: a video that cannot be read to the last requested
            frame among them; `_resume.Busy` when another live run writes `out`.
    """
    from ._holistic import check_holistic

    out = Path(out)
    if not videos:
        raise ValueError("no videos given; expected one video file per camera")
    if out.suffix != ".npz":
        raise ValueError(f"--out {str(out)!r}: expected a .npz keypoint file")
    infos = [_video.probe_video(path) for path in videos]
    _check_views(infos)
    start, stop = _video.resolve_frame_range(infos, frames)
    rotations = (0,) * len(infos) if rotations is None else tuple(rotations)
    if len(rotations) != len(infos) or any(rotation not in _video.ROTATIONS for rotation in rotations):
        raise ValueError(f"rotations {rotations}: expected one of {_video.ROTATIONS} per video ({len(infos)})")
    if not 0.0 <= settings.min_detection_confidence <= 1.0 or not 0.0 <= settings.min_tracking_confidence <= 1.0:
        raise ValueError(f"confidence thresholds {settings}: expected values in [0, 1]")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: expected at least 1")
    check_holistic(settings.model_complexity)
    if not out.parent.is_dir():
        raise FileNotFoundError(f"--out {str(out)!r}: folder {str(out.parent)!r} does not exist")

    for info in infos:
        _video.check_readable(info, start, stop)
    with _resume.owning(out):
        return _detect_owned(out, infos, start, stop, rotations, settings, workers, show_progress, chunk_frames,
                             _print_warning if warn is None else warn)


def _print_warning(line: str) -> None:
    print(f"warning: {line}", file=sys.stderr)


def _detect_owned(out: Path, infos: list[_video.VideoInfo], start: int, stop: int, rotations: tuple[int, ...],
                  settings: DetectSettings, workers: int | None, show_progress: bool, chunk_frames: int,
                  warn: Callable[[str], None]) -> DetectSummary:
    """`detect_videos` once the inputs are checked and this process owns `<out>.partial/`."""
    from smplx_jax._progress import Progress
    from smplx_jax.io import save_keypoints
    from smplx_jax.landmarks import Keypoints

    jobs = []
    for index, (info, rotation) in enumerate(zip(infos, rotations)):
        folder = _resume.view_dir(out, index, info.name)
        meta = _resume.view_meta(info.path, start=start, rotation=rotation, fingerprint=_video.fingerprint(info),
                                 settings={**dataclasses.asdict(settings), "chunk_frames": chunk_frames})
        _resume.prepare_view(folder, meta)
        _resume.check_chunks(folder, start, stop, chunk_frames, warn)
        jobs.append(_ViewJob(info, folder, start, stop, rotation, settings, chunk_frames))
    already = sum(_resume.resume_point(job.folder, start, stop, chunk_frames)[0] - start for job in jobs)
    todo = [job for job in jobs if _resume.resume_point(job.folder, start, stop, chunk_frames)[0] < stop]

    total = len(infos) * (stop - start)
    progress = Progress(total, "detect", unit="images", done=already) if show_progress else None
    began, detected = time.perf_counter(), 0
    try:
        if todo:
            with _sigterm_raises(_resume.partial_dir(out)):
                detected = _run_jobs(todo, workers, progress, _resume.partial_dir(out) / "mediapipe.log")
    except KeyboardInterrupt:
        if progress is not None:
            progress.close(status="stopped")
        raise
    seconds = time.perf_counter() - began
    if progress is not None:
        progress.close()

    views = [_resume.load_view(job.folder, start, stop, chunk_frames) for job in jobs]
    keypoints = Keypoints(
        camera_names=tuple(info.name for info in infos),
        fps=float(infos[0].fps),
        image_size=np.array([info.size for info in infos], dtype=np.int64),
        **{part: np.stack([view[part] for view in views]).astype(np.float32) for part in PART_NAMES},
    )
    save_keypoints(keypoints, out)
    shutil.rmtree(_resume.partial_dir(out), ignore_errors=True)
    return DetectSummary(keypoints=keypoints, frames_detected=detected, seconds=seconds)


@contextlib.contextmanager
def _sigterm_raises(partial: Path):
    """While inside: SIGTERM raises `Terminated` in the main thread (so that the workers are stopped and the
    command ends with a message), instead of ending the process at once and leaving its workers running."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum, frame):
        raise Terminated(f"stopped by SIGTERM; the finished chunks are kept in {partial}, and the same command "
                         f"resumes from them")

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _worker_main(index: int, job: _ViewJob, messages, log_path: str, parent: int) -> None:
    """Worker process: run one view, reporting ("frames", i, n), then ("done", i, n) or ("error", i, details)."""
    global _progress_queue
    die_with_parent(parent)
    _progress_queue = _ViewMessages(messages, index)
    os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ logging goes to the resume folder's log
    log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.dup2(log, 2)
    os.close(log)
    try:
        messages.put(("done", index, _detect_view(job)))
    except BaseException as error:  # reported to the parent, which re-raises it
        messages.put(("error", index, (type(error).__name__, str(error), traceback.format_exc())))
        raise SystemExit(1) from None


class _ViewMessages:
    def __init__(self, messages, index: int):
        self._messages, self._index = messages, index

    def put(self, count: int) -> None:
        self._messages.put(("frames", self._index, count))


_USER_ERRORS = {"ValueError": ValueError, "FileNotFoundError": FileNotFoundError}


def _run_jobs(jobs: list[_ViewJob], workers: int | None, progress, log_path: Path) -> int:
    """Run view jobs in spawned processes, at most `workers` at once, feeding the progress line.

    Returns the frames detected. A worker's user error is raised again here with its type; on any error or Ctrl-C the
    other workers are stopped at once (their finished chunks stay for the next run).
    """
    workers = min(len(jobs), os.cpu_count() or 1) if workers is None else workers
    context = multiprocessing.get_context("spawn")  # no fork: the parent may hold JAX threads
    messages = context.Queue()
    waiting = list(enumerate(jobs))
    running: dict[int, SpawnProcess] = {}  # job index -> its worker
    detected = 0
    try:
        while waiting or running:
            while waiting and len(running) < workers:
                index, job = waiting.pop(0)
                process = context.Process(target=_worker_main,
                                          args=(index, job, messages, str(log_path), os.getpid()), daemon=True)
                process.start()
                running[index] = process
            try:
                kind, index, value = messages.get(timeout=1.0)
            except queue_module.Empty:
                dead = [index for index, process in running.items() if not process.is_alive()]
                if dead:
                    name = jobs[dead[0]].video.name
                    raise RuntimeError(f"detection of view {name!r} stopped (exit code "
                                       f"{running[dead[0]].exitcode}) without a report; see {log_path}")
                continue
            if kind == "frames":
                if progress is not None:
                    progress.update(value)
            elif kind == "done":
                detected += value
                running.pop(index).join()
            else:
                name, message, details = value
                raise _USER_ERRORS.get(name, RuntimeError)(
                    message if name in _USER_ERRORS else f"detection of view {jobs[index].video.name!r} failed: "
                    f"{name}: {message}\n{details}")
        return detected
    finally:
        for process in running.values():
            process.terminate()
        for process in running.values():
            process.join()
