"""Detection: MediaPipe Holistic over synchronized multi-view videos, main-subject tracking, resume.

Imports the io and landmarks floors and `smplx_jax._progress` only (pictures of detections are drawn by `viz`).
Importing this package does not import MediaPipe; only running detection does (the optional `[detect]` extra).
"""

from ._detect import DetectSettings, DetectSummary, detect_videos
from ._subject import SubjectTracker, subject_score
from ._video import parse_frame_range, parse_rotations, probe_video, read_frame, resolve_frame_range

__all__ = [
    "DetectSettings",
    "DetectSummary",
    "SubjectTracker",
    "detect_videos",
    "parse_frame_range",
    "parse_rotations",
    "probe_video",
    "read_frame",
    "resolve_frame_range",
    "subject_score",
]
