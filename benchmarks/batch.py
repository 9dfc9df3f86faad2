"""Batch throughput and windows across devices: sessions per hour, and a long fit on 1 vs 2 (forced host) devices.

1. **Sessions per hour.** ``--sessions`` synthetic keypoint sessions (``smplx_jax.evaluation.synthetic_sequence``,
   ``--views`` cameras x ``--frames`` frames each, a different seed per session; keypoints files, so no MediaPipe)
   go through ``smplx_jax.batch.run_batch`` with the command line's job (``smplx_jax.cli._batch.fit_session``:
   load, fit, write fit.npz / amass.npz / calibration.json), once through the local process pool and once through
   a local Ray instance, each with ``--workers`` workers (default one per core) and a fresh output folder. The wall
   time includes starting the workers (and Ray) and each worker's first compile (the persistent compilation cache is
   off unless ``--cache``): sessions/h = sessions / wall x 3600. "steady" is what the workers sustain once compiled:
   workers x 3600 / the median worker-side time of the sessions after each worker's first.
2. **Windows across devices.** One ``--long-frames`` sequence (``--long-views`` cameras; generated at
   ``--generate-frames`` and played forwards and backwards to length, as ``gpu.py`` does) fitted in a subprocess
   with ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` and ``PJRT_NPROC=3`` (so that two CPU devices may
   solve at once: see ``smplx_jax.fitting._sharded``), on the first device alone (``devices=[device 0]``: the
   single-device path) and spread over both: a first call of each (compile + run), then ``--repeats`` steady calls
   of each, alternating, so that both see the same load; frames/s = frames / median steady seconds, and the largest
   joint difference between the two fits.

On a shared CPU the two forced devices share the same cores, so item 2 measures the overhead and overlap of the
sharded path rather than a k-fold speed-up (which needs k real devices: ``gpu.py --sharded``).

    python benchmarks/batch.py [--sessions 6] [--views 2] [--frames 30] [--parts body] [--workers N]
                               [--long-frames 10000] [--long-views 4] [--long-window W] [--repeats 2]
                               [--skip-long | --skip-sessions]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax and smplx_jax are imported: the persistent cache off unless --cache

import _common  # noqa: E402

LONG_POOL_THREADS = 3
"""PJRT_NPROC of the long-fit subprocesses: more intra-op threads than forced devices (two)."""


# ---------------------------------------------------------------------------------------------------------------------
# Sessions per hour


def write_sessions(root: Path, *, count: int, views: int, frames: int) -> None:
    """``count`` keypoint sessions root/sNN/ (calibration/calibration.json + keypoints.npz)."""
    import smplx_jax
    from smplx_jax.evaluation import synthetic_sequence
    from smplx_jax.io import save_cameras, save_keypoints

    model = smplx_jax.load_model()
    for index in range(count):
        sequence = synthetic_sequence(model, num_cameras=views, num_frames=frames, seed=100 + index)
        folder = root / f"s{index:02d}"
        (folder / "calibration").mkdir(parents=True)
        save_cameras(sequence.cameras, folder / "calibration" / "calibration.json")
        save_keypoints(sequence.keypoints, folder / "keypoints.npz")


def batch_row(engine: str, root: Path, out: Path, *, parts: str, workers: int) -> dict:
    import functools

    from smplx_jax.batch import DONE, find_sessions, run_batch
    from smplx_jax.cli._batch import SessionOptions, fit_session

    sessions = find_sessions(root)
    options = SessionOptions(config=_common.fit_config(parts))
    start = time.perf_counter()
    records = run_batch(sessions, functools.partial(fit_session, options=options), out, engine=engine,
                        workers=workers, quiet=True)
    wall = time.perf_counter() - start
    done = [r for r in records.values() if r.status == DONE]
    by_worker: dict[str, list] = {}
    for record in sorted(done, key=lambda r: r.started or ""):
        by_worker.setdefault(record.worker or "", []).append(record.seconds["total_s"])
    later = [s for times in by_worker.values() for s in times[1:]]
    steady = workers * 3600.0 / statistics.median(later) if later else None
    return {"engine": engine, "sessions": len(sessions), "done": len(done), "workers": workers,
            "processes": len(by_worker), "wall_s": wall, "sessions_per_hour": len(done) / wall * 3600.0,
            "first_session_s": statistics.median(times[0] for times in by_worker.values()) if by_worker else None,
            "later_session_s": statistics.median(later) if later else None, "steady_sessions_per_hour": steady,
            "failed": [r.error for r in records.values() if r.status != DONE]}


# ---------------------------------------------------------------------------------------------------------------------
# Windows across devices


def long_fit_worker(args) -> int:
    """In a subprocess with two forced host devices: the long sequence fitted on the first device alone and spread
    over both, first calls, then ``--repeats`` steady calls of each, alternating; prints one JSON line."""
    import jax
    import numpy as np

    import smplx_jax
    from gpu import _Long

    model = smplx_jax.load_model()
    sequence, generate_s = _common.synthetic_case(model, views=args.long_views,
                                                  frames=min(args.generate_frames, args.long_frames), seed=args.seed)
    sequence = _Long(sequence, args.long_frames)
    config = _common.fit_config(args.parts, **({"window": args.long_window} if args.long_window else {}))
    cases = {1: jax.devices()[:1], len(jax.devices()): None}  # None: every local device

    def call(devices):
        start = time.perf_counter()
        result = smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config, devices=devices)
        return result, time.perf_counter() - start

    first = {count: call(devices)[1] for count, devices in cases.items()}
    steady: dict[int, list[float]] = {count: [] for count in cases}
    joints = {}
    for _ in range(args.repeats):
        for count, devices in cases.items():
            result, seconds = call(devices)
            steady[count].append(seconds)
            joints[count] = result.joints
    difference = float(np.abs(joints[1] - joints[max(cases)]).max())
    rows = []
    for count in cases:
        median = float(np.median(steady[count]))
        rows.append({"devices": count, "frames": args.long_frames, "views": args.long_views,
                     "windows": result.stats.stage("joint").windows, "generate_s": generate_s,
                     "first_call_s": first[count], "steady_s": median, "steady_times_s": steady[count],
                     "fps": args.long_frames / median, "speedup": float(np.median(steady[1])) / median,
                     "max_joint_difference_m": difference})
    print(json.dumps(rows))
    return 0


def long_rows(args) -> list[dict]:
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", PJRT_NPROC=str(LONG_POOL_THREADS))
    command = [sys.executable, __file__, "--long-worker", "--long-frames", str(args.long_frames), "--long-views",
               str(args.long_views), "--generate-frames", str(args.generate_frames), "--parts", args.parts,
               "--seed", str(args.seed), "--repeats", str(args.repeats), *([_cache.FLAG] if CACHE else []),
               *(["--long-window", str(args.long_window)] if args.long_window else [])]
    result = subprocess.run(command, env=env, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"the long fit failed:\n{result.stderr[-3000:]}")
    rows = json.loads(result.stdout.strip().splitlines()[-1])
    for row in rows:
        print(f"  {row['devices']} device(s): {row['frames']} frames x {row['views']} views, {row['windows']} "
              f"windows: first call {row['first_call_s']:.1f} s, steady {row['steady_s']:.1f} s, {row['fps']:.1f} "
              "frames/s", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=6, help="synthetic sessions (default 6)")
    parser.add_argument("--views", type=int, default=2, help="cameras per session (default 2)")
    parser.add_argument("--frames", type=int, default=30, help="frames per session (default 30)")
    parser.add_argument("--parts", choices=list(_common.PARTS), default="body", help="default: body")
    parser.add_argument("--workers", type=int, default=None, help="workers of each engine (default one per core)")
    parser.add_argument("--long-frames", type=int, default=10000, help="frames of the long fit (default 10000)")
    parser.add_argument("--long-views", type=int, default=4, help="cameras of the long fit (default 4)")
    parser.add_argument("--long-window", type=int, default=None,
                        help="FitConfig.window of the long fit (default the library's, 256)")
    parser.add_argument("--generate-frames", type=int, default=300,
                        help="frames generated for the long fit before the ping-pong extension (default 300)")
    parser.add_argument("--skip-sessions", action="store_true", help="only the long fit")
    parser.add_argument("--skip-long", action="store_true", help="only the sessions per hour")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(_cache.FLAG, action="store_true", help=_cache.HELP)
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "batch.json")
    parser.add_argument("--long-worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--repeats", type=int, default=2,
                        help="steady calls of each long fit, alternating between 1 and 2 devices (default 2)")
    args = parser.parse_args(argv)
    if args.long_worker:
        return long_fit_worker(args)

    from smplx_jax.batch import default_workers, ray_available

    if CACHE:
        _cache.enable()
    info = _common.machine_info()
    workers = args.workers or default_workers()
    print(f"batch benchmark: {_common.describe_machine(info)}", flush=True)
    session_rows: list[dict] = []
    if not args.skip_sessions:
        with tempfile.TemporaryDirectory() as folder:
            root = Path(folder) / "sessions"
            write_sessions(root, count=args.sessions, views=args.views, frames=args.frames)
            for engine in ("local", "ray"):
                if engine == "ray" and not ray_available():
                    print("  ray: not installed (pip install 'smplx-jax[cluster]'), skipped", flush=True)
                    continue
                row = batch_row(engine, root, Path(folder) / f"out_{engine}", parts=args.parts, workers=workers)
                session_rows.append(row)
                print(f"  {engine}: {row['done']}/{row['sessions']} sessions in {row['wall_s']:.1f} s = "
                      f"{row['sessions_per_hour']:.0f} sessions/h", flush=True)
    long = [] if args.skip_long else long_rows(args)

    _common.finish(info)
    print()
    print(f"smplx-jax batch: {args.sessions} sessions of {args.views} views x {args.frames} frames ({args.parts}), "
          f"{workers} workers")
    print(_common.describe_machine(info))
    if session_rows:
        print(_common.format_table(session_rows, [
            ("engine", "engine", "s"), ("sessions", "done", "d"), ("workers", "workers", "d"),
            ("wall s", "wall_s", ".1f"), ("sessions/h", "sessions_per_hour", ".0f"),
            ("first session s", "first_session_s", ".1f"), ("later session s", "later_session_s", ".1f"),
            ("steady sessions/h", "steady_sessions_per_hour", ".0f")]))
        print("wall: workers started, each compiling once, all sessions fitted and written; first/later session s: "
              "median worker-side seconds of each worker's first session (compiles) and of the others")
    if long:
        print()
        print(f"smplx_jax.fit, {long[0]['frames']} frames x {long[0]['views']} views ({args.parts}), windows over "
              f"forced host devices (PJRT_NPROC={LONG_POOL_THREADS})")
        print(_common.format_table(long, [
            ("devices", "devices", "d"), ("windows", "windows", "d"), ("first call s", "first_call_s", ".1f"),
            ("steady s", "steady_s", ".1f"), ("frames/s", "fps", ".1f"), ("speed-up", "speedup", ".2f"),
            ("max |joint diff| m", "max_joint_difference_m", ".1e")]))
    result = {"benchmark": "batch sessions per hour; windows across devices", "machine": info,
              "problem": {"sessions": args.sessions, "views": args.views, "frames": args.frames, "parts": args.parts,
                          "workers": workers, "long_frames": args.long_frames, "long_views": args.long_views,
                          "long_window": args.long_window, "repeats": args.repeats,
                          "generate_frames": args.generate_frames, "data": _common.SYNTHETIC_DATA},
              "sessions": session_rows, "long": long}
    print(f"wrote {_common.write_json(result, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
