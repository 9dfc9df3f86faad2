"""`smplx-jax convert`: a calibration from one format to another (`load_cameras` then `save_cameras`)."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = ("Convert a calibration (our JSON, Pose2Sim TOML, EasyMocap intri.yml + extri.yml, Qualisys .qca.txt) to "
        "another of these formats, chosen by OUT's name or --format.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", type=Path, metavar="IN", help="calibration to read (format found from its content)")
    parser.add_argument("out", type=Path, metavar="OUT",
                        help="file to write: .json, .toml (Pose2Sim), .qca.txt (Qualisys), or a folder / intri.yml "
                             "(EasyMocap; with --format easymocap a new folder is created in an existing one)")
    parser.add_argument("--format", default=None, choices=("json", "pose2sim", "easymocap", "qualisys"),
                        help="output format (default: from OUT's name)")


def run(args: argparse.Namespace) -> int:
    from smplx_jax.cli._pipeline import check_name_length, check_out_file, check_spares_inputs
    from smplx_jax.io import load_cameras, save_cameras
    from smplx_jax.io._calib_easymocap import EXTRINSICS_NAME, INTRINSICS_NAME, easymocap_folder
    from smplx_jax.io._calibration import calibration_format

    check_name_length(args.out, "OUT")  # before anything looks at OUT (a stat of such a name fails)
    if (args.format or calibration_format(args.out)) == "easymocap":  # two files in the folder OUT (or OUT's)
        folder = easymocap_folder(args.out)
        # an existing folder must take the files; a new one is made in an existing, writable folder
        check_out_file(folder / INTRINSICS_NAME if folder.exists() else folder, "OUT")
        outputs = [("OUT", folder / INTRINSICS_NAME), ("OUT", folder / EXTRINSICS_NAME)]
    else:
        check_out_file(args.out, "OUT")
        outputs = [("OUT", args.out)]
    check_spares_inputs(outputs, [("IN", args.source)])
    cameras = load_cameras(args.source)
    save_cameras(cameras, args.out, format=args.format)
    print(f"wrote {args.out} ({cameras.num_cameras} cameras: {', '.join(cameras.names)})")
    return 0
