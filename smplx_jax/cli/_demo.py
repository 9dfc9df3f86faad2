"""`smplx-jax demo`: fit a synthetic multi-view sequence with known ground truth (no downloads), or, with `--real DIR`,
detect and fit a real calibrated multi-view folder and measure the error in a held-out view."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

HELP = ("Synthetic multi-view sequence from the bundled model -> fit -> MPJPE, reprojection error, overlay video; "
        "or --real DIR: detect, fit three views, report the error in the fourth.")

DEFAULT_OUT = Path("smplx-jax-demo")
FPS = 30.0
SWAP_FRAMES = 20
"""Frames of the left/right swap in view 2 (at most a third of the sequence)."""
VIDEO_MAX_RENDERS = 120
"""The overlay video draws at most this many views x frames (the rasteriser costs about 0.07 s per view); longer
sequences are shown with every n-th frame, at the matching lower frame rate, so the video still plays in real time."""
VIDEO_CELL_WIDTH = 320
"""Width (px) of one view in the overlay video (a crop around the body)."""
SHEET_FRAMES = 4
SHEET_VIEWS = 4
SHEET_CELL_WIDTH = 360
BOX_PADDING = 0.15
"""Margin around the body in the overlay crops, as a fraction of its size."""
BACKGROUND = (46, 40, 36)  # BGR, dark grey-blue
DETECTION_COLOR = (0, 220, 0)
DETECTION_THRESHOLD = 0.3
HELD_OUT_CONFIDENCE = 0.5
"""Held-out detections count when their confidence exceeds this (MediaPipe visibility)."""
HELD_OUT_LANDMARKS = tuple(range(11, 33))
"""MediaPipe body landmarks scored in the held-out view: shoulders to feet (the face points are left out: the face of
the shared sequence is pixelated, and the pose model's face points are weakly weighted by the fitter)."""
DEMO_OUTPUT_NAMES = ("fit.npz", "amass.npz", "calibration.json", "report.png", "fit.glb", "keypoints.npz",
                     "keypoints.json", "keypoints.npz.partial", "gt.npz", "contact_sheet.png", "overlay.mp4",
                     "metrics.json", "heldout.json")
"""What `demo` (synthetic or --real) may write into --out (`check_spares_inputs` checks them against its inputs)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smplx_jax.cli._fit import add_fit_options

    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default ./{DEFAULT_OUT})")
    parser.add_argument("--cameras", type=int, default=4, metavar="N", help="cameras in the ring (default 4)")
    parser.add_argument("--frames", type=int, default=60, metavar="N", help=f"frames at {FPS:g} fps (default 60)")
    parser.add_argument("--noise", type=float, default=2.5, metavar="PX",
                        help="detection noise, pixels per axis (default 2.5)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of body, motion, cameras and noise")
    parser.add_argument("--no-video", action="store_true", help="skip the overlay video (the contact sheet stays)")
    parser.add_argument("--real", type=Path, default=None, metavar="DIR",
                        help="a calibrated multi-view folder with calibration/ and videos/ (e.g. the shared Pose2Sim "
                             "sequence): detect (cached in --out), fit all views but one, score the held-out view")
    parser.add_argument("--held-out", default=None, metavar="NAME",
                        help="with --real: the view left out of the fit (default the last)")
    parser.add_argument("--real-frames", default=None, metavar="A:B", help="with --real: video frames to use")
    add_fit_options(parser)


# ---------------------------------------------------------------------------------------------------------------------
# Drawing


def view_boxes(cameras, joints, frames) -> list[tuple[float, float, float, float]]:
    """Per view, the (x0, y0, width, height) pixel box around the body over ``frames``, padded, in the image's
    aspect ratio (so the overlay shows the body large, not a small figure in a tall portrait frame)."""
    import jax.numpy as jnp
    import numpy as np

    from smplx_jax import project

    points = np.asarray(joints)[np.asarray(list(frames))][:, :55]
    projected, _ = project(cameras, jnp.asarray(points, cameras.K.dtype))  # (F, C, 55, 2)
    pixels = np.asarray(projected, np.float64)
    boxes = []
    for view in range(len(cameras.names)):
        width, height = (float(v) for v in np.asarray(cameras.image_size[view]))
        xy = pixels[:, view].reshape(-1, 2)
        xy = xy[np.isfinite(xy).all(-1)]
        if not len(xy):
            boxes.append((0.0, 0.0, width, height))
            continue
        (x0, y0), (x1, y1) = xy.min(0), xy.max(0)
        size_h = max((y1 - y0) * (1 + 2 * BOX_PADDING), (x1 - x0) * (1 + 2 * BOX_PADDING) * height / width, 1.0)
        size_h = min(size_h, height)
        size_w = size_h * width / height
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        boxes.append((cx - size_w / 2, cy - size_h / 2, size_w, size_h))
    return boxes


def scaled_camera(cameras, index: int, box, scale: float):
    """K, dist, R, t (float64 numpy) of camera ``index`` for the crop ``box`` (x0, y0, w, h) resized by ``scale``."""
    import numpy as np

    K = np.array(cameras.K[index], dtype=np.float64)
    K[0, 2] -= box[0]
    K[1, 2] -= box[1]
    K[:2, :] *= scale
    K[:2, 2] += 0.5 * scale - 0.5  # u' = (u + 0.5) s - 0.5
    return (K, np.asarray(cameras.dist[index], np.float64), np.asarray(cameras.R[index], np.float64),
            np.asarray(cameras.t[index], np.float64))


def draw_view(cameras, view: int, box, cell_width: int, vertices, faces, detections, label: str):
    """One camera's picture of the crop ``box``: the fitted mesh over a plain background, the view's detections as
    green dots."""
    import numpy as np

    from smplx_jax.landmarks import PART_OFFSETS
    from smplx_jax.viz import draw_keypoints, put_label, render_mesh

    scale = cell_width / box[2]
    width, height = cell_width, int(round(box[3] * scale))
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND
    K, dist, R, t = scaled_camera(cameras, view, box, scale)
    image = render_mesh(image, np.ascontiguousarray(vertices, np.float64), faces, K, dist, R, t, alpha=0.85)
    xy = (detections[:, :2] - np.asarray(box[:2])) * scale + 0.5 * scale - 0.5
    face = PART_OFFSETS["face"]
    for part, radius in ((slice(0, face), 2), (slice(face, None), 1)):  # body and hands, then the face, smaller
        image = draw_keypoints(image, xy[part], detections[part, 2], DETECTION_COLOR,
                               threshold=DETECTION_THRESHOLD, radius=radius)
    return put_label(image, label, scale=0.4)


def stacked_detections(keypoints):
    """(C, F, 553, 3): body, left hand, right hand and face detections side by side."""
    from smplx_jax.landmarks import stack_parts

    return stack_parts(keypoints.parts())


def view_label(name: str, frame: int, error: float, swapped: bool) -> str:
    import math

    text = f"{name} frame {frame}  {error:.1f} px" if math.isfinite(error) else f"{name} frame {frame}"
    return text + ("  L/R swap" if swapped else "")


def write_contact_sheet(path: Path, result, cameras, keypoints, vertices, faces) -> None:
    """A PNG grid: rows are evenly spaced frames, columns the first views."""
    import cv2
    import numpy as np

    from smplx_jax.io import atomic_write
    from smplx_jax.viz import tile_views

    detections = stacked_detections(keypoints)
    frames = np.unique(np.linspace(0, result.num_frames - 1, SHEET_FRAMES).round().astype(int))
    views = range(min(SHEET_VIEWS, len(cameras.names)))
    boxes = view_boxes(cameras, result.joints, frames)
    cells = []
    for frame in frames:
        for view in views:
            cells.append(draw_view(cameras, view, boxes[view], SHEET_CELL_WIDTH, vertices[frame], faces,
                                   detections[view, frame],
                                   view_label(cameras.names[view], int(frame),
                                              float(result.reprojection_error_px[frame, view]),
                                              bool(result.swapped[view, frame]))))
    sheet = tile_views(cells, columns=len(views))
    with atomic_write(path) as temp:
        if not cv2.imwrite(str(temp), sheet):
            raise ValueError(f"{path}: OpenCV could not write the PNG")


def write_overlay_video(path: Path, result, cameras, keypoints, vertices, faces, *, quiet: bool) -> int:
    """An mp4 of all views tiled (fitted mesh over a plain background, detections); returns the frames written."""
    import math

    from smplx_jax._progress import Progress
    from smplx_jax.io import atomic_write
    from smplx_jax.viz import VideoWriter, put_label, tile_views

    detections = stacked_detections(keypoints)
    num_views = len(cameras.names)
    stride = max(1, math.ceil(num_views * result.num_frames / VIDEO_MAX_RENDERS))
    frames = range(0, result.num_frames, stride)
    columns = math.ceil(math.sqrt(num_views))
    boxes = view_boxes(cameras, result.joints, frames)
    writer = None
    progress = Progress(len(frames), "video", quiet=quiet)
    with atomic_write(path) as temp:
        for frame in frames:
            cells = []
            for view in range(num_views):
                cells.append(draw_view(cameras, view, boxes[view], VIDEO_CELL_WIDTH, vertices[frame], faces,
                                       detections[view, frame],
                                       view_label(cameras.names[view], frame,
                                                  float(result.reprojection_error_px[frame, view]),
                                                  bool(result.swapped[view, frame]))))
            grid = tile_views(cells, columns=columns)
            grid = grid[: grid.shape[0] // 2 * 2, : grid.shape[1] // 2 * 2]  # even sides for the encoder
            grid = put_label(grid, f"frame {frame}/{result.num_frames - 1}", corner="bottom-left", scale=0.45)
            if writer is None:
                writer = VideoWriter(temp, result.fps / stride)  # H.264, plays in a browser
            writer.write(grid)
            progress.update()
        if writer is not None:
            writer.close()
    progress.close()
    return len(frames)


# ---------------------------------------------------------------------------------------------------------------------
# The synthetic demo


def _check_options(args: argparse.Namespace) -> None:
    if args.cameras < 2:
        raise ValueError(f"--cameras {args.cameras}: expected at least 2 (triangulation needs two views)")
    if args.frames < 3:
        raise ValueError(f"--frames {args.frames}: expected at least 3 frames")
    if not args.noise >= 0:
        raise ValueError(f"--noise {args.noise}: expected a standard deviation >= 0 pixels")


def _swap_text(truth, found, names) -> str:

    parts = []
    for c, name in enumerate(names):
        if truth[c].any() or found[c].any():
            hit = int((truth[c] & found[c]).sum())
            parts.append(f"{name}: {int(truth[c].sum())} swapped frames, {hit} found, "
                         f"{int((found[c] & ~truth[c]).sum())} false alarms")
    return "; ".join(parts) if parts else "none"


def run_synthetic(args: argparse.Namespace) -> int:
    import numpy as np

    import smplx_jax
    from smplx_jax.cli._fit import fit_config
    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._pipeline import (as_dtype, check_out_dir, check_spares_inputs, fit_and_write, fit_params,
                                         parts_text, quality_exit_code, summary)
    from smplx_jax.cli._posing import pose_sequence
    from smplx_jax.evaluation import evaluate, format_table, save_ground_truth, synthetic_sequence
    from smplx_jax.io import atomic_write, save_cameras, save_keypoints

    began = time.perf_counter()
    from smplx_jax.cli._fit import fit_inputs

    _check_options(args)
    check_spares_inputs([("--out", args.out / name) for name in DEMO_OUTPUT_NAMES], fit_inputs(args))
    config = fit_config(args)
    check_out_dir(args.out)
    model = smplx_jax.load_model(args.model, gender=gender_option(args))
    swap_frames = min(SWAP_FRAMES, args.frames // 3)
    sequence = synthetic_sequence(model, num_cameras=args.cameras, num_frames=args.frames, fps=FPS,
                                  noise_px=args.noise, swap_view=1, swap_frames=swap_frames, seed=args.seed)
    cameras = as_dtype(sequence.cameras, model.dtype)  # the demo's pictures use them too
    print(f"synthetic sequence: {args.frames} frames at {FPS:g} fps, {args.cameras} cameras in a ring, noise "
          f"{args.noise:g} px, 5% gross outliers, each hand missing in a third of the frames, {cameras.names[1]} "
          f"with left and right swapped for {swap_frames} frames (seed {args.seed})")
    save_keypoints(sequence.keypoints, args.out / "keypoints.npz")
    save_cameras(sequence.cameras, args.out / "calibration.json")
    save_ground_truth(args.out / "gt.npz", sequence, model=model)

    fitted = fit_and_write(model, cameras, sequence.keypoints, config, args.out, glb=args.glb, calibration=False,
                           quiet=args.quiet)
    result, seconds = fitted.result, fitted.seconds
    vertices, _, _, _ = pose_sequence(model, fit_params(result))
    with np.load(args.out / "gt.npz") as gt:
        gt_vertices = gt["vertices"]
    metrics = evaluate(result.joints, sequence.joints, fit_vertices=vertices, gt_vertices=gt_vertices, fps=FPS)

    faces = np.asarray(model.faces)
    sheet = args.out / "contact_sheet.png"
    write_contact_sheet(sheet, result, cameras, sequence.keypoints, vertices, faces)
    written = [args.out / "gt.npz", args.out / "keypoints.npz", args.out / "calibration.json", sheet]
    if not args.no_video:
        video = args.out / "overlay.mp4"
        write_overlay_video(video, result, cameras, sequence.keypoints, vertices, faces, quiet=args.quiet)
        written.append(video)
    payload = {"fit_seconds": seconds, "frames_per_second": result.num_frames / seconds,
               "reprojection_error_px": {name: float(np.nanmean(result.reprojection_error_px[:, c]))
                                         for c, name in enumerate(result.camera_names)}, **metrics}
    with atomic_write(args.out / "metrics.json") as temp:
        temp.write_text(json.dumps(payload, indent=2, default=lambda value: None) + "\n")
    written.append(args.out / "metrics.json")

    print(summary(result, seconds, parts=parts_text(config)))
    print(f"left/right swap, truth vs found: {_swap_text(sequence.swapped, np.asarray(result.swapped), cameras.names)}")
    print(format_table(metrics))
    print("wrote " + ", ".join(str(path) for path in [*fitted.written, *written]))
    print(f"demo finished in {time.perf_counter() - began:.1f} s. Next: smplx-jax eval --fit {args.out}/fit.npz "
          f"--gt {args.out}/gt.npz")
    return quality_exit_code(fitted, accept_poor=args.accept_poor, command="demo")


# ---------------------------------------------------------------------------------------------------------------------
# The real-data demo


def find_real_inputs(folder: Path) -> tuple[Path, list[Path]]:
    """The calibration file and the videos of a folder with calibration/ and videos/ (or both side by side)."""
    if not folder.is_dir():
        raise FileNotFoundError(f"--real {folder}: folder not found")
    calib_dir = folder / "calibration" if (folder / "calibration").is_dir() else folder
    video_dir = folder / "videos" if (folder / "videos").is_dir() else folder
    calibration = None
    for pattern in ("*.toml", "*.json", "*.qca.txt", "intri.yml"):
        found = sorted(calib_dir.glob(pattern))
        if found:
            calibration = found[0] if pattern != "intri.yml" else calib_dir
            break
    if calibration is None:
        raise FileNotFoundError(f"--real {folder}: no calibration (.toml, .json, .qca.txt or intri.yml) in {calib_dir}")
    videos = sorted(p for p in video_dir.iterdir() if p.suffix.lower() in (".mp4", ".avi", ".mov", ".mkv"))
    if len(videos) < 3:
        raise ValueError(f"--real {folder}: {len(videos)} videos found in {video_dir}; expected at least 3 "
                         "(two to fit, one held out)")
    return calibration, videos


def pair_cameras_by_stem(cameras, names: list[str]):
    """Calibration cameras renamed after the videos, by the one pairing rule (`smplx_jax.io.pair_cameras`).
    Returns (cameras, how)."""
    from smplx_jax.io import pair_cameras

    paired, how = pair_cameras(cameras, names, target="the videos")
    return paired, how.removeprefix("cameras paired ") or "by name"


def held_out_errors(camera, detections, points) -> "np.ndarray":
    """Pixel distances in one view between projected points (F, 33, 3) and its confident detections (F, 33, 3);
    NaN where a point is missing or the detection is not confident."""
    import jax.numpy as jnp
    import numpy as np

    from smplx_jax import project

    finite = np.isfinite(points).all(-1)
    projected, projected_depth = project(camera, jnp.asarray(np.nan_to_num(points), camera.K.dtype))
    pixels, depth = np.asarray(projected[:, 0], np.float64), np.asarray(projected_depth[:, 0])
    error = np.linalg.norm(pixels - detections[..., :2], axis=-1)
    keep = finite & (depth > 0) & (detections[..., 2] > HELD_OUT_CONFIDENCE)
    keep[:, [k for k in range(33) if k not in HELD_OUT_LANDMARKS]] = False
    return np.where(keep, error, np.nan)


def run_real(args: argparse.Namespace) -> int:
    import numpy as np

    import smplx_jax
    from smplx_jax.cameras import triangulate
    from smplx_jax.cli._fit import fit_config, fit_inputs
    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._pipeline import (as_dtype, check_out_dir, check_spares_inputs, fit_and_write, fit_cameras,
                                         load_landmark_offsets, parts_text, quality_exit_code, summary)
    from smplx_jax.cli._run import detect_cached
    from smplx_jax.detect import parse_frame_range
    from smplx_jax.io import atomic_write, load_cameras

    began = time.perf_counter()
    config = fit_config(args)
    calibration, videos = find_real_inputs(args.real)
    check_spares_inputs([("--out", args.out / name) for name in DEMO_OUTPUT_NAMES],
                        [*fit_inputs(args), ("--real", calibration), *(("--real", video) for video in videos)])
    cameras = load_cameras(calibration)
    names = [video.stem for video in videos]
    cameras, how = pair_cameras_by_stem(cameras, names)
    held = names[-1] if args.held_out is None else args.held_out
    if held not in names:
        raise ValueError(f"--held-out {held!r}: expected one of the views {names}")
    frames = parse_frame_range(args.real_frames)
    print(f"real sequence {args.real}: {len(videos)} views ({', '.join(names)}), calibration {calibration.name} "
          f"paired {how}; held-out view {held}")
    check_out_dir(args.out)
    # a bad --model, --gender or --landmarks-from fails before the detection
    model = smplx_jax.load_model(args.model, gender=gender_option(args))
    offsets = load_landmark_offsets(args.landmarks_from, model)
    keypoints = detect_cached(videos, args.out, frames=frames, quiet=args.quiet, command="demo")
    cameras = fit_cameras(cameras, keypoints, by_order=False, command="demo")
    cameras = as_dtype(cameras, model.dtype)
    used = [name for name in names if name != held]
    fit_keypoints = keypoints.select_cameras(used)
    fitted = fit_and_write(model, cameras.select(used), fit_keypoints, config, args.out,
                           frame_start=frames[0] or 0, glb=args.glb, quiet=args.quiet,
                           landmark_offsets=offsets)
    result, seconds, written = fitted.result, fitted.seconds, list(fitted.written)
    points = result.landmarks  # the fitted landmarks, with the learnt offsets: what the fit predicts a view sees
    held_camera = cameras.select([held])
    held_body = keypoints.select_cameras([held]).body[0].astype(np.float64)
    fit_error = held_out_errors(held_camera, held_body, points[:, :33])
    tri = triangulate(cameras.select(used), fit_keypoints.body, min_confidence=config.body_confidence_threshold)
    tri_error = held_out_errors(held_camera, held_body, tri.points)
    both = np.isfinite(fit_error) & np.isfinite(tri_error)

    def stats(error):
        values = error[both]
        return {"median_px": float(np.median(values)) if values.size else None,
                "mean_px": float(np.mean(values)) if values.size else None}

    report = {"held_out": held, "fit_views": used, "frames": int(keypoints.num_frames),
              "landmarks": list(HELD_OUT_LANDMARKS), "confidence_above": HELD_OUT_CONFIDENCE,
              "points_scored": int(both.sum()), "fit": stats(fit_error), "triangulation": stats(tri_error),
              "fit_only_points": int((np.isfinite(fit_error) & ~both).sum()),
              "fit_seconds": seconds}
    with atomic_write(args.out / "heldout.json") as temp:
        temp.write_text(json.dumps(report, indent=2) + "\n")
    written.append(args.out / "heldout.json")

    print(summary(result, seconds, parts=parts_text(config)))
    print(f"held-out view {held}: error of the {len(used)}-view fit and of triangulating the same {len(used)} views, "
          f"reprojected into {held}, over {report['points_scored']} confident body landmarks (MediaPipe "
          f"{HELD_OUT_LANDMARKS[0]}-{HELD_OUT_LANDMARKS[-1]}, confidence > {HELD_OUT_CONFIDENCE}) that both have")
    print(f"  {'method':<34}{'median px':>10}{'mean px':>10}")
    for label, key in ((f"SMPL-X fit ({len(used)} views)", "fit"), (f"triangulation ({len(used)} views)",
                                                                     "triangulation")):
        values = report[key]
        print(f"  {label:<34}{_px(values['median_px']):>10}{_px(values['mean_px']):>10}")
    if report["fit_only_points"]:
        print(f"  (the fit also covers {report['fit_only_points']} landmarks that triangulation could not place)")
    print("wrote " + ", ".join(str(path) for path in written))
    print(f"demo finished in {time.perf_counter() - began:.1f} s (detections are cached in {args.out}; a second run "
          "skips detection)")
    return quality_exit_code(fitted, accept_poor=args.accept_poor, command="demo")


def _px(value) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def run(args: argparse.Namespace) -> int:
    if args.real is not None:
        return run_real(args)
    if args.held_out is not None or args.real_frames is not None:
        raise ValueError("--held-out and --real-frames need --real DIR")
    return run_synthetic(args)
