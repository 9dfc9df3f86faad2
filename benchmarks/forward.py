"""Benchmark of the SMPL-X forward pass: full mesh and keypoints-only, bodies per second at several batch sizes.

Runs on a synthetic model in the official layout (``tests/synthetic_model.py``, 400 components; 10 betas and 10
expression components used), float32. Compile time is measured apart from steady state (median of several
``block_until_ready`` runs). Where the ``body-models`` package's JAX backend is importable, its SMPL-X is timed in
the same run on the same file and our speed is printed as a ratio to it.

    python benchmarks/forward.py [--quick] [--batch 1 64 1024] [--out benchmarks/results/forward.json]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

import smplx_jax  # noqa: E402
import synthetic_model  # noqa: E402

NUM_KEYPOINT_VERTICES = 64
"""Extra vertices asked of the keypoints-only pass (besides the 127 joints), as a fitter's marker set might."""
POSE_SCALE = 0.3
"""Standard deviation (rad) of the random axis-angle components."""


def time_call(fn: Callable[[], Any], repeats: int) -> tuple[float, float]:
    """(seconds of the first call: trace + compile + one run, median seconds of ``repeats`` later calls)."""
    start = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return first, statistics.median(times)


def our_params(model, batch: int, rng: np.random.Generator) -> smplx_jax.BodyParams:
    zeros = smplx_jax.BodyParams.zeros(model, (batch,))
    return jax.tree_util.tree_map(
        lambda z: jnp.asarray(rng.normal(scale=POSE_SCALE, size=z.shape), dtype=jnp.float32), zeros
    )


def bench_ours(path: Path, batches: list[int], repeats: Callable[[int], int], vertex_ids: tuple[int, ...]):
    model = smplx_jax.load_model(path, num_betas=10, num_expression=10, dtype=jnp.float32)
    points_model = smplx_jax.select_points(model, vertex_ids)
    full = jax.jit(smplx_jax.forward)
    keypoints = jax.jit(smplx_jax.pose_points)
    rng = np.random.default_rng(0)
    rows = []
    for batch in batches:
        params = our_params(model, batch, rng)
        for kind, fn in (("full", lambda: full(model, params).vertices),
                         ("keypoints", lambda: keypoints(points_model, params).points)):  # fmt: skip
            first, median = time_call(fn, repeats(batch))
            rows.append({"impl": "smplx_jax", "path": kind, "batch": batch, "first_call_s": first, "median_s": median})
            print(f"  smplx_jax {kind:9s} batch {batch:5d}: first call {first:6.2f} s, median {median * 1e3:9.2f} ms",
                  flush=True)  # fmt: skip
    return rows, model, points_model


def load_body_models(path: Path):
    """body-models' JAX SMPL-X on the same file, or None (with the reason) where it cannot be imported."""
    try:
        from body_models.smplx.jax import SMPLX
    except Exception as error:  # noqa: BLE001 - any import failure means "not available here"
        return None, f"body-models JAX backend not importable: {error}"
    try:
        return SMPLX(model_path=path), None
    except Exception as error:  # noqa: BLE001
        return None, f"body-models could not load the synthetic file: {error}"


def bench_body_models(bm, batches, repeats, vertex_ids: np.ndarray):
    """Full mesh: ``forward_vertices``; keypoints: ``forward_skeleton`` (55 joint transforms) plus
    ``forward_vertices(vertex_indices=...)`` of the vertices our keypoints pass poses (extra joints, landmark
    triangles, chosen vertices)."""
    ids = tuple(int(i) for i in vertex_ids)

    def arguments(batch, rng):
        def r(*shape):
            return jnp.asarray(rng.normal(scale=POSE_SCALE, size=(batch, *shape)), dtype=jnp.float32)

        return dict(body_pose=r(21, 3), head_pose=r(3, 3), hand_pose=r(30, 3), pelvis_rotation=r(3),
                    shape=r(10), expression=r(10), global_translation=r(3))  # fmt: skip

    full = jax.jit(lambda m, a: m.forward_vertices(**a))
    keypoints = jax.jit(lambda m, a: (m.forward_skeleton(**a), m.forward_vertices(**a, vertex_indices=ids)))
    rng = np.random.default_rng(0)
    rows = []
    for batch in batches:
        args = arguments(batch, rng)
        for kind, fn in (("full", lambda: full(bm, args)), ("keypoints", lambda: keypoints(bm, args))):
            first, median = time_call(fn, repeats(batch))
            rows.append({"impl": "body-models", "path": kind, "batch": batch, "first_call_s": first, "median_s": median})
            print(f"  body-models {kind:9s} batch {batch:5d}: first call {first:6.2f} s, median {median * 1e3:9.2f} ms",
                  flush=True)  # fmt: skip
    return rows


def body_models_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("body-models")
    except Exception:  # noqa: BLE001
        return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a 2-core CPU finishes in ~2 minutes)")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024], help="batch sizes")
    parser.add_argument("--no-baseline", action="store_true", help="skip the body-models comparison")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "forward.json")
    args = parser.parse_args(argv)

    def repeats(batch: int) -> int:
        if args.quick:
            return 3 if batch >= 512 else 10
        return 5 if batch >= 512 else 30

    device = jax.devices()[0]
    device_name = f"{device.platform}: {device.device_kind}"
    print(f"SMPL-X forward benchmark: jax {jax.__version__}, device {device_name}, {os.cpu_count()} CPUs, float32")
    with tempfile.TemporaryDirectory() as folder:
        path = synthetic_model.write_synthetic_model(Path(folder) / "SMPLX_SYNTH400.npz", num_components=400)
        rng = np.random.default_rng(1)
        chosen = tuple(int(i) for i in rng.choice(synthetic_model.NUM_VERTICES, NUM_KEYPOINT_VERTICES, replace=False))
        print("smplx_jax:", flush=True)
        rows, model, points_model = bench_ours(path, args.batch, repeats, chosen)
        baseline_note = "skipped (--no-baseline)"
        if not args.no_baseline:
            bm, baseline_note = load_body_models(path)
            if bm is not None:
                needed = np.unique(np.concatenate([np.asarray(model.extra_vertex_ids),
                                                   np.asarray(model.lmk_vertex_ids).reshape(-1), chosen]))  # fmt: skip
                print(f"body-models {body_models_version()}:", flush=True)
                rows += bench_body_models(bm, args.batch, repeats, needed)
                baseline_note = f"body-models {body_models_version()} JAX backend, same file, same run"
    for row in rows:
        row["per_second"] = row["batch"] / row["median_s"]
    ours = {(r["path"], r["batch"]): r for r in rows if r["impl"] == "smplx_jax"}
    theirs = {(r["path"], r["batch"]): r for r in rows if r["impl"] == "body-models"}
    for key, row in ours.items():
        if key in theirs:
            row["ratio_to_body_models"] = row["per_second"] / theirs[key]["per_second"]

    header = f"{'impl':12s} {'path':10s} {'batch':>6s} {'first call s':>13s} {'median ms':>10s} {'bodies/s':>12s} {'ratio':>7s}"
    print()
    print(header)
    print("-" * len(header))
    for row in rows:
        ratio = f"{row['ratio_to_body_models']:6.2f}x" if "ratio_to_body_models" in row else ""
        print(f"{row['impl']:12s} {row['path']:10s} {row['batch']:6d} {row['first_call_s']:13.2f} "
              f"{row['median_s'] * 1e3:10.2f} {row['per_second']:12.1f} {ratio:>7s}")  # fmt: skip
    print(f"baseline: {baseline_note}")
    print("first call = trace + compile + one run; median over repeated calls with block_until_ready; "
          "bodies/s = batch / median")  # fmt: skip

    result = {
        "benchmark": "smplx forward",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "jax_version": jax.__version__,
        "device": device_name,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "dtype": "float32",
        "model": "synthetic SMPL-X, 10475 vertices, 400 components (10 betas + 10 expression used)",
        "keypoint_vertices": NUM_KEYPOINT_VERTICES,
        "quick": args.quick,
        "baseline": baseline_note,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
