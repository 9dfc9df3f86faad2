"""`smplx-jax render`: the fitted mesh over each input video, views tiled, as an mp4 and/or a still PNG."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from smplx_jax.landmarks import PART_OFFSETS

HELP = "Draw the fitted mesh (and detected/reprojected keypoints) over each input video: tiled mp4 and/or PNG."

DETECTION_COLOR = (0, 220, 0)  # BGR green: MediaPipe detections
REPROJECTION_COLOR = (0, 0, 255)  # BGR red: the fitted model's keypoints projected into the view
DETECTION_THRESHOLD = 0.3
"""Detections with a lower confidence are not drawn."""
FACE_START = PART_OFFSETS["face"]
"""Index of the first face landmark in the stacked body, left hand, right hand, face keypoints."""
JOINT_MISMATCH_WARN_M = 0.01
"""Warn when the fit's stored joints and the re-posed model's joints differ by more than this (wrong --model)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fit", required=True, type=Path, help="fit .npz from `smplx-jax fit`")
    parser.add_argument("--calib", required=True, type=Path,
                        help="calibration (JSON, Pose2Sim TOML, EasyMocap, Qualisys)")
    parser.add_argument("--videos", required=True, nargs="+", type=Path, metavar="VIDEO",
                        help="one video per camera: file names (without suffix) equal to camera names, or in the "
                             "order of the fit's cameras")
    parser.add_argument("--out", type=Path, default=None, help="overlay video to write (.mp4)")
    parser.add_argument("--model", default=None, help="SMPL-X model file used for the fit (default: the bundled one)")
    parser.add_argument("--frame", type=int, default=0, help="fit frame for --png (default 0)")
    parser.add_argument("--png", type=Path, default=None, help="also write this frame as a still PNG")
    parser.add_argument("--wireframe", action="store_true", help="draw mesh edges instead of a shaded surface")
    parser.add_argument("--keypoints", type=Path, default=None, help="keypoint .npz whose detections to draw")
    parser.add_argument("--start", type=int, default=0, help="video frame index of the fit's frame 0 (default 0)")
    parser.add_argument("--max-width", type=int, default=1920, help="scale the tiled picture down to this width")
    parser.add_argument("--alpha", type=float, default=0.6, help="mesh opacity in [0, 1] (default 0.6)")


def _pair_videos(videos: list[Path], cameras, fit_names: tuple[str, ...]) -> list[str]:
    """The camera name of each video: by file stem when all stems are camera names, else by the fit's order."""
    for video in videos:
        if not video.exists():
            raise FileNotFoundError(f"video {video} does not exist")
    stems = [video.stem for video in videos]
    repeated = sorted({str(video) for video in videos if videos.count(video) > 1})
    if repeated:
        raise ValueError(f"videos {repeated} given more than once; pass one video per camera")
    if all(stem in cameras.names for stem in stems) and len(set(stems)) == len(stems):
        return stems
    order = [name for name in fit_names if name in cameras.names]
    if len(videos) == len(order) == len(fit_names):
        return order
    raise ValueError(
        f"cannot pair {len(videos)} videos {stems} with cameras: name them after the calibration's cameras "
        f"{list(cameras.names)}, or pass one video per fit camera {list(fit_names)} in that order"
    )


def _scaled_camera(cameras, index: int, scale: float):
    """K, dist, R, t (numpy) of camera `index` for its image resized by `scale` (pixel centres kept aligned)."""
    import numpy as np

    K = np.array(cameras.K[index], dtype=np.float64)
    K[:2, :] *= scale
    K[0, 2] += 0.5 * scale - 0.5  # u' = (u + 0.5) s - 0.5
    K[1, 2] += 0.5 * scale - 0.5
    return K, np.asarray(cameras.dist[index], np.float64), np.asarray(cameras.R[index], np.float64), np.asarray(
        cameras.t[index], np.float64)


def _detections(keypoints, view: int, frame: int):
    """(N, 2) pixels and (N,) confidences of one view's detections at one frame (all parts)."""
    from smplx_jax.landmarks import stack_parts

    stacked = stack_parts({part: array[view, frame] for part, array in keypoints.parts().items()})
    return stacked[:, :2], stacked[:, 2]


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from smplx_jax.cli._posing import load_matching_model, pose_sequence
    from smplx_jax.io import atomic_write, check_image_sizes, load_cameras, load_fit, load_keypoints
    from smplx_jax.viz import draw_keypoints, project_vertices, put_label, render_mesh, tile_views

    if args.out is None and args.png is None:
        raise ValueError("nothing to write: pass --out overlay.mp4 and/or --png still.png")
    if args.out is not None and args.out.suffix.lower() != ".mp4":
        raise ValueError(f"--out {args.out}: expected a .mp4 file name")
    if not 0.0 <= args.alpha <= 1.0:
        raise ValueError(f"--alpha {args.alpha}: expected a value in [0, 1]")
    if args.start < 0:
        raise ValueError(f"--start {args.start}: expected a frame index >= 0")
    fit = load_fit(args.fit)
    params = fit["params"]
    num_frames = params["global_orient"].shape[0]
    if args.png is not None and not 0 <= args.frame < num_frames:
        raise ValueError(f"--frame {args.frame}: the fit {args.fit} has frames 0..{num_frames - 1}")
    cameras = load_cameras(args.calib)
    names = _pair_videos(list(args.videos), cameras, fit["camera_names"])
    cameras = cameras.select(names)
    keypoints = None
    if args.keypoints is not None:
        keypoints = load_keypoints(args.keypoints)
        missing = [name for name in names if name not in keypoints.camera_names]
        if missing:
            raise ValueError(f"{args.keypoints}: cameras {missing} missing; it has {list(keypoints.camera_names)}")
        if keypoints.num_frames < args.start + num_frames:
            print(f"smplx-jax render: warning: {args.keypoints} has {keypoints.num_frames} frames, fewer than "
                  f"--start {args.start} + {num_frames} fit frames; later detections are not drawn", file=sys.stderr)

    first = 0 if args.out is not None else args.frame  # fit frames to draw: all for a video, one for a PNG alone
    last = num_frames if args.out is not None else args.frame + 1
    model = load_matching_model(args.model, params, fit, command="render")
    window = {name: value if name == "betas" else value[first:last] for name, value in params.items()}
    vertices, points, joints, has_map = pose_sequence(model, window)
    mismatch = float(np.nanmax(np.linalg.norm(joints - fit["joints"][first:last], axis=-1)))
    if mismatch > JOINT_MISMATCH_WARN_M:
        print(f"smplx-jax render: warning: re-posed joints differ from the fit's by up to {1000 * mismatch:.0f} mm; "
              "is --model the model the fit used?", file=sys.stderr)
    if not has_map:
        points = points[:, :76]  # no MediaPipe table: reproject the 55 joints and 21 vertex joints instead
    faces = np.asarray(model.faces)
    fit_view = {name: i for i, name in enumerate(fit["camera_names"])}
    errors = fit["reprojection_error_px"]

    captures = [cv2.VideoCapture(str(video)) for video in args.videos]
    try:
        sizes = []
        for video, capture in zip(args.videos, captures):
            if not capture.isOpened():
                raise ValueError(f"video {video}: OpenCV cannot open it (codec or file problem)")
            sizes.append((int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))))
            if args.start:
                capture.set(cv2.CAP_PROP_POS_FRAMES, args.start)
        for warning in check_image_sizes(cameras, np.array(sizes)):
            print(f"smplx-jax render: warning: {warning}", file=sys.stderr)
        columns = int(np.ceil(np.sqrt(len(names))))
        cell_width = min(sizes[0][0], args.max_width // columns)
        fps = fit["fps"]
        if first:
            for capture in captures:
                capture.set(cv2.CAP_PROP_POS_FRAMES, args.start + first)

        def draw(frame: int, images: list) -> np.ndarray:
            views = []
            for c, (name, image) in enumerate(zip(names, images)):
                scale = cell_width / image.shape[1]
                if scale != 1.0:
                    image = cv2.resize(image, (cell_width, int(round(image.shape[0] * scale))),
                                       interpolation=cv2.INTER_AREA)
                K, dist, R, t = _scaled_camera(cameras, c, scale)
                view = render_mesh(image, vertices[frame - first], faces, K, dist, R, t, alpha=args.alpha,
                                   mode="wireframe" if args.wireframe else "shaded")
                if keypoints is not None and args.start + frame < keypoints.num_frames:
                    xy, conf = _detections(keypoints, keypoints.camera_names.index(name), args.start + frame)
                    for part in (slice(0, FACE_START), slice(FACE_START, None)):  # face points drawn smaller
                        view = draw_keypoints(view, xy[part] * scale, conf[part], DETECTION_COLOR,
                                              threshold=DETECTION_THRESHOLD, radius=2 if part.start == 0 else 1)
                finite = np.isfinite(points[frame - first]).all(axis=-1)
                pixels, _ = project_vertices(np.where(finite[:, None], points[frame - first], 0.0), K, dist, R, t)
                pixels = np.where(finite[:, None], pixels, np.nan)
                for part in (slice(0, FACE_START), slice(FACE_START, None)):
                    view = draw_keypoints(view, pixels[part], None, REPROJECTION_COLOR,
                                          radius=2 if part.start == 0 else 1, marker="cross")
                error = errors[frame, fit_view[name]] if name in fit_view else np.nan
                error_text = f"{error:.1f} px" if np.isfinite(error) else "n/a"
                views.append(put_label(view, f"{name}  frame {args.start + frame}  reproj {error_text}"))
            mean_error = np.nanmean(errors[frame]) if np.isfinite(errors[frame]).any() else np.nan
            grid = tile_views(views, columns=columns, max_width=args.max_width)
            return put_label(grid, f"frame {args.start + frame}/{args.start + num_frames - 1}   mean reprojection "
                                   f"error {mean_error:.1f} px", corner="bottom-left",
                             scale=max(0.4, grid.shape[0] / max(1, -(-len(names) // columns)) / 900.0))

        def read_all(frame: int) -> list | None:
            images = []
            for video, capture in zip(args.videos, captures):
                ok, image = capture.read()
                if not ok:
                    print(f"smplx-jax render: warning: video {video} ended at frame {args.start + frame}; "
                          f"{frame} of {num_frames} fit frames rendered", file=sys.stderr)
                    return None
                images.append(image)
            return images

        writer = None
        written = 0
        began = time.perf_counter()
        with atomic_write(args.out if args.out is not None else args.png) as temp:
            for frame in range(first, last):
                images = read_all(frame)
                if images is None:
                    break
                picture = draw(frame, images)
                if args.png is not None and frame == args.frame:
                    if args.out is None:
                        if not cv2.imwrite(str(temp), picture):
                            raise ValueError(f"--png {args.png}: OpenCV could not write it")
                    else:
                        with atomic_write(args.png) as png_temp:
                            if not cv2.imwrite(str(png_temp), picture):
                                raise ValueError(f"--png {args.png}: OpenCV could not write it")
                if args.out is None:
                    continue
                if writer is None:
                    height, width = picture.shape[:2]
                    writer = cv2.VideoWriter(str(temp), cv2.VideoWriter.fourcc(*"mp4v"), fps, (width, height))
                    if not writer.isOpened():
                        raise ValueError(f"--out {args.out}: OpenCV could not open an mp4v writer")
                writer.write(picture)
                written += 1
                elapsed = time.perf_counter() - began
                print(f"\rrender: {written}/{last - first} frames, {written / elapsed:.1f} fps", end="",
                      file=sys.stderr, flush=True)
            if writer is not None:
                writer.release()
                print(file=sys.stderr)
            elif args.out is not None:
                raise ValueError(f"no frames rendered: the videos have no frame {args.start}")
            if args.png is not None and args.out is not None and not args.png.exists():
                print(f"smplx-jax render: warning: --frame {args.frame}: the videos end before it; no PNG written",
                      file=sys.stderr)
    finally:
        for capture in captures:
            capture.release()
    if args.out is not None:
        print(f"wrote {args.out} ({written} frames, {len(names)} views)")
    if args.png is not None:
        print(f"wrote {args.png} (frame {args.start + args.frame})")
    return 0
