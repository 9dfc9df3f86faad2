"""`smplx-jax render`: the fitted mesh over each input video, views tiled, as an H.264 mp4 and/or a still PNG.

`render_fit` is the whole command as a function with typed arguments (what `smplx-jax run` calls); `run` only
parses the options.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import queue
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

HELP = "Draw the fitted mesh (and detected/reprojected keypoints) over each input video: tiled H.264 mp4 and/or PNG."

JOINT_MISMATCH_WARN_M = 0.01
"""Warn when the fit's stored joints and the re-posed model's joints differ by more than this (wrong --model)."""
MAX_WORKERS = 4
"""Drawing processes at most (default: one per core up to this)."""
MIN_FRAMES_PER_WORKER = 8
"""Fewer frames than this per process are drawn in this process (starting a process costs about a second)."""
READ_AHEAD = 4
"""Video frames read ahead of the drawing by a background thread."""
CHECK_FRAMES = 32
"""For a still alone, the calibration is checked against the detections on this many frames spread over the fit."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fit", required=True, type=Path, help="fit .npz from `smplx-jax fit`")
    parser.add_argument("--calib", required=True, type=Path,
                        help="calibration the fit was made with (JSON, Pose2Sim TOML, EasyMocap, Qualisys)")
    parser.add_argument("--videos", required=True, nargs="+", type=Path, metavar="VIDEO",
                        help="videos of the fit's cameras: file names (without suffix) equal to the fit's camera "
                             "names, or with --by-order one per fit camera in the fit's order")
    parser.add_argument("--by-order", action="store_true",
                        help="pair the calibration's cameras and the videos with the fit's cameras by position "
                             "(as `fit --by-order` did), not by name")
    parser.add_argument("--out", type=Path, default=None, help="overlay video to write (.mp4, H.264)")
    from smplx_jax.cli._gender import add_gender_option

    parser.add_argument("--model", default=None, help="SMPL-X model file used for the fit (default: the bundled one)")
    add_gender_option(parser, reads_fit=True)
    parser.add_argument("--frame", type=int, default=0, help="fit frame for --png (default 0)")
    parser.add_argument("--png", type=Path, default=None, help="also write this frame as a still PNG")
    parser.add_argument("--wireframe", action="store_true", help="draw mesh edges instead of a shaded surface")
    parser.add_argument("--keypoints", type=Path, default=None,
                        help="keypoint .npz whose detections to draw; the calibration is checked against them")
    parser.add_argument("--keypoints-start", type=int, default=0, metavar="N",
                        help="video frame of the keypoint file's frame 0 (default 0; `detect --frames A:B` "
                             "starts at A)")
    parser.add_argument("--start", type=int, default=None,
                        help="video frame of the fit's frame 0 (default: from the fit, else 0)")
    parser.add_argument("--max-width", type=int, default=1920, help="scale the tiled picture down to this width")
    parser.add_argument("--columns", type=int, default=None,
                        help="views per row (default: the grid nearest 16:9, e.g. four portrait views in a row)")
    parser.add_argument("--alpha", type=float, default=0.6, help="mesh opacity in [0, 1] (default 0.6)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help=f"processes drawing frames in parallel (default one per core, at most {MAX_WORKERS})")
    parser.add_argument("--report", type=Path, default=None, metavar="PNG",
                        help="also write a picture of how the fit went: per-view reprojection error over the frames "
                             "(swapped and interpolated frames marked), the betas against their prior, the cost per "
                             "stage when the fit stores it")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


@dataclasses.dataclass(frozen=True)
class RenderSummary:
    """What `render_fit` wrote."""

    written: tuple[Path, ...]
    frames: int
    """Frames in the video (0 without one)."""
    views: tuple[str, ...]
    frames_per_second: float
    """Frames drawn and encoded per second (the video loop only)."""
    reprojection_px: tuple[float, ...] | None
    """With keypoints: the median distance per view between the reprojected body and the detections."""


def _check_options(out, png, report, alpha: float, start, keypoints_start: int, max_width: int, columns,
                   workers) -> None:
    if out is None and png is None:
        raise ValueError("nothing to write: pass --out overlay.mp4 and/or --png still.png")
    if out is not None and Path(out).suffix.lower() != ".mp4":
        raise ValueError(f"--out {out}: expected a .mp4 file name")
    if report is not None and Path(report).suffix.lower() != ".png":
        raise ValueError(f"--report {report}: expected a .png file name")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"--alpha {alpha}: expected a value in [0, 1]")
    if start is not None and start < 0:
        raise ValueError(f"--start {start}: expected a frame index >= 0")
    if keypoints_start < 0:
        raise ValueError(f"--keypoints-start {keypoints_start}: expected a frame index >= 0")
    if max_width < 16:
        raise ValueError(f"--max-width {max_width}: expected at least 16 pixels")
    if columns is not None and columns < 1:
        raise ValueError(f"--columns {columns}: expected at least 1")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: expected at least 1")
    from smplx_jax.cli._pipeline import check_out_file

    for path, option in ((out, "--out"), (png, "--png"), (report, "--report")):
        if path is not None:
            check_out_file(path, option)  # a folder, a folder that is a file, missing or not writable


def _read_videos(videos: Sequence[Path], first_frame: int, count: int) -> Iterator[list | None]:
    """The frames first_frame.. of every video, read by a background thread (`READ_AHEAD` ahead); None once a
    video ends."""
    import cv2

    captures = [cv2.VideoCapture(str(video)) for video in videos]
    for video, capture in zip(videos, captures):
        if not capture.isOpened():
            for other in captures:
                other.release()
            raise ValueError(f"video {video}: OpenCV cannot open it (codec or file problem)")
        if first_frame:
            capture.set(cv2.CAP_PROP_POS_FRAMES, first_frame)
    frames: queue.Queue = queue.Queue(maxsize=READ_AHEAD)
    stop = threading.Event()

    def reader() -> None:
        try:
            for _ in range(count):
                read = [capture.read() for capture in captures]
                images = [image for _, image in read] if all(ok for ok, _ in read) else None
                while not stop.is_set():
                    try:
                        frames.put(images, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if images is None or stop.is_set():
                    return
        finally:
            for capture in captures:
                capture.release()

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    try:
        for _ in range(count):
            images = frames.get()
            yield images
            if images is None:
                return
    finally:
        stop.set()
        thread.join()


def render_fit(fit: Path, calib: Path, videos: Sequence[Path], *, out: Path | None = None, png: Path | None = None,
               frame: int = 0, model: str | None = None, keypoints: Path | None = None, keypoints_start: int = 0,
               start: int | None = None, by_order: bool = False, wireframe: bool = False, alpha: float = 0.6,
               max_width: int = 1920, columns: int | None = None, workers: int | None = None,
               report: Path | None = None, quiet: bool = False, gender: str | None = None) -> RenderSummary:
    """Draw a fit over its videos: an H.264 .mp4 of every fit frame (`out`) and/or one frame as a PNG (`png`).

    The calibration and the videos are paired with the fit's cameras as `fit` paired them (by name, or by position
    with `by_order`) and refused (ValueError) when they are not the fit's: other camera names or count, a frame rate
    other than the fit's, a fitted body that lies outside a camera's image, or, with `keypoints`, a fitted body that
    reprojects far off the detections.

    Args:
        fit: `fit.npz`. calib: its calibration. videos: the videos of (some of) its cameras.
        out: the .mp4 to write. png: the still to write, of fit frame `frame`.
        model: the body model file the fit used (default the bundled one).
        gender: which bundled model without `model` (default: the gender the fit records).
        keypoints: a keypoint file whose detections are drawn and the calibration checked against;
            `keypoints_start` is the video frame of its frame 0.
        start: the video frame of the fit's frame 0 (default: the fit's `extra/frame_index`, else 0).
        by_order: pair calibration cameras and videos by position.
        wireframe, alpha: how the mesh is drawn. max_width: the picture's width at most. columns: views per row
            (default `smplx_jax.viz.grid_columns`). workers: drawing processes (default one per core, at most
            `MAX_WORKERS`).
        report: a PNG of how the fit went (`smplx_jax.cli._plots.write_fit_report`).
        quiet: no progress line.
    """
    import numpy as np

    from smplx_jax._progress import Progress
    from smplx_jax.cli._fit_views import (check_body_in_views, check_reprojection, check_video_rates,
                                          cameras_for_videos, keypoints_of_views, pair_calibration, pair_videos)
    from smplx_jax.cli._posing import load_matching_model, pose_sequence
    from smplx_jax.io import atomic_write, load_cameras, load_fit
    from smplx_jax.viz import OverlayFrame, OverlayStyle, VideoWriter, draw_overlays, grid_columns

    videos = [Path(video) for video in videos]
    _check_options(out, png, report, alpha, start, keypoints_start, max_width, columns, workers)
    from smplx_jax.cli._pipeline import check_spares_inputs

    check_spares_inputs([("--out", out), ("--png", png), ("--report", report)],
                        [("--fit", Path(fit)), ("--calib", Path(calib)), *(("--videos", video) for video in videos),
                         ("--keypoints", None if keypoints is None else Path(keypoints)),
                         ("--model", None if model is None else Path(model))])
    fitted = load_fit(fit)
    params = fitted["params"]
    num_frames = params["global_orient"].shape[0]
    if png is not None and not 0 <= frame < num_frames:
        raise ValueError(f"--frame {frame}: the fit {fit} has frames 0..{num_frames - 1}")
    if start is None:
        frame_index = fitted["extra"].get("frame_index")
        start = int(np.asarray(frame_index).reshape(-1)[0]) if frame_index is not None and np.size(frame_index) else 0
    fit_names = fitted["camera_names"]
    cameras = pair_calibration(load_cameras(calib), fit_names, by_order=by_order, calib=calib, fit=fit)
    names = pair_videos(videos, fit_names, by_order=by_order)
    sizes = check_video_rates(videos, fitted["fps"], fit)
    cameras = cameras_for_videos(cameras.select(names), sizes, command="render")
    check_body_in_views(cameras, np.asarray(fitted["joints"], np.float64), calib=calib)
    detections = None
    if keypoints is not None:
        detected, stacked = keypoints_of_views(keypoints, names)
        # Fit frame f is video frame start + f, keypoint frame start + f - keypoints_start.
        rows = start - keypoints_start + np.arange(num_frames)
        inside = (rows >= 0) & (rows < detected.num_frames)
        if not inside.all():
            print(f"smplx-jax render: warning: {keypoints} covers {inside.sum()} of the fit's {num_frames} frames "
                  f"(its frame 0 is video frame {keypoints_start}); the others are drawn without detections",
                  file=sys.stderr)
        detections = np.full((len(names), num_frames) + stacked.shape[2:], np.nan, np.float32)
        detections[:, inside] = stacked[:, rows[inside]]

    first = 0 if out is not None else frame  # fit frames to draw: all for a video, one for a PNG alone
    last = num_frames if out is not None else frame + 1
    # Frames to pose: those drawn, and for the check against the detections a sample over the whole fit.
    sample = np.unique(np.linspace(0, num_frames - 1, min(num_frames, CHECK_FRAMES)).round().astype(np.int64))
    posed = np.arange(first, last) if out is not None or detections is None else np.union1d(sample, [frame])
    body = load_matching_model(model, params, fitted, command="render", gender=gender)
    window = {name: value if name == "betas" else value[posed] for name, value in params.items()}
    vertices, points, joints, has_map = pose_sequence(body, window)
    mismatch = float(np.nanmax(np.linalg.norm(joints - fitted["joints"][posed], axis=-1)))
    if mismatch > JOINT_MISMATCH_WARN_M:
        print(f"smplx-jax render: warning: re-posed joints differ from the fit's by up to {1000 * mismatch:.0f} mm; "
              "is --model the model the fit used?", file=sys.stderr)
    fit_view = {name: i for i, name in enumerate(fit_names)}
    view_columns = [fit_view[name] for name in names]
    errors = np.asarray(fitted["reprojection_error_px"], np.float64)[:, view_columns]
    medians = None
    if detections is not None and keypoints is not None and has_map:
        # Not the view-frames the fit found left/right swapped or following someone else, nor the frames it
        # interpolated: their detections are not where the body is.
        trusted = np.ones((len(names), len(posed)), bool)
        for key in ("swapped", "rejected"):
            marked = fitted["extra"].get(key)
            if marked is not None and np.shape(marked) == (len(fit_names), num_frames):
                trusted &= ~np.asarray(marked, bool)[view_columns][:, posed]
        interpolated = fitted["extra"].get("interpolated")
        if interpolated is not None and np.shape(interpolated) == (num_frames,):
            trusted &= ~np.asarray(interpolated, bool)[posed][None]
        body_detections = np.nan_to_num(detections[:, posed, :33])
        body_detections[..., 2] *= trusted[..., None]
        medians = check_reprojection(cameras, points[:, :33], body_detections, errors[posed], calib=calib,
                                     keypoints=keypoints)
    drawn_rows = np.searchsorted(posed, np.arange(first, last))  # row of each drawn frame in the posed arrays
    if not has_map:
        points = points[:, :76]  # no MediaPipe table: reproject the 55 joints and 21 vertex joints instead

    cell_aspect = sizes[0][0] / sizes[0][1]
    columns = grid_columns(len(names), cell_aspect) if columns is None else min(columns, len(names))
    style = OverlayStyle(names=tuple(names), K=np.asarray(cameras.K, np.float64),
                         dist=np.asarray(cameras.dist, np.float64), R=np.asarray(cameras.R, np.float64),
                         t=np.asarray(cameras.t, np.float64), faces=np.asarray(body.faces, np.int64),
                         cell_width=int(min(sizes[0][0], max_width // columns)), columns=columns, alpha=alpha,
                         wireframe=wireframe, max_width=max_width, last_frame=start + num_frames - 1)
    count = last - first
    if workers is None:
        workers = min(MAX_WORKERS, len(os.sched_getaffinity(0)), max(1, count // MIN_FRAMES_PER_WORKER))
    written: list[Path] = []
    progress = Progress(count, "render", unit="frames", quiet=quiet or out is None)
    drawn = 0

    def frames() -> Iterator[OverlayFrame]:
        for offset, images in enumerate(_read_videos(videos, start + first, count)):
            if images is None:
                print(f"\nsmplx-jax render: warning: a video ended at frame {start + first + offset}; "
                      f"{offset} of {count} fit frames rendered", file=sys.stderr)
                return
            index = first + offset
            row = drawn_rows[offset]
            yield OverlayFrame(number=start + index, images=tuple(images), vertices=vertices[row],
                               points=points[row], errors=errors[index],
                               detections=None if detections is None else np.nan_to_num(detections[:, index]))

    def write_png(path: Path, picture) -> None:
        import cv2

        with atomic_write(path) as temp:  # the temporary name ends in the final one: OpenCV sees ".png"
            if not cv2.imwrite(str(temp), picture):
                raise ValueError(f"--png {path}: OpenCV could not write it")
        written.append(Path(path))

    if out is None:
        assert png is not None  # checked by _check_options
        for picture in draw_overlays(style, frames(), workers=1):
            write_png(png, picture)
        if not written:
            raise ValueError(f"--frame {frame}: the videos have no frame {start + frame}; no PNG written")
    else:
        with atomic_write(out) as temp:
            with VideoWriter(temp, fitted["fps"]) as writer:
                for picture in draw_overlays(style, frames(), workers=workers):
                    if png is not None and first + drawn == frame:
                        write_png(png, picture)
                    writer.write(picture)
                    drawn += 1
                    progress.update()
            if drawn == 0:
                raise ValueError(f"no frames rendered: the videos have no frame {start}")
        written.insert(0, Path(out))
        if png is not None and Path(png) not in written:
            print(f"smplx-jax render: warning: --frame {frame}: the videos end before it; no PNG written",
                  file=sys.stderr)
    progress.close()
    if report is not None:
        from smplx_jax.cli._plots import write_fit_report

        written.append(write_fit_report(report, fitted, fit))
    return RenderSummary(written=tuple(written), frames=drawn, views=tuple(names),
                         frames_per_second=progress.rate if drawn else 0.0,
                         reprojection_px=None if medians is None else tuple(float(m) for m in medians))


def run(args: argparse.Namespace) -> int:
    from smplx_jax.cli._gender import gender_option

    summary = render_fit(args.fit, args.calib, args.videos, out=args.out, png=args.png, frame=args.frame,
                         model=args.model, keypoints=args.keypoints, keypoints_start=args.keypoints_start,
                         start=args.start, by_order=args.by_order, wireframe=args.wireframe, alpha=args.alpha,
                         max_width=args.max_width, columns=args.columns, workers=args.workers, report=args.report,
                         quiet=args.quiet, gender=gender_option(args))
    if summary.reprojection_px is not None:
        print("body reprojection against the detections, median px: "
              + "  ".join(f"{name} {px:.1f}" for name, px in zip(summary.views, summary.reprojection_px)))
    for path in summary.written:
        if path.suffix.lower() == ".mp4":
            print(f"wrote {path} ({summary.frames} frames, {len(summary.views)} views, "
                  f"{summary.frames_per_second:.1f} frames/s)")
        else:
            print(f"wrote {path}")
    return 0
