"""Fit speed on an accelerator: the fit-speed table at batch sizes that fill the device, in under 5 minutes.

One synthetic sequence of the bundled open model is generated once on the host (``max(--views)`` cameras in a ring,
``--generate-frames`` frames, the quality-bar corruptions) and played forwards and backwards in turn up to
``max(--frames)`` frames (continuous motion; generating 10,000 frames directly takes minutes of host time); smaller
cases take the first frames and evenly spaced views of it. For each (views, window, frames) case, ``smplx_jax.fit``
runs once to compile (the first call of a window size compiles; longer sequences reuse it, window by window; JAX's
persistent compilation cache is off unless ``--cache``, so that compile is cold) and once more for the steady state:
frames/s = frames / steady seconds. The window (``FitConfig.window``, frames solved at once) is the batch size that
fills the device: 256 is the library default, sized for a CPU; larger windows keep an accelerator busy. Cases run
in order; a case is skipped when the previous one predicts that it would end after ``--budget-s``, so the script
ends in under 5 minutes whatever the card. Memory: peak host RSS sampled during the
steady call and, where the device reports it, the device's ``peak_bytes_in_use`` (a process-wide high-water mark).

The table's fits use the library's default devices (every local device: on a node with k GPUs their windows are
already spread over them). The sharded case (``--sharded``, on by default where JAX sees more than one device): the longest case fitted with its
windows spread over every local device (``smplx_jax.fit(..., devices=None)``, one window per device at a time with
``jax.shard_map``) and on the first device alone, in the same run: steady seconds of both, the speed-up and the
largest joint difference (the issue's bar: 1e-5 m). On one device it is skipped (nothing to spread over); on CPU it
can be checked with ``XLA_FLAGS=--xla_force_host_platform_device_count=2 PJRT_NPROC=3``.

    python benchmarks/gpu.py                 # on a machine with an accelerator
    python benchmarks/gpu.py --quick         # small, slow, on CPU: checks that the script runs
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax and smplx_jax are imported: the persistent cache off unless --cache

import _common  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

import smplx_jax  # noqa: E402
from fit_speed import fit_row  # noqa: E402

FULL = {"views": [4, 16], "frames": [1000, 10000], "windows": [256, 2048], "budget_s": 270.0}
"""Accelerator defaults: 2 x 2 window x views compiles, 10,000 frames per fit at most; no case starts that is
predicted to end after 4.5 minutes."""
QUICK = {"views": [4], "frames": [40, 80], "windows": [40], "budget_s": 600.0}
"""CPU check: one compiled shape (window 40), a single-window and a three-window sequence."""


def _ping_pong(array: np.ndarray, frames: int, axis: int) -> np.ndarray:
    """``array`` along ``axis`` played forwards, backwards, forwards... until it has ``frames`` entries."""
    count = array.shape[axis]
    if frames <= count:
        return np.take(array, np.arange(frames), axis=axis)
    period = np.concatenate([np.arange(count), np.arange(count - 2, 0, -1)]) if count > 1 else np.zeros(1, int)
    return np.take(array, period[np.arange(frames) % len(period)], axis=axis)


class _Long:
    """A synthetic sequence extended to ``frames`` frames by :func:`_ping_pong` (keypoints and ground truth)."""

    def __init__(self, sequence, frames: int):
        import dataclasses

        self.cameras = sequence.cameras
        parts = {name: _ping_pong(array, frames, axis=1) for name, array in sequence.keypoints.parts().items()}
        self.keypoints = dataclasses.replace(sequence.keypoints, **parts)
        self.joints = _ping_pong(sequence.joints, frames, axis=0)


class _View:
    """A slice (first ``frames`` frames, the named views) of the big synthetic sequence, shaped like one."""

    def __init__(self, sequence, names: list[str], frames: int):
        self.cameras = sequence.cameras
        self.keypoints = sequence.keypoints.select_cameras(names).select_frames(0, frames)
        self.joints = sequence.joints[:frames]


def _predicted_s(rows: list[dict], frames: int, window: int) -> float:
    """Seconds a case should take (first call + steady call), from the last case run: its steady seconds per frame,
    plus its compile when this solve size (the window, or the whole sequence when shorter) is new. 0 before the first
    case."""
    if not rows:
        return 0.0
    last = rows[-1]
    per_frame = last["steady_s"] / last["frames"]
    size = min(frames, window)
    compile_s = 0.0 if any(min(r["frames"], r["window"]) == size for r in rows) else last["compile_s"]
    return 2.0 * frames * per_frame + compile_s


def sharded_rows(model, sequence, *, parts: str, window: int) -> list[dict]:
    """The sequence fitted on the first device and spread over all local devices: first and steady seconds of
    each, frames/s, the speed-up over one device and the largest joint difference between the two fits."""
    import time

    config = _common.fit_config(parts, window=window)
    rows, joints = [], []
    for devices in (jax.local_devices()[:1], None):
        call = lambda: smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config,  # noqa: E731
                                     devices=devices)
        start = time.perf_counter()
        call()
        first = time.perf_counter() - start
        start = time.perf_counter()
        result = call()
        steady = time.perf_counter() - start
        joints.append(result.joints)
        frames = result.num_frames
        rows.append({"devices": 1 if devices else len(jax.local_devices()), "frames": frames, "window": window,
                     "windows": result.stats.stage("joint").windows, "first_call_s": first, "steady_s": steady,
                     "fps": frames / steady})
    difference = float(np.abs(joints[0] - joints[1]).max())
    for row in rows:
        row["speedup"] = rows[0]["steady_s"] / row["steady_s"]
        row["max_joint_difference_m"] = difference
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="CPU-sized check (slow): 4 views, 40 and 80 frames")
    parser.add_argument("--views", type=int, nargs="+", help="camera counts (default 4 16)")
    parser.add_argument("--frames", type=int, nargs="+", help="frames per fit (default 1000 10000)")
    parser.add_argument("--windows", type=int, nargs="+", help="FitConfig.window values (default 256 2048)")
    parser.add_argument("--parts", choices=list(_common.PARTS), default="face", help="default: body+hands+face")
    parser.add_argument("--generate-frames", type=int, default=1000,
                        help="frames generated before the ping-pong extension (default 1000)")
    parser.add_argument("--budget-s", type=float, help="start no new case after this many seconds (default 240)")
    parser.add_argument("--sharded", action=argparse.BooleanOptionalAction, default=None,
                        help="also fit the longest case on all local devices vs one (default: where there are several)")
    parser.add_argument(_cache.FLAG, action="store_true", help=_cache.HELP)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "gpu.json")
    args = parser.parse_args(argv)
    _common.fill_defaults(args, QUICK, FULL)

    print("jax.devices():", jax.devices(), flush=True)
    if CACHE:
        _cache.enable()
    info = _common.machine_info()
    if jax.devices()[0].platform == "cpu" and not args.quick:
        print("warning: no accelerator; this is the CPU (use --quick here)", flush=True)
    model = smplx_jax.load_model()
    dtype = str(np.dtype(model.dtype))
    print(f"gpu fit speed, {dtype}: {_common.describe_machine(info)}", flush=True)
    budget = _common.Budget(args.budget_s)
    max_views, max_frames = max(args.views), max(args.frames)
    generated = min(args.generate_frames, max_frames)
    sequence, generate_s = _common.synthetic_case(model, views=max_views, frames=generated, seed=args.seed)
    sequence = _Long(sequence, max_frames)
    print(f"  generated {max_views} views x {generated} frames on the host in {generate_s:.1f} s, extended to "
          f"{max_frames}", flush=True)
    names = list(sequence.cameras.names)

    rows, skipped = [], []
    for window in args.windows:
        for views in args.views:
            chosen = [names[int(i)] for i in np.linspace(0, max_views, views, endpoint=False)]
            for frames in sorted(args.frames):
                case = {"views": views, "frames": frames, "parts": args.parts, "sweeps": ["gpu"],
                        "config": {"window": window}}
                predicted = _predicted_s(rows, frames, window)
                if budget.exhausted() or (args.budget_s is not None and budget.elapsed_s + predicted > args.budget_s):
                    skipped.append({k: case[k] for k in ("views", "frames")} | {"window": window})
                    print(f"  skipped (budget spent): {views} views, {frames} frames, window {window}", flush=True)
                    continue
                row, _ = fit_row(model, _View(sequence, chosen, frames), case, repeats=1)
                row["window"] = window
                rows.append(row)
                device_mb = "" if row["device_peak_mb"] is None else f", device peak {row['device_peak_mb']:.0f} MB"
                print(f"  {views:2d} views {frames:6d} frames window {window:5d}: first call {row['first_call_s']:.1f}"
                      f" s, steady {row['steady_s']:.2f} s, {row['fps']:.1f} frames/s{device_mb}", flush=True)

    sharded: list[dict] = []
    if args.sharded or (args.sharded is None and len(jax.local_devices()) > 1):
        if len(jax.local_devices()) < 2:
            print("  sharded case skipped: JAX sees one device (nothing to spread the windows over)", flush=True)
        else:
            window = min(args.windows)
            chosen = [names[int(i)] for i in np.linspace(0, max_views, max_views, endpoint=False)]
            sharded = sharded_rows(model, _View(sequence, chosen, max_frames), parts=args.parts, window=window)
            for row in sharded:
                print(f"  sharded case, {row['devices']} device(s): {row['frames']} frames window {window}: steady "
                      f"{row['steady_s']:.2f} s, {row['fps']:.1f} frames/s, max joint difference "
                      f"{row['max_joint_difference_m']:.1e} m", flush=True)

    _common.finish(info)
    print()
    print(f"smplx_jax.fit on {info['device']} ({', '.join(info['devices'])}), {dtype}, body+hands+face")
    print(_common.describe_machine(info))
    columns = [("views", "views", "d"), ("frames", "frames", "d"), ("window", "window", "d"),
               ("windows", "windows", "d"), ("first call s", "first_call_s", ".1f"), ("steady s", "steady_s", ".2f"),
               ("frames/s", "fps", ".1f"), ("peak RSS MB", "peak_rss_mb", ".0f"),
               ("device peak MB", "device_peak_mb", ".0f"), ("MPJPE mm", "mpjpe_mm", ".1f")]
    print(_common.format_table(rows, columns))
    print("first call = compile + one run (a window size already compiled is reused); steady = one more call; "
          "frames/s = frames / steady")
    if skipped:
        print(f"skipped after the {args.budget_s:g} s budget: {skipped}")
    if sharded:
        print()
        print(f"windows spread over {len(jax.local_devices())} devices vs one ({max_views} views, {max_frames} frames)")
        print(_common.format_table(sharded, [
            ("devices", "devices", "d"), ("windows", "windows", "d"), ("first call s", "first_call_s", ".1f"),
            ("steady s", "steady_s", ".2f"), ("frames/s", "fps", ".1f"), ("speed-up", "speedup", ".2f"),
            ("max |joint diff| m", "max_joint_difference_m", ".1e")]))
    result = {
        "benchmark": "fit speed, accelerator", "machine": info, "dtype": dtype, "quick": args.quick,
        "problem": {"views": args.views, "frames": args.frames, "windows": args.windows, "parts": args.parts,
                    "seed": args.seed, "generate_s": generate_s, "generated_frames": generated,
                    "data": _common.SYNTHETIC_DATA},
        "rows": rows, "skipped": skipped, "sharded": sharded, "elapsed_s": budget.elapsed_s,
    }
    print(f"wrote {_common.write_json(result, args.out)} ({budget.elapsed_s:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
