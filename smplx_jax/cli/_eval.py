"""`smplx-jax eval`: MPJPE, PA-MPJPE, PVE and acceleration error of a fit against ground truth."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

HELP = "Compare a fit with ground truth: MPJPE, PA-MPJPE, PVE, acceleration error (body, hands, face)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fit", required=True, type=Path, help="fit .npz with joints (F,127,3), optionally vertices")
    parser.add_argument("--gt", required=True, type=Path, help="ground truth .npz with joints (F,J,3) in metres")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the metrics as JSON")
    parser.add_argument("--fps", type=float, default=None, help="frame rate (default: the fit's or gt's 'fps')")
    parser.add_argument("--model", default=None,
                        help="model for PVE when the fit has parameters but no vertices (default: the bundled one)")


def _load_arrays(path: Path, role: str) -> dict:
    import numpy as np

    if not path.exists():
        raise FileNotFoundError(f"{role} file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as error:
        raise ValueError(f"{role} file {path} is not a readable .npz archive ({error})") from None
    if "joints" not in arrays:
        raise ValueError(f"{role} file {path} has no 'joints' array (keys found: {sorted(arrays)}); expected (F,J,3)")
    return arrays


def _fit_vertices(args: argparse.Namespace, fit: dict, gt: dict):
    """The fit's vertices: stored ones, or the fit's parameters posed with the model when the ground truth has
    vertices (None when neither is possible)."""
    if "vertices" in fit or "vertices" not in gt:
        return fit.get("vertices")
    if "global_orient" not in fit:
        return None
    from smplx_jax.cli._posing import load_matching_model, pose_sequence
    from smplx_jax.io import load_fit

    full = load_fit(args.fit)
    model = load_matching_model(args.model, full["params"], full, command="eval")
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

    from smplx_jax.evaluation import evaluate, format_table

    if args.json is not None and not args.json.parent.is_dir():
        raise FileNotFoundError(f"--json {args.json}: folder {args.json.parent} does not exist; create it first")
    fit = _load_arrays(args.fit, "fit")
    gt = _load_arrays(args.gt, "ground-truth")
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
    return 0
