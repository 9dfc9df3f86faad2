"""`smplx-jax run`: detection, fitting and overlays in one go (videos + calibration -> fit.npz, overlay.mp4)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from smplx_jax.cli._pipeline import FIT_OUTPUT_NAMES

HELP = "Detect, fit and draw overlays in one go: videos + calibration -> DIR/keypoints.npz, fit.npz, overlay.mp4."

DETECTIONS_META = "keypoints.json"
"""Next to DIR/keypoints.npz: the videos and frame range it was detected from (a rerun with the same reuses it)."""

RUN_OUTPUT_NAMES = (*FIT_OUTPUT_NAMES, "keypoints.npz", DETECTIONS_META, "keypoints.npz.partial", "overlay.mp4",
                    "overlay.png")
"""What `run` writes into --out: the fit's files, the detections (and their resume folder), the overlays."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smplx_jax.cli._fit import add_fit_options

    parser.add_argument("--calib", required=True, type=Path,
                        help="calibration (our JSON, Pose2Sim TOML, EasyMocap folder, Qualisys .qca.txt)")
    parser.add_argument("--videos", required=True, nargs="+", type=Path, metavar="VIDEO",
                        help="synchronized videos, one per camera (camera name = file name without suffix)")
    parser.add_argument("--out", required=True, type=Path, help="output folder (created if needed)")
    parser.add_argument("--frames", default=None, metavar="A:B", help="video frames A..B-1 (either end optional)")
    parser.add_argument("--by-order", action="store_true",
                        help="pair videos with calibration cameras by position, not by name")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="detection processes (default one per core, at most one per view)")
    parser.add_argument("--no-video", action="store_true", help="skip the overlay video and still")
    add_fit_options(parser)


def detect_cached(videos: list[Path], out: Path, *, frames, quiet: bool, command: str, workers: int | None = None):
    """Keypoints of `videos` in `out`/keypoints.npz: reused when it was detected from the same videos and frames,
    else detected now (an interrupted detection resumes)."""
    from smplx_jax.detect import detect_videos
    from smplx_jax.io import load_keypoints

    path, meta_path = out / "keypoints.npz", out / DETECTIONS_META
    meta = {"videos": [str(video.resolve()) for video in videos],
            "sizes": [video.stat().st_size for video in videos], "frames": list(frames)}
    if path.is_file() and meta_path.is_file():
        try:
            same = json.loads(meta_path.read_text()) == meta
        except (OSError, ValueError):
            same = False
        if same:
            print(f"smplx-jax {command}: using the detections cached in {path} (delete it to detect again)",
                  file=sys.stderr)
            return load_keypoints(path)
    summary = detect_videos(videos, path, frames=tuple(frames), workers=workers, show_progress=not quiet)
    from smplx_jax.io import atomic_write

    with atomic_write(meta_path) as temp:
        temp.write_text(json.dumps(meta, indent=2) + "\n")
    print(f"detected {summary.keypoints.num_cameras} views x {summary.keypoints.num_frames} frames "
          f"({summary.images_per_second:.1f} images/s) -> {path}", file=sys.stderr)
    return summary.keypoints


def _check_pairing(cameras, names: list[str], by_order: bool) -> None:
    """Fail before detection when the videos cannot be paired with the calibration (`pair_names`' rule)."""
    from smplx_jax.io import pair_names

    pair_names(cameras.names, names, by_order=by_order, target="--videos (file names without suffix)")


def run(args: argparse.Namespace) -> int:
    import smplx_jax
    from smplx_jax.cli import _render as render
    from smplx_jax.cli._fit import fit_config, fit_inputs
    from smplx_jax.cli._pipeline import (check_out_dir, check_spares_inputs, fit_and_write, fit_cameras,
                                         load_landmark_offsets, quality_exit_code, report)
    from smplx_jax.detect import parse_frame_range, probe_video
    from smplx_jax.io import load_cameras

    check_spares_inputs([("--out", args.out / name) for name in RUN_OUTPUT_NAMES],
                        [*fit_inputs(args), *(("--videos", video) for video in args.videos)])
    config = fit_config(args)
    for video in args.videos:
        if not video.is_file():
            raise FileNotFoundError(f"--videos: {video} does not exist")
    names = [video.stem for video in args.videos]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"--videos: camera names {repeated} repeat; expected one video per camera")
    if len(names) < 2:
        raise ValueError(f"--videos: {len(names)} video given; expected at least two views")
    frames = parse_frame_range(args.frames)
    cameras = load_cameras(args.calib)
    _check_pairing(cameras, names, args.by_order)
    for video in args.videos:
        probe_video(video)  # one that OpenCV cannot open is refused before --out is made
    check_out_dir(args.out)
    from smplx_jax.cli._gender import gender_option

    # a bad --model, --gender or --landmarks-from fails before the detection
    model = smplx_jax.load_model(args.model, gender=gender_option(args))
    offsets = load_landmark_offsets(args.landmarks_from, model)

    keypoints = detect_cached(list(args.videos), args.out, frames=frames, quiet=args.quiet, command="run",
                              workers=args.workers)
    cameras = fit_cameras(cameras, keypoints, by_order=args.by_order, command="run")
    start = frames[0] or 0
    fitted = fit_and_write(model, cameras, keypoints, config, args.out, frame_start=start, glb=args.glb,
                           quiet=args.quiet, landmark_offsets=offsets)
    report(fitted, config, before=(args.out / "keypoints.npz",))
    if args.no_video:
        return quality_exit_code(fitted, accept_poor=args.accept_poor, command="run")
    rendered = render.render_fit(args.out / "fit.npz", args.out / "calibration.json", list(args.videos),
                                 out=args.out / "overlay.mp4", png=args.out / "overlay.png", start=start,
                                 keypoints=args.out / "keypoints.npz", keypoints_start=start, model=args.model,
                                 quiet=args.quiet)
    print("wrote " + ", ".join(str(path) for path in rendered.written))
    return quality_exit_code(fitted, accept_poor=args.accept_poor, command="run")  # the overlay shows what went wrong
