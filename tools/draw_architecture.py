"""Draw docs/architecture.png: the floors of smplx_jax (arrows = may import) and the data path of one fit.

    python tools/draw_architecture.py [--out docs/architecture.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

FLOORS = {  # name: (x, y, what it holds)
    "cli": (5.0, 6.0, "argument parsing, one load -> fit -> write pipeline, commands"),
    "detect": (1.2, 4.6, "MediaPipe Holistic over synchronized videos"),
    "io": (3.6, 4.6, "calibrations, keypoints, fits, exports"),
    "evaluation": (6.4, 4.6, "metrics, synthetic data, NumPy twin"),
    "viz": (8.8, 4.6, "render, drawing"),
    "fitting": (5.0, 3.2, "config, terms, stages, start, fit"),
    "landmarks": (2.4, 1.8, "Holistic layout, Keypoints, model <-> MediaPipe map"),
    "solvers": (7.6, 1.8, "sequence LM inside optimistix (imports nothing of ours)"),
    "cameras": (2.4, 0.5, "cameras, projection, undistortion, triangulation"),
    "model": (5.0, -0.8, "tables, rotations, params, loading, LBS, keypoints-only path"),
}
ARROWS = [("cli", f) for f in ("detect", "io", "evaluation", "viz", "fitting")] + [
    ("detect", "io"), ("detect", "landmarks"), ("io", "landmarks"), ("evaluation", "io"), ("viz", "landmarks"),
    ("fitting", "landmarks"), ("fitting", "solvers"), ("fitting", "cameras"), ("fitting", "model"),
    ("landmarks", "cameras"), ("landmarks", "model"), ("cameras", "model"),
]
PATH = [
    "keypoints (C, F, 553, 3) + cameras",
    "prepare: swap repair, triangulation,\nshape from bone lengths, placement (NumPy)",
    "stage 'start': Skeleton (mm, robust) + PosePrior\nfree: orient, transl, body pose",
    "stage 'joint': Reprojection (px, robust, all views)\n+ PosePrior + ShapePrior; free: + hands, jaw,\nexpression; shared: betas",
    "FitResult: params, joints, reprojection error,\nswaps, interpolated frames, FitStats",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "architecture.png")
    args = parser.parse_args()
    fig, (left, right) = plt.subplots(1, 2, figsize=(17, 7.5), gridspec_kw={"width_ratios": [1.55, 1]})
    for ax in (left, right):
        ax.set_axis_off()
    left.set_xlim(-0.4, 10.4)
    left.set_ylim(-1.6, 6.8)
    left.set_title("Floors of smplx_jax (an arrow: may import)", fontsize=14)
    width, height = 2.1, 0.8
    for name, (x, y, text) in FLOORS.items():
        colour = "#ffe9b3" if name in ("fitting", "solvers") else "#dbe9f6"
        left.add_patch(FancyBboxPatch((x - width / 2, y - height / 2), width, height, boxstyle="round,pad=0.05",
                                      fc=colour, ec="#445"))
        left.text(x, y + 0.12, name + "/", ha="center", va="center", fontsize=12, weight="bold")
        left.text(x, y - 0.2, text, ha="center", va="center", fontsize=6.5, wrap=True)
    for a, b in ARROWS:
        (xa, ya, _), (xb, yb, _) = FLOORS[a], FLOORS[b]
        left.add_patch(FancyArrowPatch((xa, ya - height / 2), (xb, yb + height / 2), arrowstyle="-|>",
                                       mutation_scale=12, color="#667", lw=1.0, shrinkA=2, shrinkB=2))
    right.set_xlim(0, 1)
    right.set_ylim(0, len(PATH))
    right.set_title("One fit", fontsize=14)
    for i, text in enumerate(PATH):
        y = len(PATH) - i - 0.5
        colour = "#ffe9b3" if "stage" in text else "#e8f1e0"
        right.add_patch(FancyBboxPatch((0.05, y - 0.36), 0.9, 0.72, boxstyle="round,pad=0.02", fc=colour, ec="#445"))
        right.text(0.5, y, text, ha="center", va="center", fontsize=9.5)
        if i:
            right.add_patch(FancyArrowPatch((0.5, y + 0.64), (0.5, y + 0.38), arrowstyle="-|>", mutation_scale=12,
                                            color="#667"))
    right.text(0.5, -0.05, "each stage: optimistix.least_squares(sequence residuals, SequenceLevenbergMarquardt)\n"
               "= stock Gauss-Newton loop + SequenceDescent (block-Jacobi + Schur PCG) + NielsenSearch",
               ha="center", va="top", fontsize=8.5)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
