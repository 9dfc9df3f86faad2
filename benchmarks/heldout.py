"""Real-video accuracy: fit three views of the shared Pose2Sim sequence, reproject into the fourth, for every choice
of the held-out view, against triangulating the same three views; with and without the learnt landmark offsets.

The score is the median pixel distance, in the held-out view, between the fitted (or triangulated) MediaPipe body
landmarks 11-32 and that view's confident detections (confidence > 0.5), over the landmarks both methods place (the
`demo --real` measure). Detections are made once with `smplx-jax detect` and cached in ``--cache``.

    python benchmarks/heldout.py [--data ../shared/data/pose2sim_demo] [--cache benchmarks/results/heldout]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parent.parent / "shared" / "data" / "pose2sim_demo"
VARIANTS = {"landmark offsets": {}, "landmark offsets solved inside PCG": {"landmark_offsets_in_pcg": True},
            "model map only": {"landmark_offsets": False}}
"""FitConfig changes of each variant (the first is the default configuration)."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--cache", type=Path, default=HERE / "results" / "heldout")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    import _common

    import smplx_jax
    from smplx_jax.cameras import triangulate
    from smplx_jax.cli._demo import find_real_inputs, held_out_errors, pair_cameras_by_stem
    from smplx_jax.cli._pipeline import as_dtype, fit_cameras
    from smplx_jax.detect import detect_videos
    from smplx_jax.io import load_cameras, load_keypoints

    if not args.data.is_dir():
        print(f"{args.data}: not found; pass --data DIR (the shared Pose2Sim sequence)", file=sys.stderr)
        return 2
    calibration, videos = find_real_inputs(args.data)
    args.cache.mkdir(parents=True, exist_ok=True)
    cached = args.cache / "keypoints.npz"
    keypoints = load_keypoints(cached) if cached.is_file() else detect_videos(videos, cached).keypoints
    names = list(keypoints.camera_names)
    cameras, _ = pair_cameras_by_stem(load_cameras(calibration), names)
    with contextlib.redirect_stderr(io.StringIO()):  # the letterbox rescale warning
        cameras = fit_cameras(cameras, keypoints, by_order=False, command="benchmark")
    model = smplx_jax.load_model()
    cameras = as_dtype(cameras, model.dtype)
    print(f"held-out view error, {len(names)} views x {keypoints.num_frames} frames of {args.data.name}; "
          f"{_common._cpu_model()}; load average {os.getloadavg()[0]:.2f} at start", flush=True)
    table: dict[str, dict[str, float]] = {"triangulation": {}}
    for variant, changes in VARIANTS.items():
        config = dataclasses.replace(smplx_jax.FitConfig(), **changes)
        table[variant] = {}
        for held in names:
            used = [name for name in names if name != held]
            began = time.perf_counter()
            result = smplx_jax.fit(model, cameras.select(used), keypoints.select_cameras(used), config)
            seconds = time.perf_counter() - began
            body = keypoints.select_cameras([held]).body[0].astype(np.float64)
            fit_error = held_out_errors(cameras.select([held]), body, np.asarray(result.landmarks)[:, :33])
            tri = triangulate(cameras.select(used), keypoints.select_cameras(used).body, min_confidence=0.5)
            tri_error = held_out_errors(cameras.select([held]), body, tri.points)
            both = np.isfinite(fit_error) & np.isfinite(tri_error)
            table[variant][held] = float(np.median(fit_error[both]))
            table["triangulation"][held] = float(np.median(tri_error[both]))
            swaps = ", ".join(f"{n} {int(s.sum())}" for n, s in zip(used, np.asarray(result.swapped)) if s.any())
            print(f"  {variant}, held out {held}: fit {table[variant][held]:.2f} px, triangulation "
                  f"{table['triangulation'][held]:.2f} px ({int(both.sum())} landmarks; swaps repaired: "
                  f"{swaps or 'none'}; left out: {int(np.asarray(result.rejected).sum())} view-frames; "
                  f"{seconds:.1f} s; load {os.getloadavg()[0]:.2f})", flush=True)
    print(f"\n  {'method (3 views)':<36}" + "".join(f"{name:>9}" for name in names) + f"{'mean':>9}")
    for method, row in table.items():
        values = [row[name] for name in names]
        print(f"  {method:<36}" + "".join(f"{v:>9.2f}" for v in values) + f"{np.mean(values):>9.2f}")
    out = HERE / "results" / "heldout.json"
    out.write_text(json.dumps({"cpu": _common._cpu_model(), "table_px": table}, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
