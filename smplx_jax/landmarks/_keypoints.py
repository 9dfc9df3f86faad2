"""Multi-view 2D keypoints in MediaPipe Holistic's layout: the `Keypoints` type (its file is read and written by
`smplx_jax.io`).

Per part, `(C, F, K, 3)` float32: x and y in pixels of the original video, then confidence in [0, 1]; a missing
detection is (0, 0, 0). NaN anywhere in a landmark also marks a miss and is stored as (0, 0, 0). Left and right are
the subject's own.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from smplx_jax.landmarks._layout import PART_NAMES, PART_SIZES


@dataclasses.dataclass(frozen=True, eq=False)
class Keypoints:
    """2D keypoints of one subject seen by C cameras over F frames (numpy arrays, validated on construction)."""

    camera_names: tuple[str, ...]
    """Camera names, the order of the leading axis."""
    fps: float
    """Frames per second of the videos."""
    image_size: np.ndarray
    """`(C, 2)` int: width and height in pixels of each camera's video."""
    body: np.ndarray
    """`(C, F, 33, 3)` float32 MediaPipe Pose landmarks: x, y (pixels), confidence."""
    left_hand: np.ndarray
    """`(C, F, 21, 3)` float32 MediaPipe Hand landmarks of the subject's left hand."""
    right_hand: np.ndarray
    """`(C, F, 21, 3)` float32 MediaPipe Hand landmarks of the subject's right hand."""
    face: np.ndarray
    """`(C, F, 478, 3)` float32 MediaPipe Face Mesh landmarks (with irises)."""

    def __post_init__(self):
        names = tuple(str(n) for n in np.asarray(self.camera_names, dtype=object).ravel())
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"camera_names: duplicate camera names {duplicates}; each camera needs its own name")
        num_cameras = len(names)
        fps = float(np.asarray(self.fps))
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: {fps} found, expected a positive finite frame rate")
        size = np.asarray(self.image_size)
        if size.shape != (num_cameras, 2) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise ValueError(f"image_size: {size.tolist() if size.size < 20 else size.shape} found, expected "
                             f"({num_cameras}, 2) positive [width, height] for cameras {list(names)}")
        object.__setattr__(self, "camera_names", names)
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "image_size", size.astype(np.int64))
        num_frames = None
        for part, count in PART_SIZES.items():
            array = np.asarray(getattr(self, part))
            if array.ndim != 4 or array.shape[2:] != (count, 3):
                raise ValueError(f"{part}: shape {array.shape} found, expected (C, F, {count}, 3)")
            if array.shape[0] != num_cameras:
                raise ValueError(f"{part}: {array.shape[0]} cameras found, expected {num_cameras} "
                                 f"(camera_names {list(names)})")
            if num_frames is None:
                num_frames = array.shape[1]
            elif array.shape[1] != num_frames:
                raise ValueError(f"{part}: {array.shape[1]} frames found, expected {num_frames} as in body")
            missed = np.any(np.isnan(array), axis=-1)
            if missed.any():  # NaN marks a missed landmark (Pose2Sim, Anipose): the same as (0, 0, 0)
                array = np.where(missed[..., None], 0.0, array)
            if not np.all(np.isfinite(array)):
                raise ValueError(f"{part}: {int(np.sum(~np.isfinite(array)))} infinite values; expected finite "
                                 f"numbers (mark a missing landmark with x = y = confidence = 0, or NaN)")
            confidence = array[..., 2]
            if np.any(confidence < 0) or np.any(confidence > 1):
                raise ValueError(f"{part}: confidence in [{confidence.min():.3g}, {confidence.max():.3g}] found, "
                                 f"expected values in [0, 1]")
            object.__setattr__(self, part, array.astype(np.float32))

    @property
    def num_cameras(self) -> int:
        return len(self.camera_names)

    @property
    def num_frames(self) -> int:
        return int(self.body.shape[1])

    def parts(self) -> dict[str, np.ndarray]:
        """The four landmark arrays by part name."""
        return {part: getattr(self, part) for part in PART_NAMES}

    def select_frames(self, start: int, stop: int | None = None) -> Keypoints:
        """Frames `start:stop` (Python slice semantics)."""
        window = slice(start, stop)
        return dataclasses.replace(self, body=self.body[:, window], left_hand=self.left_hand[:, window],
                                   right_hand=self.right_hand[:, window], face=self.face[:, window])

    def select_cameras(self, names) -> Keypoints:
        """The cameras called `names`, in that order; ValueError naming any name this file lacks."""
        names = [str(n) for n in names]
        missing = [n for n in names if n not in self.camera_names]
        if missing:
            raise ValueError(f"cameras {missing} not found in the keypoints; they have {list(self.camera_names)}")
        index = [self.camera_names.index(n) for n in names]
        return dataclasses.replace(self, camera_names=tuple(names), image_size=self.image_size[index],
                                   body=self.body[index], left_hand=self.left_hand[index],
                                   right_hand=self.right_hand[index], face=self.face[index])
