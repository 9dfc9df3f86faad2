"""Detection: frame ranges, rotations, main-subject tracking (with a stand-in detector), and MediaPipe Holistic on
a few frames of the shared real sequence (skipped only when MediaPipe is not installed), with resume."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from smplx_jax.cli import main
from smplx_jax.detect import _holistic, _resume, _subject, _video
from smplx_jax.detect._detect import to_original_pixels

ROOT = Path(__file__).resolve().parents[1]
SEQUENCE = ROOT.parent / "shared" / "data" / "pose2sim_demo" / "videos"
VIDEOS = [SEQUENCE / f"cam0{index}.mp4" for index in (1, 2, 3, 4)]
HAVE_MEDIAPIPE = importlib.util.find_spec("mediapipe") is not None
needs_mediapipe = pytest.mark.skipif(
    not HAVE_MEDIAPIPE, reason=f"MediaPipe is not installed (the [detect] extra: {_holistic.INSTALL_HINT})"
)
needs_sequence = pytest.mark.skipif(not all(path.is_file() for path in VIDEOS), reason=f"no videos in {SEQUENCE}")
DETECT_FRAMES = 3
PIXEL_TOLERANCE = 1e-6
WRIST_TO_ELBOW_MAX = 0.8
"""Forearm length at most this fraction of the shoulder-to-hip length (people: about 0.45-0.55)."""
HAND_TO_WRIST_MAX = 0.35
"""A detected hand's wrist within this fraction of the torso length of the body's wrist of the same side."""


def write_video(path: Path, num_frames: int, size=(64, 48)) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    for index in range(num_frames):
        writer.write(np.full((size[1], size[0], 3), 10 * index % 250, dtype=np.uint8))
    writer.release()
    return path


# --- frame ranges and rotations (no MediaPipe needed) ---------------------------------------------------------------

@pytest.mark.parametrize("text, message", [
    ("5:2", "STOP must be greater"), ("a:b", "whole numbers"), ("3", "START:STOP"), ("-1:4", "non-negative"),
])
def test_bad_frames_is_an_error(tmp_path, capsys, text, message):
    video = write_video(tmp_path / "a.avi", 5)
    assert main(["detect", str(video), "--out", str(tmp_path / "k.npz"), f"--frames={text}"]) == 2
    assert message in capsys.readouterr().err


def test_unequal_lengths_is_an_error_unless_frames_given(tmp_path, capsys):
    videos = [str(write_video(tmp_path / "a.avi", 5)), str(write_video(tmp_path / "b.avi", 7))]
    assert main(["detect", *videos, "--out", str(tmp_path / "k.npz")]) == 2
    error = capsys.readouterr().err
    assert "different frame counts (a: 5, b: 7)" in error and "--frames" in error
    assert main(["detect", *videos, "--out", str(tmp_path / "k.npz"), "--frames", "0:6"]) == 2
    assert "'a' has only 5 frames" in capsys.readouterr().err
    infos = [_video.probe_video(path) for path in videos]
    assert _video.resolve_frame_range(infos, (1, None)) == (1, 5)


def test_missing_video_and_bad_rotation_are_errors(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "k.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(ValueError, match="2 values for 3 videos"):
        _video.parse_rotations("90,0", 3)
    with pytest.raises(ValueError, match="not a multiple of 90"):
        _video.parse_rotations("45", 1)
    assert _video.parse_rotations("90", 2) == (90, 90)
    assert _video.parse_rotations("-90,0", 2) == (270, 0)


def test_read_frames_follows_the_index(tmp_path):
    video = _video.probe_video(write_video(tmp_path / "a.avi", 6))
    means = [frame.mean() for frame in _video.read_frames(video, 2, 5)]
    np.testing.assert_allclose(means, [20, 30, 40], atol=3)  # frame i is filled with 10 i


@pytest.mark.parametrize("degrees", [0, 90, 180, 270])
def test_rotation_is_undone(degrees):
    """A marked pixel, found in the image OpenCV rotated, maps back to where it was in the original."""
    width, height = 40, 30
    original = np.zeros((height, width, 3), dtype=np.uint8)
    x, y = 7, 22
    original[y, x] = 255
    rotated = _video.rotate_image(original, degrees)
    ry, rx = np.argwhere(rotated[..., 0] == 255)[0]
    uv = (np.array([rx, ry], dtype=np.float64) + 0.5) / (rotated.shape[1], rotated.shape[0])  # pixel centre
    np.testing.assert_allclose(_video.normalized_to_pixels(uv, (width, height), degrees), [x, y],
                               atol=PIXEL_TOLERANCE)
    part = np.array([[(rx + 0.5), (ry + 0.5), 0.9], [5.0, 5.0, 0.0]])
    back = to_original_pixels(part, (rotated.shape[1], rotated.shape[0]), (width, height), degrees)
    np.testing.assert_allclose(back[0], [x, y, 0.9], atol=PIXEL_TOLERANCE)
    np.testing.assert_array_equal(back[1], 0.0)  # missing stays (0, 0, 0)


def test_resume_state_keeps_matching_chunks_only(tmp_path):
    folder = _resume.view_dir(tmp_path / "k.npz", 0, "cam")
    meta = {"video": "a.mp4", "rotation": 0}
    _resume.prepare_view(folder, meta)
    arrays = {part: np.full((2, size, 3), first, dtype=np.float32)
              for part, size, first in (("body", 33, 1), ("left_hand", 21, 2), ("right_hand", 21, 3), ("face", 478, 4))}
    for first in (0, 2, 6):  # frames 4-5 missing: the chunk at 6 is not used
        _resume.save_chunk(folder, first, arrays, np.array([1.0, 2, 3, 4, 0]))
    assert _resume.finished_chunks(folder, 0, 8) == [(0, 2), (2, 2)]
    assert _resume.resume_point(folder, 0, 8)[0] == 4
    assert _resume.finished_chunks(folder, 0, 3) == [(0, 2), (2, 1)]
    assert _resume.load_view(folder, 0, 3)["body"].shape == (3, 33, 3)
    with pytest.raises(RuntimeError, match="cover 4 of frames 0..7"):
        _resume.load_view(folder, 0, 8)
    _resume.prepare_view(folder, meta)  # same settings: chunks kept
    assert _resume.resume_point(folder, 0, 8)[0] == 4
    _resume.prepare_view(folder, {**meta, "rotation": 90})  # other settings: started again
    assert _resume.resume_point(folder, 0, 8) == (0, None)


def test_a_short_chunk_before_the_end_is_detected_again(tmp_path):
    """Chunks stay on the grid start + k n: the short last chunk of an earlier, shorter range is not resumed from
    (an uninterrupted run would have started a new chunk, and MediaPipe's tracking, elsewhere)."""
    folder = _resume.view_dir(tmp_path / "k.npz", 0, "cam")
    _resume.prepare_view(folder, {"video": "a.mp4"})
    for first, count in ((0, 3), (3, 3), (6, 2)):  # chunk size 3; the run before asked for frames 0..7
        arrays = {part: np.zeros((count, size, 3), np.float32) for part, size in _subject_sizes().items()}
        _resume.save_chunk(folder, first, arrays, np.array([1.0, 2, 3, 4, first]))
    assert _resume.finished_chunks(folder, 0, 8, 3) == [(0, 3), (3, 3), (6, 2)]  # ends at stop: complete
    assert _resume.finished_chunks(folder, 0, 7, 3) == [(0, 3), (3, 3), (6, 1)]  # cut at stop: still on the grid
    assert _resume.resume_point(folder, 0, 12, 3)[0] == 6  # frames 6..8 are one chunk in an uninterrupted run
    assert _resume.resume_point(folder, 0, 12, 3)[1][4] == 3  # with the track saved after frames 3..5
    assert _resume.resume_point(folder, 0, 12)[0] == 8  # without a chunk size: any whole chunk counts


def _subject_sizes():
    return {"body": 33, "left_hand": 21, "right_hand": 21, "face": 478}


def test_missing_mediapipe_says_how_to_install(monkeypatch):
    monkeypatch.setattr(_holistic.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ValueError, match=r"not installed; install it with: pip install"):
        _holistic.check_holistic(1)


def test_importing_detection_does_not_import_mediapipe():
    code = "import sys, smplx_jax.detect, smplx_jax.cli._detect; print('mediapipe' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert result.stdout.strip() == "False"


@needs_mediapipe
@pytest.mark.parametrize("complexity", [0, 2])
def test_model_complexity_that_needs_a_download_fails_clearly(complexity):
    model = _holistic._mediapipe_root() / "modules" / "pose_landmark" / _holistic._POSE_MODELS[complexity]
    if model.is_file():
        pytest.skip(f"{model} is present on this machine")
    expected = f"--model-complexity {complexity} needs .*{model.name}.*use --model-complexity 1 \\(installed\\)"
    with pytest.raises(ValueError, match=expected):
        _holistic.check_holistic(complexity)


# --- main subject, with a stand-in single-person detector ----------------------------------------------------------

def draw_people(boxes, size=(400, 300)) -> np.ndarray:
    """An image with each person as a filled box of grey level 50 (i + 1)."""
    image = np.zeros((size[1], size[0], 3), dtype=np.uint8)
    for index, (x0, y0, x1, y1) in enumerate(boxes):
        image[y0:y1, x0:x1] = 50 * (index + 1)
    return image


def stand_in_detector(prefer):
    """A single-person detector that sees the boxes still visible and returns the one `prefer` picks (by box)."""
    def detect(image):
        people = []
        for level in np.unique(image[..., 0]):
            if level == 0:
                continue
            ys, xs = np.nonzero(image[..., 0] == level)
            if len(xs) < 50:  # a sliver left by a mask is not a person
                continue
            people.append(np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64))
        if not people:
            return None
        x0, y0, x1, y1 = prefer(people)
        grid = np.stack(np.meshgrid(np.linspace(x0, x1, 11), np.linspace(y0, y1, 3)), -1).reshape(-1, 2)[:33]
        body = np.concatenate([grid, np.ones((33, 1))], axis=1)
        zeros = np.zeros
        return _subject.Landmarks(body=body, left_hand=zeros((21, 3)), right_hand=zeros((21, 3)),
                                  face=zeros((478, 3)))
    return detect


def smallest(people):
    return min(people, key=lambda box: (box[2] - box[0]) * (box[3] - box[1]))


def test_main_subject_is_the_largest_most_central_person():
    """The detector prefers the small person at the side; the tracker still starts on the big central one."""
    image = draw_people([(170, 60, 230, 280), (10, 100, 40, 180)])
    detector = stand_in_detector(smallest)
    tracker = _subject.SubjectTracker()
    person = tracker.step(image, detector, detector)
    np.testing.assert_allclose(_subject.body_box(person.body), [170, 60, 230, 280])
    score_big = _subject.subject_score(np.array([170.0, 60, 230, 280]), (400, 300))
    score_side = _subject.subject_score(np.array([10.0, 100, 40, 180]), (400, 300))
    assert score_big > score_side


def test_track_keeps_the_subject_when_the_detector_prefers_someone_else():
    detector = stand_in_detector(smallest)
    tracker = _subject.SubjectTracker()
    for step in range(20):  # the subject walks right; the bystander stays at the side, then comes close
        bystander = (10, 100, 40, 180) if step < 10 else (250 + 2 * step, 100, 280 + 2 * step, 180)
        subject = (150 + 3 * step, 60, 210 + 3 * step, 280)
        person = tracker.step(draw_people([subject, bystander]), detector, detector)
        assert person is not None, f"subject lost at step {step}"
        np.testing.assert_allclose(_subject.body_box(person.body), subject, err_msg=f"step {step}")


def test_track_is_dropped_after_missing_frames_and_restarted():
    detector = stand_in_detector(smallest)
    tracker = _subject.SubjectTracker()
    tracker.step(draw_people([(170, 60, 230, 280)]), detector, detector)
    for _ in range(_subject.LOST_AFTER_FRAMES):
        assert tracker.step(draw_people([(10, 100, 40, 180)]), detector, detector) is None
    assert tracker.box is None
    person = tracker.step(draw_people([(10, 100, 40, 180)]), detector, detector)
    np.testing.assert_allclose(_subject.body_box(person.body), [10, 100, 40, 180])
    restored = _subject.SubjectTracker.from_state(tracker.state())
    np.testing.assert_array_equal(restored.box, tracker.box)


# --- MediaPipe Holistic on the shared real sequence ----------------------------------------------------------------

@pytest.fixture(scope="module")
def detected(tmp_path_factory):
    folder = tmp_path_factory.mktemp("detect")
    out, preview = folder / "keypoints.npz", folder / "preview.png"
    code = main(["detect", *map(str, VIDEOS), "--out", str(out), "--frames", f"0:{DETECT_FRAMES}", "--workers", "2",
                 "--model-complexity", "1", "--preview", str(preview), "--quiet"])
    assert code == 0
    from smplx_jax.io import load_keypoints
    return load_keypoints(out), out, preview


@needs_mediapipe
@needs_sequence
def test_holistic_finds_the_subject_in_every_view(detected):
    keypoints, out, preview = detected
    assert keypoints.camera_names == ("cam01", "cam02", "cam03", "cam04")
    assert keypoints.num_frames == DETECT_FRAMES and keypoints.fps == pytest.approx(60.0)
    np.testing.assert_array_equal(keypoints.image_size, [[1080, 1920], [1080, 1920], [1088, 1920], [1088, 1920]])
    body = keypoints.body
    assert (body[..., 2] > 0.5).sum(-1).min() >= 20, "body not found in some view/frame"
    for camera, (width, height) in enumerate(keypoints.image_size):
        visible = body[camera][body[camera, ..., 2] > 0.5]
        assert visible[:, 0].min() >= 0 and visible[:, 0].max() < width, keypoints.camera_names[camera]
        assert visible[:, 1].min() >= 0 and visible[:, 1].max() < height, keypoints.camera_names[camera]
    torso = np.linalg.norm(body[..., 11, :2] - body[..., 23, :2], axis=-1)  # left shoulder to left hip
    assert torso.min() > 150, "the subject is about 1000 px tall in these views"
    for wrist, elbow in ((15, 13), (16, 14)):
        forearm = np.linalg.norm(body[..., wrist, :2] - body[..., elbow, :2], axis=-1)
        assert np.all(forearm < WRIST_TO_ELBOW_MAX * torso), f"wrist {wrist} far from elbow {elbow}"
    for hand, wrist in ((keypoints.left_hand, 15), (keypoints.right_hand, 16)):
        found = hand[..., 0, 2] > 0
        assert found.any(), "no hand found at all"
        gap = np.linalg.norm(hand[..., 0, :2] - body[..., wrist, :2], axis=-1)
        assert np.all(gap[found] < HAND_TO_WRIST_MAX * torso[found]), "a hand is not at the wrist of its side"
        assert np.all(hand[~found] == 0), "a missing hand must be all zeros"
    for part in ("body", "left_hand", "right_hand", "face"):
        confidence = getattr(keypoints, part)[..., 2]
        assert confidence.min() >= 0 and confidence.max() <= 1, part
    assert not _resume.partial_dir(out).exists(), "the resume folder is removed once the file is written"
    picture = cv2.imread(str(preview))
    assert picture is not None and picture.shape[0] == 960 and picture.shape[1] > 4 * 500


@needs_mediapipe
@needs_sequence
def test_interrupted_run_resumes(tmp_path):
    """Ctrl-C after some chunks leaves no output file; the next run keeps those chunks and detects only the rest."""
    out = tmp_path / "keypoints.npz"
    videos = [str(VIDEOS[2]), str(VIDEOS[3])]
    frames = 8  # enough work left after the second chunk that a loaded machine still interrupts it mid-run
    script = textwrap.dedent(f"""
        import sys
        from smplx_jax.detect import detect_videos
        if __name__ == "__main__":
            try:
                detect_videos({videos!r}, {str(out)!r}, frames=(0, {frames}), workers=1, chunk_frames=1,
                              show_progress=False)
            except KeyboardInterrupt:
                sys.exit(130)
    """)
    (tmp_path / "interrupted.py").write_text(script)
    process = subprocess.Popen([sys.executable, str(tmp_path / "interrupted.py")], cwd=ROOT, start_new_session=True)
    first_view = _resume.view_dir(out, 0, "cam03")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(first_view.glob("chunk-*.npz"))) < 2 and process.poll() is None:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)
    assert process.wait(timeout=60) in (130, -signal.SIGINT), "the run was not interrupted"
    assert not out.exists(), "an interrupted run must not leave the output file"
    kept = sorted(_resume.partial_dir(out).glob("*/chunk-*.npz"))
    assert 2 <= len(kept) < 2 * frames, f"expected some but not all chunks, found {len(kept)}"
    cached = {path: np.load(path)["body"] for path in kept}

    from smplx_jax.detect import detect_videos
    summary = detect_videos(videos, out, frames=(0, frames), workers=2, chunk_frames=1, show_progress=False)
    assert out.exists()
    assert summary.frames_detected == 2 * frames - len(kept)
    for path, body in cached.items():  # kept chunks are reused as they were
        camera = 0 if path.parent.name.startswith("00") else 1
        first = int(path.stem.split("-")[1])
        np.testing.assert_array_equal(summary.keypoints.body[camera, first], body[0])
    assert (summary.keypoints.body[..., 2] > 0.5).sum(-1).min() >= 20


# --- workers end with the parent; SIGTERM; resumed equals uninterrupted -----------------------------------------------

LONG_VIDEO_FRAMES = 3000
"""Blank frames: MediaPipe finds no one (about 30 ms a frame here), so a run lasts long enough to be stopped."""
WORKERS_GONE_S = 10.0
"""Seconds within which the workers of a killed run must have ended."""


def process_state(pid: int) -> str | None:
    """The state letter of a process from /proc (None when it does not exist; 'Z' for a zombie)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def child_pids(pid: int) -> set[int]:
    children = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            children.add(int(stat.parent.name))
    return children


def running(pids) -> set[int]:
    return {pid for pid in pids if process_state(pid) not in (None, "Z")}


def start_long_detection(tmp_path):
    """`smplx-jax detect` on two long blank videos in its own session; returns (process, out, workers)."""
    videos = []
    for index in (1, 2):
        writer = cv2.VideoWriter(str(tmp_path / f"v{index}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
        for _ in range(LONG_VIDEO_FRAMES):
            writer.write(np.full((48, 64, 3), 40, dtype=np.uint8))
        writer.release()
        videos.append(str(tmp_path / f"v{index}.avi"))
    out = tmp_path / "keypoints.npz"
    process = subprocess.Popen([sys.executable, "-m", "smplx_jax.cli", "detect", *videos, "--out", str(out),
                                "--workers", "2", "--quiet"], cwd=ROOT, start_new_session=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and process.poll() is None:
        if all(any(folder.glob("chunk-*.npz")) for folder in _resume.partial_dir(out).glob("*-v*")) \
                and len(list(_resume.partial_dir(out).glob("*-v*"))) == 2:
            break
        time.sleep(0.1)
    assert process.poll() is None, process.communicate()[1]
    workers = {pid for pid in child_pids(process.pid) if "smplx_jax" in Path(f"/proc/{pid}/cmdline").read_text()
               or "multiprocessing" in Path(f"/proc/{pid}/cmdline").read_text()}
    assert len(workers) >= 2, f"expected two workers, found {workers}"
    return process, out, workers


def wait_gone(pids, seconds: float) -> set[int]:
    deadline = time.monotonic() + seconds
    while running(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    return running(pids)


@needs_mediapipe
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads processes from /proc (Linux)")
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
def test_workers_end_with_their_parent(tmp_path, signum):
    """SIGKILL or SIGTERM to the main process only (not its group): its workers end at once and write no more
    chunks; SIGTERM also ends the command with one line, exit code 143 and the finished chunks kept."""
    process, out, workers = start_long_detection(tmp_path)
    try:
        os.kill(process.pid, signum)
        _, stderr = process.communicate(timeout=60)
        code = process.returncode
        left = wait_gone(workers, WORKERS_GONE_S)
        assert not left, f"workers {left} still run {WORKERS_GONE_S} s after the parent got signal {signum}"
        chunks = sorted(_resume.partial_dir(out).glob("*/chunk-*.npz"))
        time.sleep(1.0)
        assert sorted(_resume.partial_dir(out).glob("*/chunk-*.npz")) == chunks, "chunks written after the end"
        assert chunks and not out.exists()
        if signum == signal.SIGTERM:
            assert code == 143, stderr
            lines = [line for line in stderr.splitlines() if line.strip()]
            assert len(lines) == 1 and "Traceback" not in stderr, stderr
            assert "interrupted (stopped by SIGTERM; the finished chunks are kept in" in lines[0], lines[0]
        else:
            assert code == -signal.SIGKILL
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        for pid in running(workers):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@needs_mediapipe
@needs_sequence
def test_resumed_detection_equals_an_uninterrupted_one(tmp_path):
    """Killed (SIGKILL, with its workers) after its first chunk and run again, a detection equals an uninterrupted
    one bit for bit: every chunk starts MediaPipe's tracking afresh, in both runs."""
    from smplx_jax.detect import detect_videos
    from smplx_jax.landmarks import PART_NAMES

    videos, frames, chunk = [str(VIDEOS[2])], 6, 2
    clean = detect_videos(videos, tmp_path / "clean.npz", frames=(0, frames), workers=1, chunk_frames=chunk,
                          show_progress=False)
    out = tmp_path / "resumed.npz"
    script = textwrap.dedent(f"""
        from smplx_jax.detect import detect_videos
        if __name__ == "__main__":
            detect_videos({videos!r}, {str(out)!r}, frames=(0, {frames}), workers=1, chunk_frames={chunk},
                          show_progress=False)
    """)
    (tmp_path / "killed.py").write_text(script)
    process = subprocess.Popen([sys.executable, str(tmp_path / "killed.py")], cwd=ROOT, start_new_session=True)
    view = _resume.view_dir(out, 0, "cam03")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(view.glob("chunk-*.npz")) and process.poll() is None:
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=60)
    kept = len(list(view.glob("chunk-*.npz")))
    assert 1 <= kept < frames // chunk and not out.exists(), f"{kept} chunks kept"
    resumed = detect_videos(videos, out, frames=(0, frames), workers=1, chunk_frames=chunk, show_progress=False)
    assert resumed.frames_detected == frames - kept * chunk
    assert (clean.keypoints.body[..., 2] > 0.5).sum(-1).min() >= 20  # the subject was found: a real comparison
    for part in PART_NAMES:
        np.testing.assert_array_equal(getattr(resumed.keypoints, part), getattr(clean.keypoints, part),
                                      err_msg=f"{part}: resumed detection differs from the uninterrupted one")


# --- damaged resume chunks, one run per output, unreadable frames, content fingerprint (issue 23) -------------------

def _chunk_arrays(count: int, value: float = 0.0) -> dict[str, np.ndarray]:
    return {part: np.full((count, size, 3), value, np.float32) for part, size in _subject_sizes().items()}


def _damage(path: Path, kind: str) -> None:
    data = path.read_bytes()
    path.unlink()
    if kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(np.random.default_rng(0).bytes(len(data)))
    elif kind == "folder":
        path.mkdir()
        (path / "inside").write_text("x")
    elif kind == "pickled":  # a valid npz of object arrays: numpy refuses it without allow_pickle
        np.savez(path, allow_pickle=True, **{part: np.array([None], dtype=object) for part in _subject_sizes()},
                 track=np.zeros(5))
    elif kind == "shapes":  # readable, but not what save_chunk writes
        np.savez(path, **{part: np.zeros((2, 3), np.float32) for part in _subject_sizes()}, track=np.zeros(5))
    else:
        raise AssertionError(kind)


DAMAGE_KINDS = ("truncated", "empty", "random", "folder", "pickled", "shapes")


@pytest.mark.parametrize("kind", DAMAGE_KINDS)
def test_a_damaged_chunk_is_named_removed_and_redone(tmp_path, kind):
    """Chunks 0, 2, 4 of two frames; chunk 2 damaged: one warning naming it, it is removed, the run resumes at
    frame 2 with the track saved after chunk 0, and a new chunk 2 can be written in its place."""
    folder = _resume.view_dir(tmp_path / "k.npz", 0, "cam")
    _resume.prepare_view(folder, {"video": "a.mp4"})
    for first in (0, 2, 4):
        _resume.save_chunk(folder, first, _chunk_arrays(2, first), np.array([1.0, 2, 3, 4, first]))
    damaged = folder / "chunk-00000002.npz"
    _damage(damaged, kind)
    assert _resume.finished_chunks(folder, 0, 6, 2) == [(0, 2)]  # no exception before the repair either
    lines: list[str] = []
    assert _resume.check_chunks(folder, 0, 6, 2, lines.append) == [damaged]
    assert len(lines) == 1 and str(damaged) in lines[0] and "detected again" in lines[0], lines
    assert not damaged.exists()
    first, track = _resume.resume_point(folder, 0, 6, 2)
    assert first == 2 and track[4] == 0
    _resume.save_chunk(folder, 2, _chunk_arrays(2, 7.0), np.array([1.0, 2, 3, 4, 2]))
    assert _resume.check_chunks(folder, 0, 6, 2, lines.append) == [] and len(lines) == 1
    body = _resume.load_view(folder, 0, 6, 2)["body"]
    np.testing.assert_array_equal(body[:, 0, 0], [0, 0, 7, 7, 4, 4])


def test_chunks_are_written_and_read_without_pickle(tmp_path):
    folder = _resume.view_dir(tmp_path / "k.npz", 0, "cam")
    _resume.prepare_view(folder, {"video": "a.mp4"})
    _resume.save_chunk(folder, 0, _chunk_arrays(1), np.array([1.0, 2, 3, 4, 0]))
    with np.load(folder / "chunk-00000000.npz", allow_pickle=False) as data:
        assert all(data[key].dtype != object for key in data.files)
    _damage(folder / "chunk-00000000.npz", "pickled")
    with pytest.raises(ValueError, match=r"chunk-00000000\.npz: not a readable chunk .*pickle"):
        _resume.load_chunk(folder / "chunk-00000000.npz")


@pytest.mark.parametrize("what", ["meta-binary", "meta-folder", "view-file"])
def test_a_damaged_view_folder_starts_the_view_again(tmp_path, what):
    folder = _resume.view_dir(tmp_path / "k.npz", 0, "cam")
    _resume.prepare_view(folder, {"video": "a.mp4"})
    _resume.save_chunk(folder, 0, _chunk_arrays(1), np.array([1.0, 2, 3, 4, 0]))
    if what == "meta-binary":
        (folder / "meta.json").write_bytes(b"\xff\xfe\x00garbage")
    elif what == "meta-folder":
        (folder / "meta.json").unlink()
        (folder / "meta.json").mkdir()
    else:
        shutil.rmtree(folder)
        folder.write_bytes(b"not a folder")
    _resume.prepare_view(folder, {"video": "a.mp4"})
    assert folder.is_dir() and _resume.resume_point(folder, 0, 1) == (0, None)
    assert json.loads((folder / "meta.json").read_text()) == {"video": "a.mp4"}


HOLD_LOCK = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from smplx_jax.detect import _resume
    with _resume.owning(Path(sys.argv[1])):
        print("owned", flush=True)
        time.sleep(120)
""")


def test_one_run_owns_an_output_and_a_dead_owner_is_taken_over(tmp_path):
    out = tmp_path / "k.npz"
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "owned"
        with pytest.raises(_resume.Busy, match=rf"another detect run \(pid {holder.pid}\) is writing it"):
            with _resume.owning(out):
                pass
        holder.kill()  # SIGKILL: no cleanup; the lock file stays with the dead pid in it
        holder.wait(timeout=30)
        assert (_resume.partial_dir(out) / "lock").read_text().strip() == str(holder.pid)
        with _resume.owning(out):
            assert (_resume.partial_dir(out) / "lock").read_text().strip() == str(os.getpid())
        with _resume.owning(out):  # released on leaving
            pass
    finally:
        holder.kill()
        holder.wait(timeout=30)
        holder.stdout.close()


@needs_mediapipe
def test_a_second_detect_on_one_output_is_refused_in_one_line(tmp_path, capsys):
    video = write_video(tmp_path / "a.avi", 5)
    out = tmp_path / "k.npz"
    with _resume.owning(out):  # another open file description: flock refuses it in this process too
        assert main(["detect", str(video), "--out", str(out), "--quiet"]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and f"another detect run (pid {os.getpid()})" in lines[0], lines
    assert lines[0].startswith("smplx-jax detect: error: ")


def truncated_video(path: Path, num_frames: int = 100) -> Path:
    """An MJPG AVI cut in half: its header still counts `num_frames` frames."""
    write_video(path, num_frames)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


@needs_mediapipe
def test_a_truncated_video_is_refused_before_detection(tmp_path, capsys):
    video = truncated_video(tmp_path / "cut.avi")
    assert _video.probe_video(video).num_frames == 100  # the header still says 100
    last = _video.last_readable_frame(_video.probe_video(video), 100)
    assert 0 < last < 99
    out = tmp_path / "k.npz"
    began = time.monotonic()
    assert main(["detect", str(video), "--out", str(out), "--quiet"]) == 2
    seconds = time.monotonic() - began
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and str(video) in lines[0] and f"the last readable frame is {last}" in lines[0], lines
    assert f"--frames 0:{last + 1}" in lines[0]
    assert not _resume.partial_dir(out).exists() and not out.exists()
    assert seconds < 5.0, f"refused after {seconds:.1f} s"
    _video.check_readable(_video.probe_video(video), 0, last + 1)  # the frames there are pass
    # the whole of stderr, FFmpeg's own lines included ("No JPEG data found in image"), is our one line
    result = subprocess.run([sys.executable, "-m", "smplx_jax.cli", "detect", str(video), "--out", str(out)],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and result.stderr.strip().splitlines() == lines, result.stderr


def test_the_readability_check_passes_whole_videos(tmp_path):
    video = _video.probe_video(write_video(tmp_path / "a.avi", 12))
    _video.check_readable(video, 0, 12)
    _video.check_readable(video, 11, 12)
    assert _video.last_readable_frame(video, 12) == 11


@needs_sequence
def test_the_readability_check_passes_the_real_sequence():
    for path in VIDEOS:
        _video.check_readable(_video.probe_video(path), 0, 100)


def test_frames_with_a_negative_start_is_one_line(tmp_path, capsys):
    video = write_video(tmp_path / "a.avi", 5)
    assert main(["detect", str(video), "--out", str(tmp_path / "k.npz"), "--frames", "-5:10"]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert lines == ["smplx-jax detect: error: --frames '-5:10': expected non-negative frame indices"], lines


def test_the_fingerprint_tells_apart_videos_of_one_size_and_time(tmp_path):
    """A video replaced by another of the same size and modification time (another take copied with its times
    kept): the fingerprint differs, so its resume chunks are not reused; the same file keeps its fingerprint."""
    path = write_video(tmp_path / "a.avi", 6)
    before = path.stat()
    meta = dict(start=0, rotation=0, settings={})
    meta_before = _resume.view_meta(path, **meta, fingerprint=_video.fingerprint(_video.probe_video(path)))
    assert meta_before["video_fingerprint"] == _video.fingerprint(_video.probe_video(path))
    folder = _resume.view_dir(tmp_path / "k.npz", 0, "a")
    _resume.prepare_view(folder, meta_before)
    _resume.save_chunk(folder, 0, _chunk_arrays(1), np.array([1.0, 2, 3, 4, 0]))

    other = tmp_path / "other.avi"
    writer = cv2.VideoWriter(str(other), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    for index in range(6):
        writer.write(np.full((48, 64, 3), 200 - 10 * index, dtype=np.uint8))
    writer.release()
    data = other.read_bytes()[: before.st_size]
    path.write_bytes(data + b"\0" * (before.st_size - len(data)))  # same size
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))  # same modification time
    assert path.stat().st_size == before.st_size and path.stat().st_mtime_ns == before.st_mtime_ns
    meta_after = _resume.view_meta(path, **meta, fingerprint=_video.fingerprint(_video.probe_video(path)))
    assert {key for key in meta_before if meta_before[key] != meta_after[key]} == {"video_fingerprint"}
    _resume.prepare_view(folder, meta_after)
    assert _resume.resume_point(folder, 0, 1) == (0, None), "chunks of the replaced video were kept"


@needs_mediapipe
def test_a_rerun_over_a_damaged_chunk_warns_once_and_redoes_it(tmp_path, capsys, monkeypatch):
    """End to end: a run stopped before its final write leaves chunks 0 and 25 of a 30-frame video; chunk 25 is
    overwritten with random bytes; the rerun names it in one warning, detects its 5 frames again and writes OUT."""
    import smplx_jax.io
    from smplx_jax.detect import detect_videos

    video = write_video(tmp_path / "blank.avi", 30)
    out = tmp_path / "k.npz"

    def fail(*args, **kwargs):
        raise RuntimeError("stopped before the final write")

    with monkeypatch.context() as patch:
        patch.setattr(smplx_jax.io, "save_keypoints", fail)
        with pytest.raises(RuntimeError, match="before the final write"):
            detect_videos([video], out, workers=1, show_progress=False)
    view = _resume.view_dir(out, 0, "blank")
    assert sorted(path.name for path in view.glob("chunk-*.npz")) == ["chunk-00000000.npz", "chunk-00000025.npz"]
    _damage(view / "chunk-00000025.npz", "random")
    capsys.readouterr()
    assert main(["detect", str(video), "--out", str(out), "--quiet"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    warnings_ = [line for line in lines if "warning" in line]
    assert len(warnings_) == 1 and "chunk-00000025.npz" in warnings_[0], lines
    assert warnings_[0].startswith("smplx-jax detect: warning: damaged resume chunk ")
    assert "(5 images detected" in lines[-1], lines
    assert out.is_file() and not _resume.partial_dir(out).exists()
