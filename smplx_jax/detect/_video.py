"""Synchronized videos: probing, the frame range, reading frames, and the per-view rotation for portrait phones.

Coordinates: a landmark at normalised (u, v) of an image of size (w, h) lies at continuous position (u w, v h),
whose pixel centres are at half-integers; the keypoint file uses OpenCV's convention (pixel centres at integers), so
pixel = continuous - 0.5. Rotations are undone in continuous coordinates, where they are exact.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
"""FFmpeg's own log lines off (AV_LOG_QUIET; OpenCV reads this at its first capture, unless the user set it): a damaged
video is reported in one line of ours ("the last readable frame is 54"), not preceded by "moov atom not found" or
"Invalid NAL unit size"."""

FINGERPRINT_FRAMES = 3
"""Decoded frames (the first ones) that enter a video's content fingerprint."""
FINGERPRINT_BYTES = 1 << 16
"""Bytes from each end of the file that enter the fingerprint (an mp4's index of sample sizes lies at one end)."""
ROTATIONS = (0, 90, 180, 270)
"""Allowed per-view rotations, in degrees clockwise, applied to each frame before detection."""
_CV2_ROTATE = {90: cv2.ROTATE_90_CLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_COUNTERCLOCKWISE}


@dataclasses.dataclass(frozen=True)
class VideoInfo:
    """What detection needs to know about one video file."""

    path: Path
    """The video file, resolved."""
    name: str
    """Camera name: the file name without its suffix."""
    num_frames: int
    """Frame count reported by the container."""
    fps: float
    """Frames per second."""
    size: tuple[int, int]
    """(width, height) in pixels of the decoded frames, before any rotation."""


def probe_video(path: str | Path) -> VideoInfo:
    """Open `path` and read its frame count, rate and size; raises FileNotFoundError/ValueError if unreadable."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video {str(path)!r} does not exist")
    capture = cv2.VideoCapture(str(path))
    try:
        if not capture.isOpened():
            raise ValueError(f"video {str(path)!r} could not be opened by OpenCV (expected a readable video file)")
        num_frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(capture.get(cv2.CAP_PROP_FPS))
        size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    finally:
        capture.release()
    if num_frames <= 0 or size[0] <= 0 or size[1] <= 0:
        raise ValueError(f"video {str(path)!r} reports {num_frames} frames of size {size}; expected a non-empty video")
    return VideoInfo(path=path.resolve(), name=path.stem, num_frames=num_frames, fps=fps, size=size)


def parse_frame_range(text: str | None) -> tuple[int | None, int | None]:
    """Parse `--frames A:B` (Python slice, either end optional) into (start, stop); None means "not given"."""
    if text is None:
        return None, None
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"--frames {text!r}: expected START:STOP, e.g. 0:100, 10: or :50")
    try:
        start, stop = (int(part) if part.strip() else None for part in parts)
    except ValueError:
        raise ValueError(f"--frames {text!r}: expected whole numbers START:STOP, e.g. 0:100") from None
    if (start is not None and start < 0) or (stop is not None and stop < 0):
        raise ValueError(f"--frames {text!r}: expected non-negative frame indices")
    if start is not None and stop is not None and stop <= start:
        raise ValueError(f"--frames {text!r}: STOP must be greater than START")
    return start, stop


def resolve_frame_range(
    videos: Sequence[VideoInfo], frames: tuple[int | None, int | None]
) -> tuple[int, int]:
    """The frame range [start, stop) shared by all views; unequal lengths are an error unless a range is given."""
    lengths = [video.num_frames for video in videos]
    start, stop = frames
    if start is None and stop is None and len(set(lengths)) > 1:
        listing = ", ".join(f"{video.name}: {video.num_frames}" for video in videos)
        raise ValueError(
            f"the videos have different frame counts ({listing}); frames are aligned by index, so give the range "
            f"to use with --frames START:STOP (STOP at most {min(lengths)})"
        )
    shortest = min(lengths)
    start = 0 if start is None else start
    stop = shortest if stop is None else stop
    if stop > shortest:
        name = videos[lengths.index(shortest)].name
        raise ValueError(f"--frames {start}:{stop}: video {name!r} has only {shortest} frames; "
                         f"expected STOP <= {shortest}")
    if start >= stop:
        raise ValueError(f"--frames {start}:{stop}: the range is empty (videos have {shortest} frames)")
    return start, stop


def parse_rotations(text: str | None, num_views: int) -> tuple[int, ...]:
    """Parse `--rotate` (one value for all views, or one per view, comma-separated) into degrees clockwise."""
    if text is None:
        return (0,) * num_views
    try:
        values = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise ValueError(f"--rotate {text!r}: expected degrees from {ROTATIONS}, comma-separated per view") from None
    if len(values) == 1:
        values = values * num_views
    if len(values) != num_views:
        raise ValueError(f"--rotate {text!r}: got {len(values)} values for {num_views} videos; "
                         f"expected 1 or {num_views}")
    for value in values:
        if value % 360 not in ROTATIONS:
            raise ValueError(f"--rotate {text!r}: {value} is not a multiple of 90 degrees")
    return tuple(value % 360 for value in values)


def rotate_image(image: np.ndarray, degrees: int) -> np.ndarray:
    """Rotate an (H, W, 3) image clockwise by 0, 90, 180 or 270 degrees."""
    return image if degrees == 0 else cv2.rotate(image, _CV2_ROTATE[degrees])


def normalized_to_pixels(uv: np.ndarray, size: tuple[int, int], degrees: int) -> np.ndarray:
    """Map normalised (..., 2) coordinates of the rotated image to pixels of the original (width, height) image."""
    width, height = size
    u, v = uv[..., 0], uv[..., 1]
    # Continuous coordinates in the original image; the rotated image is (height, width) for 90 and 270.
    if degrees == 0:
        x, y = u * width, v * height
    elif degrees == 90:  # rotated (x', y') = (height - y, x), rotated size (height, width)
        x, y = v * width, height - u * height
    elif degrees == 180:
        x, y = width - u * width, height - v * height
    elif degrees == 270:  # rotated (x', y') = (y, width - x)
        x, y = width - v * width, u * height
    else:
        raise ValueError(f"rotation {degrees}: expected one of {ROTATIONS}")
    return np.stack([x, y], axis=-1) - 0.5


def read_frames(video: VideoInfo, start: int, stop: int) -> Iterator[np.ndarray]:
    """Yield BGR frames start..stop-1 of `video`; raises ValueError if the file ends early."""
    capture = cv2.VideoCapture(str(video.path))
    try:
        for index in range(start):  # decode forward rather than seek: seeking is not frame-exact in every container
            if not capture.grab():
                raise ValueError(f"video {str(video.path)!r}: could not read frame {index}; the file ends early")
        for index in range(start, stop):
            ok, frame = capture.read()
            if not ok:
                raise ValueError(
                    f"video {str(video.path)!r}: could not read frame {index} (container reports "
                    f"{video.num_frames} frames); expected frames {start}..{stop - 1} to be readable"
                )
            yield frame
    finally:
        capture.release()


def last_readable_frame(video: VideoInfo, stop: int) -> int:
    """The index of the last frame below `stop` that decodes, reading forward from frame 0 (-1: none does)."""
    capture = cv2.VideoCapture(str(video.path))
    try:
        readable = 0
        while readable < stop and capture.grab():
            readable += 1
    finally:
        capture.release()
    return readable - 1


def check_readable(video: VideoInfo, start: int, stop: int) -> None:
    """Refuse, before any detection, a video whose frames start..stop-1 cannot all be decoded (a truncated file
    whose header still counts every frame).

    First a seek to frame stop-1 (cheap); the seek is not frame-exact in every container, so when it does not land
    there the frames are decoded forward, which settles it (about 5 ms a 1080p frame, against about 100 ms a frame
    of detection).

    Raises:
        ValueError: naming the video, the last readable frame and the frames asked for.
    """
    capture = cv2.VideoCapture(str(video.path))
    try:
        capture.set(cv2.CAP_PROP_POS_FRAMES, stop - 1)
        if capture.grab() and int(capture.get(cv2.CAP_PROP_POS_FRAMES)) == stop:
            return
    finally:
        capture.release()
    last = last_readable_frame(video, stop)
    if last >= stop - 1:
        return
    found = "no frame can be decoded" if last < 0 else f"the last readable frame is {last}"
    hint = f"; give --frames {start}:{last + 1} to use the frames there are" if last >= start else ""
    raise ValueError(f"video {str(video.path)!r}: {found} (the container reports {video.num_frames} frames; the file "
                     f"is probably truncated); expected frames {start}..{stop - 1} to be readable{hint}")


def fingerprint(video: VideoInfo) -> str:
    """A digest of the video's content for resume: SHA-256 of both ends of the file and its first decoded frames.

    Cheap (no pass over the file), and it tells apart two videos of the same size and modification time."""
    digest = hashlib.sha256()
    with open(video.path, "rb") as file:
        digest.update(file.read(FINGERPRINT_BYTES))
        file.seek(max(0, video.path.stat().st_size - FINGERPRINT_BYTES))
        digest.update(file.read(FINGERPRINT_BYTES))
    capture = cv2.VideoCapture(str(video.path))
    try:
        for _ in range(FINGERPRINT_FRAMES):
            ok, frame = capture.read()
            if not ok:
                break
            digest.update(np.ascontiguousarray(frame).tobytes())
    finally:
        capture.release()
    return digest.hexdigest()


def read_frame(video: VideoInfo, index: int) -> np.ndarray:
    """Read one BGR frame."""
    return next(read_frames(video, index, index + 1))
