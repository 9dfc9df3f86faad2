"""`smplx-jax detect VIDEO... --out keypoints.npz`: MediaPipe Holistic on every frame of every view."""

from __future__ import annotations

import argparse
import re
import sys

_NEGATIVE_NUMBER_OR_RANGE = re.compile(r"^-\d+$|^-\d*\.\d+$|^-?\d*:-?\d*$")
"""What argparse takes for a value, not an option, after an option: its own negative numbers, and ranges such as
-5:10, so that `--frames -5:10` reaches the range check (one error line) instead of argparse's usage block."""

HELP = "detect body, hand and face keypoints in synchronized videos with MediaPipe Holistic (needs the [detect] extra)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser._negative_number_matcher = _NEGATIVE_NUMBER_OR_RANGE  # argparse's own field
    parser.add_argument("videos", nargs="+", metavar="VIDEO", help="synchronized videos, one per camera "
                        "(camera name = file name without suffix)")
    parser.add_argument("--out", required=True, help="keypoint file to write (.npz); an interrupted run resumes "
                        "from OUT.partial/")
    parser.add_argument("--frames", metavar="A:B", help="frame range A..B-1 (either end optional); required when "
                        "the videos differ in length")
    parser.add_argument("--model-complexity", type=int, default=1, choices=(0, 1, 2),
                        help="pose model: 1 full (default, shipped); 0 lite and 2 heavy are downloads MediaPipe "
                        "makes on first use")
    parser.add_argument("--min-detection-confidence", type=float, default=0.5, metavar="X",
                        help="person detector threshold in [0, 1] (default 0.5)")
    parser.add_argument("--min-tracking-confidence", type=float, default=0.5, metavar="X",
                        help="landmark tracking threshold in [0, 1] (default 0.5)")
    parser.add_argument("--rotate", metavar="DEG[,DEG...]", help="clockwise rotation applied before detection, "
                        "one value for all views or one per view (0, 90, 180, 270); keypoints stay in pixels of the "
                        "original video")
    parser.add_argument("--workers", type=int, metavar="N", help="processes, views in parallel (default: one per "
                        "CPU core, at most one per view)")
    parser.add_argument("--preview", metavar="PNG", help="also write a picture of the detections on one frame of "
                        "every view")
    parser.add_argument("--preview-frame", type=int, metavar="N", help="video frame for --preview (default: the "
                        "first detected frame)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from smplx_jax.cli._pipeline import check_out_file, check_spares_inputs
    from smplx_jax.detect import DetectSettings, detect_videos, parse_frame_range, parse_rotations

    frames = parse_frame_range(args.frames)
    rotations = parse_rotations(args.rotate, len(args.videos))
    if args.preview is not None and not args.preview.lower().endswith(".png"):
        raise ValueError(f"--preview {args.preview!r}: expected a .png file name")
    check_out_file(Path(args.out), "--out")
    partial = Path(args.out).with_name(Path(args.out).name + ".partial")  # the resume folder (detect._resume)
    if partial.exists() and not partial.is_dir():
        raise ValueError(f"--out {args.out}: {partial} is a file; expected the resume folder there (remove the file)")
    if args.preview is not None:
        check_out_file(Path(args.preview), "--preview")
    check_spares_inputs([("--out", Path(args.out)), ("--out", partial),
                         ("--preview", None if args.preview is None else Path(args.preview))],
                        [("VIDEO", Path(video)) for video in args.videos])
    if args.preview_frame is not None and (args.preview_frame < (frames[0] or 0)
                                           or (frames[1] is not None and args.preview_frame >= frames[1])):
        raise ValueError(f"--preview-frame {args.preview_frame}: expected a frame inside --frames {args.frames}")
    settings = DetectSettings(model_complexity=args.model_complexity,
                              min_detection_confidence=args.min_detection_confidence,
                              min_tracking_confidence=args.min_tracking_confidence)
    summary = detect_videos(args.videos, Path(args.out), frames=frames, rotations=rotations, settings=settings,
                            workers=args.workers, show_progress=not args.quiet,
                            warn=lambda line: print(f"smplx-jax detect: warning: {line}", file=sys.stderr))
    keypoints = summary.keypoints
    start = frames[0] or 0
    rates = ", ".join(
        f"{name} body {100 * (keypoints.body[c, :, :, 2] > 0).any(-1).mean():.0f}% "
        f"hands {100 * (keypoints.left_hand[c, :, 0, 2] > 0).mean():.0f}/"
        f"{100 * (keypoints.right_hand[c, :, 0, 2] > 0).mean():.0f}% "
        f"face {100 * (keypoints.face[c, :, 0, 2] > 0).mean():.0f}%"
        for c, name in enumerate(keypoints.camera_names)
    )
    print(f"wrote {args.out}: {keypoints.num_cameras} views x {keypoints.num_frames} frames "
          f"({summary.frames_detected} images detected at {summary.images_per_second:.1f} images/s); {rates}",
          file=sys.stderr)
    if args.preview is not None:
        write_preview(args.videos, keypoints, Path(args.preview), start=start, video_frame=args.preview_frame)
        print(f"wrote {args.preview}", file=sys.stderr)
    return 0


def write_preview(videos, keypoints, path, *, start: int, video_frame: int | None) -> None:
    """Write the picture of one frame of every view with its detections (atomically)."""
    import cv2

    from smplx_jax.detect import probe_video, read_frame
    from smplx_jax.io import atomic_write
    from smplx_jax.viz import render_detections

    video_frame = start if video_frame is None else video_frame
    frame = video_frame - start
    if not 0 <= frame < keypoints.num_frames:
        raise ValueError(f"--preview-frame {video_frame}: expected a detected frame, "
                         f"{start}..{start + keypoints.num_frames - 1}")
    if len(videos) != keypoints.num_cameras:
        raise ValueError(f"{len(videos)} videos for {keypoints.num_cameras} cameras in the keypoints; expected equal")
    images = [read_frame(probe_video(path), video_frame) for path in videos]
    picture = render_detections(images, keypoints, frame, video_frame=video_frame)
    with atomic_write(path) as temporary:
        if not cv2.imwrite(str(temporary), picture):
            raise ValueError(f"--preview {str(path)!r}: OpenCV could not write the picture")
