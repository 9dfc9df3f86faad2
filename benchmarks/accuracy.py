"""Accuracy of ``smplx_jax.fit`` on synthetic sequences: MPJPE / PA-MPJPE over detection noise and camera counts.

Each case is a synthetic sequence of the bundled open model (``smplx_jax.evaluation.synthetic_sequence``) with the
quality-bar corruptions (5% gross outliers, hands missing in a third of the frames, one view swapped left/right for
20 frames; ``--clean`` removes them) and Gaussian pixel noise of the given standard deviation per axis. The same seed
gives the same motion, cameras and corruptions at every noise level. Metrics (``smplx_jax.evaluation.evaluate``):
body = the 55 kinematic joints, world coordinates; hands = 21 joints per hand after wrist alignment (both hands
averaged); PA = per-frame similarity Procrustes; acceleration error in mm per frame^2; reprojection error = median
over frames and views of the mean pixel error of the body keypoints used.

    python benchmarks/accuracy.py [--quick] [--noise 0 2 5 10] [--views 2 4 8] [--frames 100]
                                  [--out benchmarks/results/accuracy.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax and smplx_jax are imported: the persistent cache off unless --cache

import _common  # noqa: E402
import numpy as np  # noqa: E402

import smplx_jax  # noqa: E402
from smplx_jax.evaluation import evaluate  # noqa: E402

FULL = {"noise": [0.0, 2.0, 5.0, 10.0], "views": [2, 4, 8], "frames": 100, "budget_s": None}
QUICK = {"noise": [0.0, 2.0, 5.0, 10.0], "views": [2, 4], "frames": 40, "budget_s": 600.0}
QUALITY_BARS_MM = {"mpjpe_mm": 20.0, "pa_mpjpe_mm": 15.0, "hands_mpjpe_mm": 15.0}
"""Issue 6's bars (4-8 views, 2-3 px noise): body MPJPE, body PA-MPJPE, hands after wrist alignment."""


def case_row(model, views: int, noise: float, args) -> dict:
    options = {"outlier_rate": 0.0, "hand_dropout": 0.0, "swap_view": None} if args.clean else {}
    sequence, _ = _common.synthetic_case(model, views=views, frames=args.frames, seed=args.seed, noise_px=noise,
                                         **options)
    start = time.perf_counter()
    result = smplx_jax.fit(model, sequence.cameras, sequence.keypoints)
    seconds = time.perf_counter() - start
    metrics = evaluate(result.joints, sequence.joints, fps=sequence.keypoints.fps)
    groups = metrics["groups"]
    hands = [groups["left_hand"], groups["right_hand"]]
    row = {
        "views": views, "noise_px": noise, "frames": args.frames,
        "mpjpe_mm": groups["body"]["mpjpe_mm"], "pa_mpjpe_mm": groups["body"]["pa_mpjpe_mm"],
        "hands_mpjpe_mm": float(np.mean([h["mpjpe_mm"] for h in hands])),
        "hands_pa_mpjpe_mm": float(np.mean([h["pa_mpjpe_mm"] for h in hands])),
        "face_mpjpe_mm": groups["face"]["mpjpe_mm"],
        "accel_mm_per_frame2": groups["body"]["accel_mm_per_frame2"],
        "reprojection_px": float(np.nanmedian(result.reprojection_error_px)),
        "fit_s": seconds, "groups": groups,
    }
    row["bars_met"] = all(row[k] <= v for k, v in QUALITY_BARS_MM.items())
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames and views, a 10-minute budget")
    parser.add_argument("--noise", type=float, nargs="+", help="pixel noise levels (default 0 2 5 10)")
    parser.add_argument("--views", type=int, nargs="+", help="camera counts (default 2 4 8, quick 2 4)")
    parser.add_argument("--frames", type=int, help="frames per sequence (default 100, quick 40)")
    parser.add_argument("--clean", action="store_true", help="no outliers, hand dropouts or swapped view")
    parser.add_argument("--budget-s", type=float, help="start no new case after this many seconds")
    parser.add_argument(_cache.FLAG, action="store_true", help=_cache.HELP)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "accuracy.json")
    args = parser.parse_args(argv)
    _common.fill_defaults(args, QUICK, FULL)

    if CACHE:
        _cache.enable()
    info = _common.machine_info()
    model = smplx_jax.load_model()
    dtype = str(np.dtype(model.dtype))
    corruption = "clean" if args.clean else "5% outliers, 1/3 hand dropout, one view swapped for 20 frames"
    print(f"accuracy: {dtype}; {args.frames} frames; {corruption}; {_common.describe_machine(info)}", flush=True)
    budget = _common.Budget(args.budget_s)
    rows, skipped = [], []
    for views in args.views:
        for noise in args.noise:
            if budget.exhausted():
                skipped.append({"views": views, "noise_px": noise})
                continue
            row = case_row(model, views, noise, args)
            rows.append(row)
            print(f"  {views} views, {noise:g} px: MPJPE {row['mpjpe_mm']:.1f} mm, PA {row['pa_mpjpe_mm']:.1f} mm, "
                  f"hands {row['hands_mpjpe_mm']:.1f} mm ({row['fit_s']:.0f} s)", flush=True)

    _common.finish(info)
    print()
    print(f"smplx_jax.fit accuracy, synthetic sequences of the bundled model, {args.frames} frames, {corruption}")
    print(_common.describe_machine(info))
    print(_common.format_table([{**r, "bars": "yes" if r["bars_met"] else "no"} for r in rows], [
        ("views", "views", "d"), ("noise px", "noise_px", "g"), ("MPJPE mm", "mpjpe_mm", ".1f"),
        ("PA-MPJPE mm", "pa_mpjpe_mm", ".1f"), ("hands mm", "hands_mpjpe_mm", ".1f"),
        ("hands PA mm", "hands_pa_mpjpe_mm", ".1f"), ("face mm", "face_mpjpe_mm", ".1f"),
        ("accel mm/f2", "accel_mm_per_frame2", ".2f"), ("reproj px", "reprojection_px", ".2f"),
        ("fit s", "fit_s", ".0f"), ("bars", "bars", "s")]))
    print("body: 55 joints, no alignment; hands: 21 joints per hand after wrist alignment, both hands averaged; "
          f"bars: MPJPE <= {QUALITY_BARS_MM['mpjpe_mm']:g}, PA <= {QUALITY_BARS_MM['pa_mpjpe_mm']:g}, hands <= "
          f"{QUALITY_BARS_MM['hands_mpjpe_mm']:g} mm (issue 6; set for 4-8 views at 2-3 px); fit s includes the "
          "compile on the first case of each camera count")
    if skipped:
        print(f"skipped after the {args.budget_s:g} s budget: {skipped}")
    result = {
        "benchmark": "fit accuracy", "machine": info, "dtype": dtype, "quick": args.quick,
        "problem": {"frames": args.frames, "views": args.views, "noise_px": args.noise, "seed": args.seed,
                    "corruption": corruption, "model": model.name},
        "quality_bars_mm": QUALITY_BARS_MM, "rows": rows, "skipped": skipped, "elapsed_s": budget.elapsed_s,
    }
    print(f"wrote {_common.write_json(result, args.out)} ({budget.elapsed_s:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
