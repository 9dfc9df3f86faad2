"""`smplx-jax fit`: fit SMPL-X to a multi-view keypoint file with a calibration; writes fit.npz and amass.npz.

The options here (`add_fit_options`, `fit_config`) are shared by `demo` and `run`; the load -> fit -> write steps
live in `smplx_jax.cli._pipeline`.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

LAYOUT_CHOICES = ("auto", "body25", "body25b", "coco18", "halpe26", "coco17", "coco133", "blazepose")
"""--keypoint-layout's values: smplx_jax.io._openpose.LAYOUT_CHOICES (spelt out so that --help imports nothing)."""

HELP = "Fit SMPL-X to multi-view keypoints (from `smplx-jax detect`) with a calibration; writes DIR/fit.npz."


def add_fit_options(parser: argparse.ArgumentParser) -> None:
    """The fitting options shared by `fit`, `run` and `demo --real`."""
    from smplx_jax.fitting import FitConfig

    from smplx_jax.cli._gender import add_gender_option

    parser.add_argument("--model", default=None, help="SMPL-X model file (.npz/.pkl; default: the bundled open model)")
    add_gender_option(parser)
    parser.add_argument("--no-hands", action="store_true", help="do not fit the finger poses")
    parser.add_argument("--no-face", action="store_true", help="do not fit jaw, eyes and expression")
    parser.add_argument("--iterations", type=int, default=None, metavar="N",
                        help=f"Levenberg-Marquardt iterations of the full solve (default {FitConfig.iterations})")
    parser.add_argument("--smooth", type=float, default=None, metavar="W",
                        help="temporal smoothness as a multiple of the default weights (1 default, 0 none)")
    parser.add_argument("--glb", action="store_true", help="also write DIR/fit.glb, an animated skinned mesh")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.add_argument("--landmarks-from", type=Path, default=None, metavar="FIT",
                        help="reuse where the detector's body landmarks sit on this person, learnt by an earlier "
                             "fit of them (its fit.npz), instead of learning it again")
    parser.add_argument("--no-landmark-offsets", action="store_true",
                        help="use the model's landmark map as it is (do not learn per-person landmark offsets)")
    parser.add_argument("--accept-poor", action="store_true",
                        help="exit 0 even when the quality gate calls the fit unusable (exit code 3 otherwise)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--calib", required=True, type=Path,
                        help="calibration (our JSON, Pose2Sim TOML, EasyMocap folder, Qualisys .qca.txt)")
    parser.add_argument("--keypoints", required=True, type=Path,
                        help="keypoint file (.npz) from `smplx-jax detect`, or a folder of OpenPose / Pose2Sim JSON "
                             "(one sub-folder per camera, e.g. a Pose2Sim project's pose/)")
    parser.add_argument("--keypoint-layout", default=None,
                        choices=list(LAYOUT_CHOICES),
                        help="with a JSON folder: its layout (default auto: Pose2Sim's Config.toml pose_model, else "
                             "the keypoint count, else the anatomy for BODY_25 / BODY_25B)")
    parser.add_argument("--fps", type=float, default=None,
                        help="with a JSON folder: frames per second (wins; default from the videos or Pose2Sim's "
                             "Config.toml, inherited from the participant and session folders)")
    parser.add_argument("--image-size", default=None, metavar="WxH",
                        help="with a JSON folder: every camera's image size in pixels (wins; default from the "
                             "videos, a calibration beside the folder, else --calib)")
    parser.add_argument("--person", default=None, metavar="best|N",
                        help="with a JSON folder: which detected person (default: index 0 in Pose2Sim's "
                             "pose-associated folders; with several people per file elsewhere, the person "
                             "associated across views by the calibration in the most views, N: the N-th so "
                             "associated; best: the largest summed confidence per frame and camera, unassociated)")
    parser.add_argument("--out", required=True, type=Path, help="output folder (created if needed)")
    parser.add_argument("--frames", default=None, metavar="A:B",
                        help="fit keypoint frames A..B-1 (either end optional; default all)")
    parser.add_argument("--cameras", default=None, metavar="NAMES",
                        help="comma-separated keypoint camera names to use (default all)")
    parser.add_argument("--by-order", action="store_true",
                        help="pair keypoint cameras with calibration cameras by position, not by name (for "
                             "names that do not pair even without case, separators, leading zeros and words such "
                             "as int_/_img/_json: e.g. left, right with cam01, cam02)")
    add_fit_options(parser)


def fit_config(args: argparse.Namespace):
    """The FitConfig that the command-line options ask for."""
    import dataclasses

    from smplx_jax import FitConfig

    default = FitConfig()
    config = dataclasses.replace(default, fit_hands=not args.no_hands, fit_face=not args.no_face,
                                 landmark_offsets=not args.no_landmark_offsets)
    if args.iterations is not None:
        if args.iterations < 1:
            raise ValueError(f"--iterations {args.iterations}: expected a positive whole number")
        config = dataclasses.replace(config, iterations=args.iterations)
    if args.smooth is not None:
        if not args.smooth >= 0:
            raise ValueError(f"--smooth {args.smooth}: expected a multiple >= 0 of the default smoothness")
        config = dataclasses.replace(config, smooth_joints_weight=default.smooth_joints_weight * args.smooth,
                                     smooth_pose_weight=default.smooth_pose_weight * args.smooth)
    return config


def folder_options(args: argparse.Namespace) -> dict:
    """The options of a JSON keypoint folder that the command line sets (ValueError for them with a .npz)."""
    options: dict = {}
    if args.keypoint_layout is not None:
        options["layout"] = args.keypoint_layout
    if args.fps is not None:
        if not args.fps > 0:
            raise ValueError(f"--fps {args.fps}: expected frames per second > 0")
        options["fps"] = args.fps
    if getattr(args, "image_size", None) is not None:
        match = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", args.image_size)
        if match is None or min(int(match[1]), int(match[2])) < 1:
            raise ValueError(f"--image-size {args.image_size!r}: expected WxH in pixels, e.g. 1920x1080")
        options["image_size"] = (int(match[1]), int(match[2]))
    if args.person is not None:
        if args.person != "best" and not args.person.isdigit():
            raise ValueError(f"--person {args.person!r}: expected 'best' or a person index 0, 1, ...")
        options["person"] = args.person if args.person == "best" else int(args.person)
    if options and not args.keypoints.is_dir():
        raise ValueError(f"--keypoints {args.keypoints}: --keypoint-layout, --fps, --image-size and --person apply to "
                         "a folder of JSON keypoints; a .npz file records its layout, frame rate and image sizes")
    return options


def fit_inputs(args: argparse.Namespace) -> list[tuple[str, Path | None]]:
    """The files a fit reads, by option (for `check_spares_inputs`)."""
    inputs: list[tuple[str, Path | None]] = [("--model", None if args.model is None else Path(args.model)),
                                              ("--landmarks-from", args.landmarks_from)]
    for option in ("calib", "keypoints"):
        if hasattr(args, option):
            inputs.append((f"--{option}", getattr(args, option)))
    return inputs


def run(args: argparse.Namespace) -> int:
    import smplx_jax
    from smplx_jax.cli._pipeline import (FIT_OUTPUT_NAMES, check_out_dir, check_spares_inputs, fit_and_write,
                                         load_inputs, load_landmark_offsets, quality_exit_code, report)

    from smplx_jax.cli._gender import gender_option

    check_spares_inputs([("--out", args.out / name) for name in FIT_OUTPUT_NAMES], fit_inputs(args))
    config = fit_config(args)
    gender = gender_option(args)  # a bad --gender fails before the inputs are read
    cameras, keypoints, start = load_inputs(args.calib, args.keypoints, frames=args.frames, cameras=args.cameras,
                                            by_order=args.by_order, folder_options=folder_options(args),
                                            body_confidence=config.body_confidence_threshold)
    check_out_dir(args.out)
    model = smplx_jax.load_model(args.model, gender=gender)
    offsets = load_landmark_offsets(args.landmarks_from, model)
    fitted = fit_and_write(model, cameras, keypoints, config, args.out, frame_start=start, glb=args.glb,
                           quiet=args.quiet, landmark_offsets=offsets)
    report(fitted, config, keypoints=keypoints)
    return quality_exit_code(fitted, accept_poor=args.accept_poor, command="fit")
