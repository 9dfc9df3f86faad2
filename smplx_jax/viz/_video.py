"""An H.264 video writer that browsers play: libx264 in an .mp4 through PyAV (FFmpeg's libraries, in the wheel).

`cv2.VideoWriter` with "mp4v" writes MPEG-4 Part 2, which browsers and most web players do not play; OpenCV's wheels
carry no H.264 encoder. PyAV's wheels bundle FFmpeg with libx264, so nothing beyond `pip install av` is needed.

The file is H.264 High profile, 4:2:0 (`yuv420p`, what browsers decode), constant quality (`crf`), with the index at
the front (`movflags=+faststart`) so a browser starts playing before it has the whole file.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np

CODEC = "libx264"
PIXEL_FORMAT = "yuv420p"
DEFAULT_CRF = 23
"""libx264 constant rate factor: 0 lossless, 23 its default, 51 worst."""
DEFAULT_PRESET = "ultrafast"
"""libx264 speed/size trade-off: "ultrafast" encodes a 1920 x 854 overlay frame in about 14 ms of CPU here, "veryfast"
in about 80 ms (its files are about 3x smaller); the overlay is drawn faster than the slower presets encode it."""


def _rate(fps: float) -> Fraction:
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: {fps} found, expected a positive frame rate")
    return Fraction(float(fps)).limit_denominator(1001)


class VideoWriter:
    """Write BGR uint8 frames of one size as H.264 into an .mp4: ``with VideoWriter(path, fps) as w: w.write(img)``.

    Frames with an odd width or height are padded by one black row or column (4:2:0 needs even sides); every frame
    must have the first frame's size.

    Args:
        path: the file to write (the container is MP4 whatever the suffix, so a temporary name works).
        fps: frames per second.
        crf: libx264 constant rate factor (quality; lower is better and bigger).
        preset: libx264 preset ("ultrafast" ... "veryslow").
    """

    def __init__(self, path: str | Path, fps: float, *, crf: int = DEFAULT_CRF, preset: str = DEFAULT_PRESET):
        import av

        self.path = Path(path)
        self._rate = _rate(fps)
        self._options = {"crf": str(int(crf)), "preset": str(preset)}
        try:
            self._container: Any = av.open(str(self.path), mode="w", format="mp4",
                                           options={"movflags": "+faststart"})
        except OSError as error:
            raise ValueError(f"{self.path}: cannot open it for writing a video ({error})") from error
        self._stream: Any = None  # av's VideoStream, made at the first frame (its size)
        self._size: tuple[int, int] | None = None
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        """Encode one (H, W, 3) uint8 BGR frame."""
        import av

        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"{self.path}: frame has shape {image.shape} and dtype {image.dtype}, expected "
                             "(H, W, 3) uint8 BGR")
        height, width = image.shape[:2]
        size = (width + width % 2, height + height % 2)
        if self._size is None:
            self._size = size
            stream = self._container.add_stream(CODEC, rate=self._rate, options=self._options)
            stream.width, stream.height = self._size
            stream.pix_fmt = PIXEL_FORMAT
            self._stream = stream
        if size != self._size:
            raise ValueError(f"{self.path}: frame {self.frames} is {width}x{height}, the first was "
                             f"{self._size[0]}x{self._size[1]}; expected frames of one size")
        if width % 2 or height % 2:
            image = cv2.copyMakeBorder(image, 0, height % 2, 0, width % 2, cv2.BORDER_CONSTANT, value=(0, 0, 0))
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and finish the file (later calls do nothing)."""
        if self._container is None:
            return
        try:
            if self._stream is not None:
                for packet in self._stream.encode(None):
                    self._container.mux(packet)
        finally:
            self._container.close()
            self._container = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def video_codec(path: str | Path) -> str:
    """The codec name of the first video stream of a file ("h264", "mpeg4", ...), as FFmpeg names it."""
    import av

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video {path} does not exist")
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise ValueError(f"{path}: no video stream")
            return str(container.streams.video[0].codec_context.name)
    except av.error.FFmpegError as error:
        raise ValueError(f"{path}: FFmpeg cannot read it ({error})") from error
