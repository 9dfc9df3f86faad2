"""`smplx-jax export`: a fit (fit.npz) written for other tools: BVH, TRC (joints, Holistic landmarks), GLB."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

HELP = ("Export a fit (fit.npz) for other tools: --bvh (animation packages), --trc / --trc-landmarks (OpenSim, "
        "Pose2Sim), --glb (Blender, web viewers).")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smplx_jax.cli._gender import add_gender_option

    parser.add_argument("fit", type=Path, metavar="FIT", help="fit.npz from `smplx-jax fit`")
    parser.add_argument("--model", default=None,
                        help="the body model the fit was made with (default: the bundled open model; its SHA-256 is "
                             "checked against the fit's)")
    add_gender_option(parser, reads_fit=True)
    parser.add_argument("--bvh", type=Path, default=None, metavar="OUT.bvh",
                        help="BVH: 55-joint skeleton (fingers included) from the fitted shape, rotations per frame")
    parser.add_argument("--trc", type=Path, default=None, metavar="OUT.trc",
                        help="TRC markers of the 55 fitted joints (metres, Y-up, as Pose2Sim writes them)")
    parser.add_argument("--trc-landmarks", type=Path, default=None, metavar="OUT.trc",
                        help="TRC markers of the fitted body's 553 MediaPipe Holistic landmarks")
    parser.add_argument("--glb", type=Path, default=None, metavar="OUT.glb",
                        help="animated skinned glTF binary with expression morph targets")
    parser.add_argument("--up", choices=("z", "y"), default="z",
                        help="the up axis of the fit's world (default z, as the calibrations); BVH, TRC and GLB are "
                             "written Y-up")
    parser.add_argument("--units", choices=("m", "cm", "mm"), default="m",
                        help="units of the BVH (m, cm, mm) and TRC (m, mm) files (default m)")


def run(args: argparse.Namespace) -> int:
    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._pipeline import check_out_file, check_spares_inputs
    from smplx_jax.io import (atomic_write, load_fit, load_fit_model, save_fit_bvh, save_fit_glb,
                              save_fit_joints_trc, save_fit_landmarks_trc)

    outputs = {"--bvh": args.bvh, "--trc": args.trc, "--trc-landmarks": args.trc_landmarks, "--glb": args.glb}
    if all(path is None for path in outputs.values()):
        raise ValueError(f"nothing to export: give at least one of {', '.join(outputs)}")
    gender = gender_option(args)
    if args.units == "cm" and (args.trc or args.trc_landmarks):
        raise ValueError("--units cm: TRC files are in m or mm (OpenSim reads both); pick one of those")
    chosen = {option: path for option, path in outputs.items() if path is not None}
    check_spares_inputs(chosen.items(), [("FIT", args.fit), ("--model", None if args.model is None
                                                             else Path(args.model))])
    for option, path in chosen.items():
        check_out_file(path, option)
        same = [other for other, path_other in chosen.items()
                if other != option and Path(path_other).resolve() == Path(path).resolve()]
        if same:
            raise ValueError(f"{option} {path}: also given to {same[0]}; expected a file of its own for each export")
    fit = load_fit(args.fit)
    # Everything is checked (the model included) before anything is written; the files are then written to
    # temporary names and renamed together, so a failure leaves no export and earlier files as they were.
    model = load_fit_model(fit, args.model, gender=gender) if args.bvh or args.trc_landmarks or args.glb else None
    writers: dict = {"--trc": lambda path: save_fit_joints_trc(path, fit, up_axis=args.up, units=args.units)}
    if model is not None:
        writers.update({
            "--bvh": lambda path: save_fit_bvh(path, fit, model, up_axis=args.up, units=args.units),
            "--trc-landmarks": lambda path: save_fit_landmarks_trc(path, fit, model, up_axis=args.up,
                                                                   units=args.units),
            "--glb": lambda path: save_fit_glb(path, fit, model, up_axis=args.up)})
    with contextlib.ExitStack() as stack:
        for option, path in chosen.items():
            writers[option](stack.enter_context(atomic_write(path)))
    written = list(chosen.values())
    num_frames = fit["joints"].shape[0]
    print(f"exported {num_frames} frames at {fit['fps']:g} fps: " + ", ".join(str(path) for path in written))
    return 0
