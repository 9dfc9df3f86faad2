"""`smplx-jax eval`: MPJPE, PA-MPJPE, PVE and acceleration error of a fit against ground truth."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

HELP = "Compare a fit with ground truth: MPJPE, PA-MPJPE, PVE, acceleration error (body, hands, face)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smplx_jax.cli._gender import add_gender_option

    parser.add_argument("--fit", required=True, type=Path, help="fit .npz with joints (F,127,3), optionally vertices")
    parser.add_argument("--gt", required=True, type=Path, help="ground truth .npz with joints (F,J,3) in metres")
    parser.add_argument("--gt-units", choices=("m", "mm"), default="m",
                        help="units of the ground truth's joints and vertices (default m; mm is converted); a body "
                             "whose size is implausible in these units is refused")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the metrics as JSON")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG",
                        help="also draw the error of each of the 55 joints (mean and 10th-90th percentile) as a PNG")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: the fit's or gt's 'fps')")
    parser.add_argument("--model", default=None,
                        help="model for PVE when the fit has parameters but no vertices (default: the bundled one)")
    add_gender_option(parser, reads_fit=True)


def _load_arrays(path: Path, role: str) -> dict:
    from smplx_jax.io._npz import numeric_array, read_npz

    if not path.exists():
        raise FileNotFoundError(f"{role} file {path} does not exist")
    arrays = read_npz(path)
    if "joints" not in arrays:
        raise ValueError(f"{role} file {path} has no 'joints' array (keys found: {sorted(arrays)}); expected (F,J,3)")
    for key in ("joints", "vertices", "fps"):
        if key in arrays:
            numeric_array(path, key, arrays[key], ndim=0 if key == "fps" else 3)
    return arrays


def _fit_vertices(args: argparse.Namespace, fit: dict, gt: dict):
    """The fit's vertices: stored ones, or the fit's parameters posed with the model when the ground truth has
    vertices (None when neither is possible)."""
    if "vertices" in fit or "vertices" not in gt:
        return fit.get("vertices")
    if "global_orient" not in fit:
        return None
    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._posing import load_matching_model, pose_sequence
    from smplx_jax.io import load_fit

    full = load_fit(args.fit)
    model = load_matching_model(args.model, full["params"], full, command="eval", gender=gender_option(args))
    if model.num_vertices != gt["vertices"].shape[1]:
        raise ValueError(
            f"{args.gt}: vertices have V={gt['vertices'].shape[1]}, the model {model.name} has {model.num_vertices}; "
            "pass the model of the ground truth with --model, or drop 'vertices' from the ground truth"
        )
    vertices, _, _, _ = pose_sequence(model, full["params"])
    return vertices


def _to_json(value):
    """NaN -> null so the JSON is standard."""
    if isinstance(value, dict):
        return {key: _to_json(item) for key, item in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from smplx_jax.evaluation import check_finite, evaluate, format_table, ground_truth_in_metres

    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._pipeline import check_out_file, check_spares_inputs

    gender_option(args)  # a bad --gender fails before any work
    for path, option in ((args.json, "--json"), (args.plot, "--plot")):  # before any work
        if path is not None:
            check_out_file(path, option)
    check_spares_inputs([("--json", args.json), ("--plot", args.plot)],
                        [("--fit", args.fit), ("--gt", args.gt),
                         ("--model", None if args.model is None else Path(args.model))])
    fit = _load_arrays(args.fit, "fit")
    gt = _load_arrays(args.gt, "ground-truth")
    for key in ("joints", "vertices"):
        if key in fit:
            fit[key] = check_finite(fit[key], source=str(args.fit), field=key)
    gt["joints"], vertices = ground_truth_in_metres(gt["joints"], gt.get("vertices"), units=args.gt_units,
                                                    source=str(args.gt))
    if vertices is not None:
        gt["vertices"] = vertices
    if args.gt_units != "m":
        print(f"ground truth {args.gt}: converted from {args.gt_units} to metres")
    fit_vertices = _fit_vertices(args, fit, gt)
    fps = args.fps
    for source in (fit, gt):
        if fps is None and "fps" in source and np.ndim(source["fps"]) == 0:
            fps = float(source["fps"])
    try:
        result = evaluate(
            fit["joints"],
            gt["joints"],
            fit_vertices=fit_vertices,
            gt_vertices=gt.get("vertices"),
            fps=fps,
        )
    except ValueError as error:
        raise ValueError(f"{args.fit} vs {args.gt}: {error}") from None
    print(format_table(result))
    if "vertices" in gt and fit_vertices is None:
        print("PVE: not computed, the fit file has neither 'vertices' nor parameters to pose")
    if args.json is not None:
        from smplx_jax.io import atomic_write

        payload = {"fit": str(args.fit), "gt": str(args.gt), **result}
        with atomic_write(args.json) as temporary:
            temporary.write_text(json.dumps(_to_json(payload), indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.plot is not None:
        from smplx_jax.io import atomic_write
        from smplx_jax.model import tables
        from smplx_jax.viz import plot_joint_errors

        joints = min(55, fit["joints"].shape[1], gt["joints"].shape[1])
        frames = min(len(fit["joints"]), len(gt["joints"]))
        errors = 1000 * np.linalg.norm(fit["joints"][:frames, :joints] - gt["joints"][:frames, :joints], axis=-1)
        with atomic_write(args.plot) as temporary:
            temporary.write_bytes(plot_joint_errors(errors, tables.SMPLX_JOINT_NAMES[:joints],
                                                    title=f"{args.fit} vs {args.gt}: error per joint"))
        print(f"wrote {args.plot}")
    return 0
