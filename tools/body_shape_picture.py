"""Zero-pose bodies of fits side by side, front and side, with their stature and girths: what a fit's shape looks
like, without the pose.

    python tools/body_shape_picture.py DIR1/fit.npz [DIR2/fit.npz ...] --labels before now --out docs/real_body_shape.png

Each fit is drawn with the model it records (the bundled model of its gender, or ``--model PATH``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

WIDTH, HEIGHT, FOCAL_PX, DISTANCE_M = 360, 640, 900.0, 3.6


def draw(model, betas: np.ndarray, label: str) -> np.ndarray:
    """Front and side views (H, 2W, 3) of the zero-pose body with these betas."""
    from smplx_jax.model import body_measurements, shaped_rest
    from smplx_jax.viz import render_mesh

    vertices, _ = shaped_rest(model, betas)
    measured = body_measurements(model, betas)
    centre = 0.5 * (vertices.max(0) + vertices.min(0))
    K = np.array([[FOCAL_PX, 0, WIDTH / 2], [0, FOCAL_PX, HEIGHT / 2], [0, 0, 1]])
    views = []
    for yaw in (0.0, np.pi / 2):
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.diag([1.0, -1.0, -1.0]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # model +y up, facing +z
        t = -R @ centre + np.array([0.0, 0.0, DISTANCE_M])
        views.append(render_mesh(np.full((HEIGHT, WIDTH, 3), 255, np.uint8), vertices, np.asarray(model.faces), K,
                                 np.zeros(5), R, t))
    for row, text in enumerate((f"{label}: |beta| {np.linalg.norm(betas):.1f}",
                                f"stature {measured.stature_m:.2f} m",
                                f"chest {measured.chest_m:.2f}, waist {measured.waist_m:.2f}, hip {measured.hip_m:.2f} m")):
        cv2.putText(views[0], text, (8, 22 + 20 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate(views, 1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("fits", nargs="+", type=Path)
    parser.add_argument("--labels", nargs="*", default=None)
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    import smplx_jax
    from smplx_jax.io import load_fit

    labels = args.labels or [fit.parent.name for fit in args.fits]
    if len(labels) != len(args.fits):
        parser.error(f"--labels: {len(labels)} given, expected one per fit ({len(args.fits)})")
    tiles = []
    for fit, label in zip(args.fits, labels):
        fitted = load_fit(fit)
        gender = str(fitted.get("gender", "neutral"))
        model = smplx_jax.load_model(args.model, gender=gender) if args.model is None else smplx_jax.load_model(args.model)
        tiles.append(draw(model, np.asarray(fitted["params"]["betas"], np.float64).reshape(-1)[: model.num_betas],
                          label))
    cv2.imwrite(str(args.out), np.concatenate(tiles, 1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
