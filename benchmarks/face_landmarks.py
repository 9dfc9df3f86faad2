"""Face landmarks: the cost of ``FitConfig.face_landmarks='all'`` (every mapped landmark of MediaPipe's 478) against
'ibug' (the 51 iBUG-68 correspondences), in time, memory and face accuracy, on the reference case of ``fit_speed.py``.

The synthetic reference case (``smplx_jax.evaluation.synthetic_sequence``, ``--views`` x ``--frames``, body + hands +
face, the quality-bar corruptions, seed ``--seed``) is fitted with each setting; everything else is the default
:class:`smplx_jax.FitConfig`.

- first call: trace + compile + one run, each setting in a fresh process of its own (this script with ``--child``),
  one after the other, so that neither reuses the other's compiled programs; the persistent compilation cache is
  off unless ``--cache``. The same child gives the process's peak resident set size (``ru_maxrss``) after its first
  call and one more call: each setting's memory without the other's.
- steady: in this process, both settings compiled, then ``--repeats`` calls of each, alternating (ibug, all, ibug,
  ...), so that a change of load on a shared machine hits both; the median per setting, and the ratio all / ibug.
- accuracy (``smplx_jax.evaluation``): body MPJPE (55 joints), face MPJPE and PA-MPJPE (the model's 51 iBUG face
  landmarks, joints 76..126, world coordinates), face vertex error (mean distance over the 943 face-mesh vertices that
  MediaPipe's 478 landmarks lie on), the 478 landmarks' 3-D error, and hands MPJPE (wrist-aligned). The fitted
  vertices come from the independent NumPy forward pass (``keypoints_np`` / ``pose_np``), as the ground truth does.
- real detections (``--data``, the shared Pose2Sim sequence, cached detections as ``heldout.py``): steady time of each
  setting and the face reprojection error in the view-frames where MediaPipe found a face; that sequence's faces are
  pixelated, so MediaPipe finds few (printed) and no held-out face measure exists.

    python benchmarks/face_landmarks.py [--views 4] [--frames 100] [--repeats 5] [--no-real] [--cache]
                                        [--out benchmarks/results/face_landmarks.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax and smplx_jax are imported: the persistent cache off unless --cache

import _common  # noqa: E402
import numpy as np  # noqa: E402

import smplx_jax  # noqa: E402
from smplx_jax.cameras import project_np  # noqa: E402
from smplx_jax.evaluation import evaluate, keypoints_np  # noqa: E402
from smplx_jax.evaluation._numpy_forward import pose_np  # noqa: E402
from smplx_jax.landmarks import KIND_NONE, MEDIAPIPE_FOR_IBUG_17_67, PART_SLICES, keypoint_map  # noqa: E402
from smplx_jax.model import FIELDS  # noqa: E402

SETTINGS = ("ibug", "all")
"""The values of ``FitConfig.face_landmarks`` compared; the first is the baseline of the ratios."""
MARK = "@@ "
"""Prefix of the child's answer line on stdout."""
DEFAULT_DATA = _common.ROOT.parent / "shared" / "data" / "pose2sim_demo"
REAL_CACHE = _common.RESULTS / "heldout"
"""Where ``heldout.py`` caches the shared sequence's detections (reused here)."""


def face_config(setting: str):
    """The default FitConfig, body + hands + face, with ``face_landmarks=setting``."""
    return _common.fit_config("face", face_landmarks=setting)


def params_dict(params) -> dict[str, np.ndarray]:
    """BodyParams (leading F axis) as the float64 dict the NumPy forward pass takes."""
    return {k: np.asarray(getattr(params, k), np.float64) for k in FIELDS}


def face_vertex_ids(model) -> np.ndarray:
    """The vertices MediaPipe's 478 face landmarks lie on (corners of their triangles), sorted."""
    table = keypoint_map(model)
    return np.unique(table.vertices[PART_SLICES["face"]])


def mapped_face_landmarks(model, setting: str) -> int:
    """How many face landmarks the setting fits: those of its list that the model's map places."""
    face_kind = keypoint_map(model).kind[PART_SLICES["face"]]
    chosen = list(MEDIAPIPE_FOR_IBUG_17_67) if setting == "ibug" else slice(None)
    return int((face_kind[chosen] != KIND_NONE).sum())


def accuracy(model, sequence, result) -> dict[str, float]:
    """Body, hands and face errors of a fit of a synthetic sequence against its ground truth, mm."""
    groups = evaluate(result.joints, sequence.joints)["groups"]
    fitted, truth = params_dict(result.params), params_dict(sequence.params)
    ids = face_vertex_ids(model)
    fit_vertices, gt_vertices = pose_np(model, fitted, ids)[1], pose_np(model, truth, ids)[1]
    face = PART_SLICES["face"]
    fit_landmarks = keypoints_np(model, fitted)[1][:, face]
    gt_landmarks = sequence.mediapipe_3d["face"]
    return {
        "body_mpjpe_mm": groups["body"]["mpjpe_mm"], "body_pa_mpjpe_mm": groups["body"]["pa_mpjpe_mm"],
        "hands_mpjpe_mm": float(np.mean([groups[h]["mpjpe_mm"] for h in ("left_hand", "right_hand")])),
        "face_mpjpe_mm": groups["face"]["mpjpe_mm"], "face_pa_mpjpe_mm": groups["face"]["pa_mpjpe_mm"],
        "face_vertex_mm": 1000.0 * float(np.linalg.norm(fit_vertices - gt_vertices, axis=-1).mean()),
        "face_478_mm": 1000.0 * float(np.nanmean(np.linalg.norm(fit_landmarks - gt_landmarks, axis=-1))),
        "face_vertices": int(ids.size),
    }


def face_reprojection(model, cameras, keypoints, result) -> dict:
    """Mean pixel error of the fitted face (all 478 landmarks, and the 51 iBUG ones) in the view-frames where the
    detector found a face; the count of those view-frames."""
    landmarks = keypoints_np(model, params_dict(result.params))[1][:, PART_SLICES["face"]]  # (F, 478, 3)
    pixels, _ = project_np(cameras, landmarks)  # (F, C, 478, 2)
    pixels = np.moveaxis(pixels, 1, 0)  # (C, F, 478, 2)
    detected = np.asarray(keypoints.face, np.float64)
    seen = detected[..., 2] > 0  # (C, F, 478)
    error = np.linalg.norm(pixels - detected[..., :2], axis=-1)
    with_face = seen.any(-1)
    ibug = np.zeros(seen.shape[-1], bool)
    ibug[list(MEDIAPIPE_FOR_IBUG_17_67)] = True
    return {
        "view_frames_with_face": int(with_face.sum()), "view_frames": int(with_face.size),
        "per_view_frames_with_face": dict(zip(keypoints.camera_names, with_face.sum(1).tolist())),
        "face_px": float(error[seen].mean()) if seen.any() else None,
        "face_ibug_px": float(error[seen & ibug].mean()) if (seen & ibug).any() else None,
    }


def timed(call):
    """``(result, wall seconds, CPU seconds)`` of one call; CPU = this process's user + system time over all its
    threads, which other work on a shared machine inflates far less than the wall time."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = call()
    return result, time.perf_counter() - wall, time.process_time() - cpu


# --------------------------------------------------------------------------------------------------------------------
# Child: the first call of one setting in a fresh process


def run_child(args) -> int:
    model = smplx_jax.load_model()
    sequence, _ = _common.synthetic_case(model, views=args.views, frames=args.frames, seed=args.seed)
    config = face_config(args.child)
    call = lambda: smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config)  # noqa: E731
    first_s, first_cpu_s = timed(call)[1:]
    second_s, second_cpu_s = timed(call)[1:]
    print(MARK + json.dumps({"setting": args.child, "first_call_s": first_s, "first_call_cpu_s": first_cpu_s,
                             "second_call_s": second_s, "second_call_cpu_s": second_cpu_s,
                             "max_rss_mb": _common.max_rss_mb()}), flush=True)
    return 0


def first_calls(args) -> dict[str, dict]:
    """Each setting's first call and peak RSS, each in a fresh child process, one after the other."""
    out = {}
    for setting in SETTINGS:
        command = [sys.executable, str(Path(__file__).resolve()), "--child", setting, "--views", str(args.views),
                   "--frames", str(args.frames), "--seed", str(args.seed)] + ([_cache.FLAG] if CACHE else [])
        done = subprocess.run(command, capture_output=True, text=True, env=os.environ.copy())
        lines = [line for line in done.stdout.splitlines() if line.startswith(MARK)]
        if done.returncode != 0 or not lines:
            raise RuntimeError(f"child for face_landmarks={setting!r} failed (exit {done.returncode}):\n"
                               f"{done.stderr[-3000:]}")
        out[setting] = json.loads(lines[-1][len(MARK):])
        print(f"  {setting}: first call {out[setting]['first_call_s']:.1f} s (fresh process), peak RSS "
              f"{out[setting]['max_rss_mb']:.0f} MB", flush=True)
    return out


# --------------------------------------------------------------------------------------------------------------------
# Steady state, alternating in this process


def alternate(model, cameras, keypoints, repeats: int) -> tuple[dict[str, dict], dict]:
    """One warm-up call per setting, then ``repeats`` rounds of one call of each, alternating; each call's time and
    the resident-set peak sampled during it. Returns the per-setting timings and the last result of each."""
    calls = {s: (lambda c=face_config(s): smplx_jax.fit(model, cameras, keypoints, c)) for s in SETTINGS}
    timings = {s: {"warm_up_s": None, "times_s": [], "cpu_times_s": [], "peak_rss_mb": 0.0} for s in SETTINGS}
    results = {}
    for setting, call in calls.items():
        results[setting], timings[setting]["warm_up_s"], _ = timed(call)
    for _ in range(repeats):
        for setting, call in calls.items():
            with _common.MemorySampler() as memory:
                results[setting], wall, cpu = timed(call)
            timings[setting]["times_s"].append(wall)
            timings[setting]["cpu_times_s"].append(cpu)
            timings[setting]["peak_rss_mb"] = max(timings[setting]["peak_rss_mb"], memory.peak_rss_mb)
    for t in timings.values():
        t["steady_s"] = statistics.median(t["times_s"])
        t["steady_cpu_s"] = statistics.median(t["cpu_times_s"])
    return timings, results


def real_case(model, args) -> dict | None:
    """Both settings on the shared real sequence: steady time and the face reprojection error where a face was
    found."""
    if not args.data.is_dir():
        print(f"  real: {args.data} not found, skipped", flush=True)
        return None
    keypoints, cameras = _common.real_sequence(args.data, REAL_CACHE, model.dtype)
    timings, results = alternate(model, cameras, keypoints, args.real_repeats)
    rows = {s: {**{k: timings[s][k] for k in ("warm_up_s", "times_s", "steady_s", "cpu_times_s", "steady_cpu_s")},
                **face_reprojection(model, cameras, keypoints, results[s]),
                "robust_body_px": float(np.nanmedian(results[s].robust_error_px))} for s in SETTINGS}
    return {"data": str(args.data), "views": len(keypoints.camera_names), "frames": keypoints.num_frames,
            "rows": rows, "ratio_steady": rows["all"]["steady_s"] / rows["ibug"]["steady_s"],
            "ratio_steady_cpu": rows["all"]["steady_cpu_s"] / rows["ibug"]["steady_cpu_s"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=4, help="views of the synthetic case (default 4)")
    parser.add_argument("--frames", type=int, default=100, help="frames of the synthetic case (default 100)")
    parser.add_argument("--repeats", type=int, default=5, help="alternating steady calls per setting (default 5)")
    parser.add_argument("--real-repeats", type=int, default=3, help="the same on the real sequence (default 3)")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="the shared Pose2Sim sequence")
    parser.add_argument("--no-real", action="store_true", help="skip the real sequence")
    parser.add_argument("--no-first-call", action="store_true", help="skip the fresh-process first calls")
    parser.add_argument("--child", choices=SETTINGS, help=argparse.SUPPRESS)
    parser.add_argument(_cache.FLAG, action="store_true", help=_cache.HELP)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "face_landmarks.json")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.real_repeats < 1:
        parser.error(f"--repeats {args.repeats}, --real-repeats {args.real_repeats}: expected at least 1")
    if CACHE:
        _cache.enable()
    if args.child:
        return run_child(args)

    info = _common.machine_info()
    model = smplx_jax.load_model()
    dtype = str(np.dtype(model.dtype))
    print(f"face landmarks 'ibug' against 'all': model {model.name}, {dtype}; {args.views} views x {args.frames} "
          f"frames, body + hands + face; {_common.describe_machine(info)}", flush=True)
    start = time.perf_counter()
    first = None if args.no_first_call else first_calls(args)
    sequence, _ = _common.synthetic_case(model, views=args.views, frames=args.frames, seed=args.seed)
    timings, results = alternate(model, sequence.cameras, sequence.keypoints, args.repeats)
    rows = []
    for setting in SETTINGS:
        t = timings[setting]
        rows.append({"setting": setting, "fitted_face_landmarks": mapped_face_landmarks(model, setting),
                     "first_call_s": None if first is None else first[setting]["first_call_s"],
                     "first_call_cpu_s": None if first is None else first[setting]["first_call_cpu_s"],
                     "child_max_rss_mb": None if first is None else first[setting]["max_rss_mb"],
                     "steady_s": t["steady_s"], "steady_times_s": t["times_s"], "warm_up_s": t["warm_up_s"],
                     "steady_cpu_s": t["steady_cpu_s"], "steady_cpu_times_s": t["cpu_times_s"],
                     "fps": args.frames / t["steady_s"], "sampled_peak_rss_mb": t["peak_rss_mb"],
                     **accuracy(model, sequence, results[setting])})
        print(f"  {setting}: steady {t['steady_s']:.2f} s ({', '.join(f'{x:.2f}' for x in t['times_s'])}), CPU "
              f"{t['steady_cpu_s']:.2f} s ({', '.join(f'{x:.2f}' for x in t['cpu_times_s'])})", flush=True)
    real = None if args.no_real else real_case(model, args)
    _common.finish(info)

    base, other = rows
    ratios = {"steady": other["steady_s"] / base["steady_s"],
              "steady_cpu": other["steady_cpu_s"] / base["steady_cpu_s"],
              "steady_pairs": [a / b for a, b in zip(other["steady_times_s"], base["steady_times_s"])],
              "steady_cpu_pairs": [a / b for a, b in zip(other["steady_cpu_times_s"], base["steady_cpu_times_s"])],
              "first_call": None if first is None else other["first_call_s"] / base["first_call_s"],
              "first_call_cpu": None if first is None else other["first_call_cpu_s"] / base["first_call_cpu_s"],
              "peak_rss": None if first is None else other["child_max_rss_mb"] / base["child_max_rss_mb"]}
    print()
    print(f"smplx_jax.fit, FitConfig.face_landmarks 'ibug' against 'all': synthetic reference case, {args.views} views "
          f"x {args.frames} frames, body + hands + face, {dtype}, seed {args.seed}")
    print(_common.describe_machine(info))
    if info.get("library_modified"):
        print("note: the library had uncommitted changes when this ran")
    print(_common.format_table(rows, [
        ("face_landmarks", "setting", "s"), ("face points", "fitted_face_landmarks", "d"),
        ("first call s", "first_call_s", ".1f"), ("first call CPU s", "first_call_cpu_s", ".1f"),
        ("steady s", "steady_s", ".2f"), ("steady CPU s", "steady_cpu_s", ".2f"), ("frames/s", "fps", ".1f"),
        ("peak RSS MB", "child_max_rss_mb", ".0f"), ("body MPJPE mm", "body_mpjpe_mm", ".2f"),
        ("hands mm", "hands_mpjpe_mm", ".2f"), ("face MPJPE mm", "face_mpjpe_mm", ".2f"),
        ("face PA mm", "face_pa_mpjpe_mm", ".2f"), ("face vertex mm", "face_vertex_mm", ".2f"),
        ("478 lmk mm", "face_478_mm", ".2f")]))

    def fmt(value):
        return "-" if value is None else f"{value:.2f}"

    pairs = ", ".join(f"{x:.2f}" for x in ratios["steady_cpu_pairs"])
    print(f"ratio all / ibug: steady {fmt(ratios['steady'])} (CPU time {fmt(ratios['steady_cpu'])}; per alternating "
          f"pair, CPU: {pairs}), first call {fmt(ratios['first_call'])} (CPU time {fmt(ratios['first_call_cpu'])}), "
          f"peak RSS {fmt(ratios['peak_rss'])}")
    print(f"first call = trace + compile + one run in a fresh process per setting; peak RSS = that process's ru_maxrss "
          f"after two calls; steady = median of {args.repeats} calls per setting, alternating in one process; CPU = "
          "the process's user + system time over all threads (less inflated than the wall time by other work); face "
          f"MPJPE over the model's 51 iBUG landmarks, face vertex error over the {base['face_vertices']} vertices "
          "under MediaPipe's face mesh, 478 lmk = the 478 mapped landmarks (3-D)")
    if real is not None:
        r = real["rows"]
        print()
        print(f"real detections ({Path(real['data']).name}, {real['views']} views x {real['frames']} frames): a face "
              f"was detected in {r['ibug']['view_frames_with_face']} of {r['ibug']['view_frames']} view-frames "
              f"({r['ibug']['per_view_frames_with_face']}; the faces are pixelated)")
        print(_common.format_table([{"setting": s, **r[s]} for s in SETTINGS], [
            ("face_landmarks", "setting", "s"), ("steady s", "steady_s", ".2f"),
            ("steady CPU s", "steady_cpu_s", ".2f"),
            ("face px (478)", "face_px", ".2f"), ("face px (51 iBUG)", "face_ibug_px", ".2f"),
            ("body robust px", "robust_body_px", ".2f")]))
        print(f"ratio all / ibug: steady {real['ratio_steady']:.2f} (CPU time {real['ratio_steady_cpu']:.2f}; median "
              f"of {args.real_repeats} alternating calls); "
              "face px = mean reprojection error of the fitted face in the view-frames with a face (fitted data, "
              "not held out: only one view sees it)")
    result = {"benchmark": "face landmarks", "machine": info, "dtype": dtype,
              "problem": {"views": args.views, "frames": args.frames, "parts": "body+hands+face", "seed": args.seed,
                          "data": _common.SYNTHETIC_DATA, "repeats": args.repeats},
              "rows": rows, "ratios_all_over_ibug": ratios, "first_calls": first, "real": real,
              "elapsed_s": time.perf_counter() - start}
    print(f"wrote {_common.write_json(result, args.out)} ({result['elapsed_s']:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
