"""Overlay speed of `smplx-jax render`: frames per second for four portrait 1080x1920 views, this checkout against an
older commit in the same run (the rasteriser and writer before issue 14), on the same inputs.

    python benchmarks/render_speed.py [--frames 60] [--compare REV] [--real DIR --videos V1 V2 V3 V4]

Inputs: by default a synthetic case made here (the bundled model moving, four ring cameras at 1080x1920 portrait,
textured H.264 videos, exact detections, a fit file holding the true parameters); with `--real DIR` a folder that
`smplx-jax run` wrote (fit.npz, calibration.json, keypoints.npz) and its videos.

Each variant is the `render` command in its own process (PYTHONPATH set to the tree it times: this checkout, or REV
checked out in a temporary git worktree). The figure is the rate the command itself reports for its frame loop
(reading, drawing, encoding; model loading and compilation excluded); the whole command's wall time is given too.
Variants: REV at its defaults (2x2 grid of 960-px views, one process, mp4v), this checkout at its defaults (the grid
nearest 16:9: one row of 480-px views; threads, H.264), this checkout with the old layout (`--columns 2`), and with
one drawing thread (`--workers 1`). Prints the CPU model and the load average; writes results/render_speed.json
(results/render_speed_real.json with `--real`).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import _common
from _compare import resolve, worktree

DEFAULT_BASELINE = "a552a87"
"""The last commit before the fast renderer (its render: per-triangle-box rasteriser, OpenCV mp4v, one process)."""
VIDEO_SIZE = (1080, 1920)
OLD_RATE = re.compile(r"render: (\d+)/(\d+) frames, ([0-9.]+) fps")
NEW_RATE = re.compile(r"render \[[#.]+\] (\d+)/(\d+) frames, ([0-9.]+) frames/s")


def make_synthetic(folder: Path, frames: int, fps: float = 30.0) -> tuple[Path, list[Path]]:
    """A fit folder like `smplx-jax run` writes, and four textured 1080x1920 H.264 videos; returns (folder, videos)."""
    import smplx_jax
    from smplx_jax.evaluation import ring_cameras, synthetic_sequence
    from smplx_jax.io import save_cameras, save_fit, save_keypoints
    from smplx_jax.viz import VideoWriter

    model = smplx_jax.load_model()
    cameras = ring_cameras(4, image_size=VIDEO_SIZE, distortion=True, seed=0, dtype=model.dtype)
    sequence = synthetic_sequence(model, cameras=cameras, num_frames=frames, fps=fps, swap_view=None, seed=0)
    params = {name: np.asarray(value, np.float32) for name, value in sequence.params.as_dict().items()}
    params["betas"] = params["betas"][0]
    save_cameras(cameras, folder / "calibration.json")
    save_keypoints(sequence.keypoints, folder / "keypoints.npz")
    save_fit(folder / "fit.npz", params=params, joints=sequence.joints,
             reprojection_error_px=np.full((frames, 4), 2.0), camera_names=cameras.names, fps=fps,
             model_name=model.name, model_sha256=model.sha256)
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (VIDEO_SIZE[1] // 8, VIDEO_SIZE[0] // 8, 3), np.uint8)
    import cv2

    background = cv2.resize(cv2.GaussianBlur(texture, (5, 5), 0), VIDEO_SIZE, interpolation=cv2.INTER_CUBIC)
    videos = []
    for view, name in enumerate(cameras.names):
        path = folder / f"{name}.mp4"
        with VideoWriter(path, fps) as writer:
            for frame in range(frames):
                writer.write(np.roll(background, 7 * frame + 101 * view, axis=1))
        videos.append(path)
    return folder, videos


def run_render(tree: Path, folder: Path, videos: list[Path], out: Path, extra: list[str]) -> dict:
    """One `render` command with smplx_jax imported from `tree`; its reported rate and its wall time."""
    command = [sys.executable, "-m", "smplx_jax.cli", "render", "--fit", str(folder / "fit.npz"),
               "--calib", str(folder / "calibration.json"), "--keypoints", str(folder / "keypoints.npz"),
               "--videos", *map(str, videos), "--out", str(out), *extra]
    began = time.perf_counter()
    done = subprocess.run(command, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True,
                          text=True)
    wall = time.perf_counter() - began
    if done.returncode != 0:
        raise RuntimeError(f"render in {tree} failed ({done.returncode}): {done.stderr[-3000:]}")
    matches = OLD_RATE.findall(done.stderr) or NEW_RATE.findall(done.stderr)
    if not matches:
        raise RuntimeError(f"render in {tree} printed no rate: {done.stderr[-2000:]}")
    done_frames, total, rate = matches[-1]
    import cv2

    capture = cv2.VideoCapture(str(out))
    size = (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    capture.release()
    from smplx_jax.viz import video_codec

    return {"frames": int(done_frames), "frames_per_s": float(rate), "wall_s": wall, "size": f"{size[0]}x{size[1]}",
            "codec": video_codec(out)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames of the synthetic case (default 60)")
    parser.add_argument("--compare", default=DEFAULT_BASELINE, metavar="REV",
                        help=f"the commit to compare with (default {DEFAULT_BASELINE}, before the fast renderer)")
    parser.add_argument("--real", type=Path, default=None, metavar="DIR",
                        help="a folder from `smplx-jax run` (fit.npz, calibration.json, keypoints.npz)")
    parser.add_argument("--videos", nargs="+", type=Path, default=None, help="with --real: its videos")
    args = parser.parse_args()
    info = _common.machine_info()
    commit = resolve(args.compare)
    rows = []
    with tempfile.TemporaryDirectory(prefix="smplx_jax_render_speed_") as scratch:
        scratch = Path(scratch)
        if args.real is not None:
            if not args.videos:
                raise SystemExit("--real needs --videos")
            folder, videos, case = args.real, [v.resolve() for v in args.videos], f"{args.real} (real)"
        else:
            (scratch / "case").mkdir()
            folder, videos = make_synthetic(scratch / "case", args.frames)
            case = f"synthetic, {args.frames} frames"
        folder = folder.resolve()
        with worktree(commit) as old:
            variants = [(f"{args.compare} (before), its defaults", old, []),
                        ("this checkout, defaults", _common.ROOT, []),
                        ("this checkout, --columns 2 (the old 2x2 layout)", _common.ROOT, ["--columns", "2"]),
                        ("this checkout, --workers 1", _common.ROOT, ["--workers", "1"])]
            for label, tree, extra in variants:
                result = run_render(tree, folder, videos, scratch / f"out{len(rows)}.mp4", extra)
                rows.append({"variant": label, **result})
                print(f"{label}: {result['frames_per_s']:.2f} frames/s", file=sys.stderr, flush=True)
    _common.finish(info)
    base = rows[0]["frames_per_s"]
    for row in rows:
        row["speedup"] = row["frames_per_s"] / base
    print(f"render speed, 4 views 1080x1920 portrait, {case}")
    print(_common.describe_machine(info))
    print(_common.format_table(rows, [("variant", "variant", "s"), ("frames/s", "frames_per_s", ".2f"),
                                      ("x before", "speedup", ".1f"), ("command wall s", "wall_s", ".1f"),
                                      ("video", "size", "s"), ("codec", "codec", "s")]))
    path = _common.write_json({"machine": info, "case": case, "compare": commit, "rows": rows},
                              _common.RESULTS / ("render_speed_real.json" if args.real else "render_speed.json"))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
