"""Pictures of detections, for a person to check: Holistic landmarks drawn on a video frame, all views side by side.

Colours (BGR): the subject's left side blue, right side orange, the middle white, face points green. Connections
are MediaPipe's (pose_connections.py, hands_connections.py of mediapipe 0.10.21).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from smplx_jax.landmarks import PART_NAMES, Keypoints

POSE_CONNECTIONS = (
    (0, 1), (1, 2), (2, 3), (3, 7), (0, 4), (4, 5), (5, 6), (6, 8), (9, 10), (11, 12), (11, 13), (13, 15), (15, 17),
    (15, 19), (15, 21), (17, 19), (12, 14), (14, 16), (16, 18), (16, 20), (16, 22), (18, 20), (11, 23), (12, 24),
    (23, 24), (23, 25), (24, 26), (25, 27), (26, 28), (27, 29), (28, 30), (29, 31), (30, 32), (27, 31), (28, 32),
)
HAND_CONNECTIONS = (
    (0, 1), (0, 5), (9, 13), (13, 17), (5, 9), (0, 17), (1, 2), (2, 3), (3, 4), (5, 6), (6, 7), (7, 8), (9, 10),
    (10, 11), (11, 12), (13, 14), (14, 15), (15, 16), (17, 18), (18, 19), (19, 20),
)
LEFT, RIGHT, MIDDLE, FACE = (255, 140, 30), (30, 140, 255), (255, 255, 255), (80, 220, 80)
MIN_BODY_CONFIDENCE = 0.5
"""Body landmarks below this visibility are not drawn."""
TILE_HEIGHT = 960
"""Height in pixels of each view in `render_detections`."""


def _side(index: int) -> tuple[int, int, int]:
    # MediaPipe body landmarks: 0 is the nose, odd indices the subject's left, even ones the right.
    return MIDDLE if index == 0 else LEFT if index % 2 else RIGHT


def _body_colour(a: int, b: int) -> tuple[int, int, int]:
    sides = {_side(index) for index in (a, b) if index > 0}
    return sides.pop() if len(sides) == 1 else MIDDLE


def _point(xy: np.ndarray, scale: float) -> tuple[int, int]:
    return int(round((xy[0] + 0.5) * scale - 0.5)), int(round((xy[1] + 0.5) * scale - 0.5))


def draw_holistic(image: np.ndarray, body: np.ndarray, left_hand: np.ndarray, right_hand: np.ndarray,
                  face: np.ndarray, *, scale: float = 1.0) -> np.ndarray:
    """Draw one frame's landmarks (each (K, 3) pixels + confidence) on a copy of a BGR image resized by `scale`."""
    canvas = image.copy()
    thickness = max(1, int(round(canvas.shape[0] / 400)))
    for index in np.flatnonzero(face[:, 2] > 0):
        cv2.circle(canvas, _point(face[index], scale), max(1, thickness // 2), FACE, -1, cv2.LINE_AA)
    for hand, colour in ((left_hand, LEFT), (right_hand, RIGHT)):
        if (hand[:, 2] > 0).any():
            for a, b in HAND_CONNECTIONS:
                cv2.line(canvas, _point(hand[a], scale), _point(hand[b], scale), colour, thickness, cv2.LINE_AA)
    for a, b in POSE_CONNECTIONS:
        if min(body[a, 2], body[b, 2]) >= MIN_BODY_CONFIDENCE:
            cv2.line(canvas, _point(body[a], scale), _point(body[b], scale), _body_colour(a, b), thickness * 2,
                     cv2.LINE_AA)
    for index in np.flatnonzero(body[:, 2] >= MIN_BODY_CONFIDENCE):
        cv2.circle(canvas, _point(body[index], scale), thickness * 3, _side(int(index)), -1, cv2.LINE_AA)
    return canvas


def render_detections(images: Sequence[np.ndarray], keypoints: Keypoints, frame: int, *,
                      video_frame: int | None = None, tile_height: int = TILE_HEIGHT) -> np.ndarray:
    """All views of keypoint frame `frame` side by side, with their detections drawn and a label each.

    Args:
        images: the video frame of every view (BGR), in the keypoints' camera order (read them with
            `smplx_jax.detect.read_frame`).
        keypoints: a `smplx_jax.landmarks.Keypoints`.
        frame: frame index into the keypoints.
        video_frame: the matching frame index in the videos, for the labels (default `frame`; add the start of
            `--frames`).
        tile_height: height of each view in the picture.
    Returns:
        A BGR image (tile_height, sum of tile widths, 3).
    """
    if len(images) != keypoints.num_cameras:
        raise ValueError(f"{len(images)} images for {keypoints.num_cameras} cameras in the keypoints; expected equal")
    if not 0 <= frame < keypoints.num_frames:
        raise ValueError(f"frame {frame}: expected 0 <= frame < {keypoints.num_frames} (frames in the keypoints)")
    video_frame = frame if video_frame is None else video_frame
    tiles = []
    for camera, image in enumerate(images):
        scale = tile_height / image.shape[0]
        image = cv2.resize(image, (int(round(image.shape[1] * scale)), tile_height), interpolation=cv2.INTER_AREA)
        parts = {part: getattr(keypoints, part)[camera, frame] for part in PART_NAMES}
        tile = draw_holistic(image, **parts, scale=scale)
        found = [name for name, key in (("body", "body"), ("L hand", "left_hand"), ("R hand", "right_hand"),
                                        ("face", "face")) if (parts[key][:, 2] > 0).any()]
        label = f"{keypoints.camera_names[camera]} frame {video_frame}: {', '.join(found) or 'nothing'}"
        for colour, width in (((0, 0, 0), 5), ((255, 255, 255), 2)):
            cv2.putText(tile, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, colour, width, cv2.LINE_AA)
        tiles.append(tile)
    return np.concatenate(tiles, axis=1)
