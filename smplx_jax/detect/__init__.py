"""Detection: MediaPipe Holistic over synchronized multi-view videos, main-subject tracking, resume, pictures.

Importing this package does not import MediaPipe; only running detection does (the optional `[detect]` extra).
"""

from ._detect import DetectSettings, DetectSummary, detect_videos
from ._draw import draw_keypoints, render_detections
from ._subject import SubjectTracker, subject_score
from ._video import parse_frame_range, parse_rotations, probe_video, resolve_frame_range

__all__ = [
    "DetectSettings",
    "DetectSummary",
    "SubjectTracker",
    "detect_videos",
    "draw_keypoints",
    "parse_frame_range",
    "parse_rotations",
    "probe_video",
    "render_detections",
    "resolve_frame_range",
    "subject_score",
]
