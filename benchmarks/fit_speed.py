"""Fit speed: frames per second of ``smplx_jax.fit`` against views, frames and parts, beside baselines on the same data.

Each row fits a synthetic sequence of the bundled open model (``smplx_jax.evaluation.synthetic_sequence``: a ring
of cameras, 2.5 px noise, 5% gross outliers, hands missing in a third of the frames, one view swapped left/right for
20 frames) with the default :class:`smplx_jax.FitConfig` and the parts chosen. Three sweeps around a reference case
(``--ref-views`` views, ``--ref-frames`` frames, body + hands + face): views, frames (longer sequences run in the
fitter's overlapping windows) and parts. "first call" is the first ``fit`` of a shape (trace + compile + one run);
"steady" the median of ``--repeats`` later calls; compile = first - steady; frames/s = frames / steady. Memory: the
peak resident set size of the process sampled every 10 ms during the steady calls (``/proc/self/statm``), and the
process high-water mark ``ru_maxrss``; on an accelerator also the device's ``peak_bytes_in_use``.

Baselines, in the same run on the reference sequence (see ``benchmarks/baselines.py``): scipy least_squares per frame
with JAX Jacobians, Adam on the summed loss (SMPLify-X / EasyMocap style), optimistix's LevenbergMarquardt vmapped
per frame, and this project's LM on independent frames; each with the MPJPE it reached (55 joints, mm) and the
per-frame objective it reached (0.5 |r|^2 of the joint stage's frame function, as the solver counts it). Published
figures are printed as fixed rows.

``--compare REV`` times the reference case also with the code of commit REV, in the same run (``_compare.py``: a
temporary git worktree, two timing processes whose steady calls alternate), and prints both rows with the ratios
ours / REV. JAX's persistent compilation cache is off unless ``--cache`` is given (``_cache.py``), so that "first
call" is a cold compile; every table states the cache, the CPU and the 1-minute load average at start and end.

    python benchmarks/fit_speed.py [--quick] [--views 2 4 8 16] [--frames 100 1000 10000] [--parts body hands face]
                                   [--compare REV] [--cache] [--out benchmarks/results/fit_speed.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax and smplx_jax are imported: the persistent cache off unless --cache

import _common  # noqa: E402
import _compare  # noqa: E402
import baselines  # noqa: E402
import numpy as np  # noqa: E402

import smplx_jax  # noqa: E402
from smplx_jax.evaluation import pa_mpjpe  # noqa: E402

FULL = {"views": [2, 4, 8, 16], "frames": [100, 1000, 10000], "parts": ["body", "hands", "face"], "ref_views": 4,
        "ref_frames": 100, "repeats": 3, "scipy_frames": 20, "optimistix_frames": 4, "budget_s": None}
QUICK = {"views": [2, 4, 8], "frames": [30, 300], "parts": ["body", "hands", "face"], "ref_views": 4,
         "ref_frames": 30, "repeats": 1, "scipy_frames": 3, "optimistix_frames": 2, "budget_s": 480.0}
"""Defaults of the full run and of ``--quick``: 16 views and 10,000 frames dropped, 30-frame cases, 300 frames for the
windowed case, one steady call, and no fit row started after ``budget_s`` (the fitter currently runs at about 1
frame per second on a 2-core CPU, so a 100-frame grid cannot end in 10 minutes)."""
LONG_SEQUENCE_FRAMES = 1000
"""Rows at or above this many frames are timed once after the first call (their windows reuse compiled shapes)."""


def sweep_cases(args) -> list[dict]:
    """Unique (views, frames, parts) cases, reference first, each with the sweeps it belongs to."""
    cases: dict[tuple, dict] = {}

    def add(views, frames, parts, sweep):
        key = (views, frames, parts)
        config = {"landmark_offsets": False} if args.no_landmark_offsets else {}
        cases.setdefault(key, {"views": views, "frames": frames, "parts": parts, "sweeps": [],
                               "config": config})["sweeps"].append(sweep)

    add(args.ref_views, args.ref_frames, "face", "reference")
    for views in args.views:
        add(views, args.ref_frames, "face", "views")
    for parts in args.parts:
        add(args.ref_views, args.ref_frames, parts, "parts")
    for frames in sorted(args.frames):
        add(args.ref_views, frames, "face", "frames")
    return list(cases.values())


def fit_row(model, sequence, case: dict, repeats: int) -> tuple[dict, object]:
    """Time ``fit`` on one case: the first call, then ``repeats`` steady calls (``case["config"]`` may override
    FitConfig fields, e.g. the window)."""
    config = _common.fit_config(case["parts"], **case.get("config", {}))
    rss_before = _common._rss_bytes() / 2**20
    call = lambda: smplx_jax.fit(model, sequence.cameras, sequence.keypoints, config)  # noqa: E731
    start = time.perf_counter()
    first = call()
    first_s = time.perf_counter() - start
    with _common.MemorySampler() as memory:
        timing = _common.time_call(call, repeats - 1) if repeats > 1 else None
        if timing is None:  # one steady call
            start = time.perf_counter()
            result = call()
            steady = [time.perf_counter() - start]
        else:
            result = timing["result"]
            steady = [timing["first_s"], *timing["times"]]
    median = float(np.median(steady))
    n = 55
    stats = result.stats
    row = {
        **{k: case[k] for k in ("views", "frames", "parts", "sweeps")},
        "parts_label": _common.PART_LABELS[case["parts"]],
        "windows": stats.stage("joint").windows,
        "first_call_s": first_s, "steady_s": median, "steady_times_s": steady,
        "compile_s": max(first_s - median, 0.0), "fps": case["frames"] / median,
        "rss_before_mb": rss_before, "peak_rss_mb": memory.peak_rss_mb, "max_rss_mb": _common.max_rss_mb(),
        "device_peak_mb": memory.device_peak_mb,
        "mpjpe_mm": baselines.body_mpjpe_mm(result.joints, sequence.joints),
        "pa_mpjpe_mm": 1000.0 * pa_mpjpe(result.joints[:, :n], sequence.joints[:, :n]),
        "timings": stats.timings,
        "joint_initial_cost": stats.stage("joint").initial_cost, "joint_cost": stats.stage("joint").cost,
        "stages": [dataclasses.asdict(stage) for stage in stats.stages],
    }
    del first
    return row, result


def run_baselines(model, sequence, fit_result, args) -> tuple[list[dict], float]:
    """Baselines on the reference sequence, full parts, each with its MPJPE and the per-frame objective reached;
    also the fit's own mean per-frame objective (at its betas)."""
    problem = smplx_jax.prepare(model, sequence.cameras, sequence.keypoints, _common.fit_config("face"))
    num = problem.num_frames
    gt = sequence.joints
    every = np.arange(num)

    def spread(count):
        return np.unique(np.linspace(0, num - 1, min(count, num)).round().astype(int))

    ours_base = problem.layout.pack({k: np.asarray(getattr(fit_result.params, k)) for k, _ in problem.layout.fields},
                                    (num,))
    ours_cost = baselines.frame_costs(problem, ours_base, fit_result.betas,
                                      offsets=fit_result.landmark_offsets[problem.offset_landmarks])
    base = problem.base
    if args.baseline_start == "staged":
        base, staged_s = baselines.staged_start(problem)
        print(f"  staged start (the fitter's start stage, run_stage, first call): {staged_s:.1f} s", flush=True)
    start_cost = baselines.frame_costs(problem, base, problem.betas)
    start_mpjpe = baselines.body_mpjpe_mm(baselines.joints_of(problem, base, problem.betas), gt)

    rows = []

    def add(method, frames, out, note):
        joints = baselines.joints_of(problem, out["base"][frames], problem.betas)
        cost = baselines.frame_costs(problem, out["base"], problem.betas, frames)
        rows.append({
            "method": method, "frames": len(frames), "compile_s": out["compile_s"],
            "seconds_per_frame": out["seconds_per_frame"], "fps": 1.0 / out["seconds_per_frame"],
            "mpjpe_mm": baselines.body_mpjpe_mm(joints, gt[frames]),
            "fit_mpjpe_same_frames_mm": baselines.body_mpjpe_mm(fit_result.joints[frames], gt[frames]),
            "frame_cost": float(np.mean(cost)), "fit_frame_cost_same_frames": float(np.mean(ours_cost[frames])),
            "start_frame_cost": float(np.mean(start_cost[frames])), "start_mpjpe_mm": start_mpjpe, "note": note,
            **{k: v for k, v in out.items() if k not in ("x", "base", "compile_s", "seconds_per_frame")},
        })
        print(f"  {method}: {out['seconds_per_frame']:.3f} s/frame, MPJPE {rows[-1]['mpjpe_mm']:.1f} mm, "
              f"frame cost {rows[-1]['frame_cost']:.1f}", flush=True)

    print(f"baselines (reference sequence, full parts, betas fixed at the start, no temporal term, start "
          f"{args.baseline_start}):", flush=True)
    frames = spread(args.scipy_frames)
    add("scipy least_squares (lm), per frame", frames, baselines.scipy_least_squares(problem, frames, base),
        f"jit'd jacfwd Jacobian; tol {baselines.SCIPY_TOLERANCE:g}, max {baselines.SCIPY_MAX_EVALUATIONS} evaluations")
    add(f"Adam x{args.adam_iterations}, all frames", every,
        baselines.adam_fit(problem, every, base, iterations=args.adam_iterations),
        f"lr {baselines.ADAM_LEARNING_RATE:g}, summed objective, one lax.scan")
    frames = spread(args.optimistix_frames)
    add("optimistix LevenbergMarquardt, vmapped", frames, baselines.optimistix_lm(problem, frames, base),
        f"rtol=atol={baselines.OPTIMISTIX_TOLERANCE:g}, lx.Normal(lx.Cholesky()), max "
        f"{baselines.OPTIMISTIX_MAX_STEPS} steps")
    add("smplx_jax LM, independent frames, vmapped", frames, baselines.independent_lm(problem, frames, base),
        f"solve_sequence per frame, the joint stage's settings ({problem.stage('joint').iterations} iterations), "
        "no temporal term")
    return rows, float(np.mean(ours_cost))


def run_compare(args, info) -> dict | None:
    """``--compare REV``: the reference case with this checkout's code and REV's (``_compare.py``)."""
    fit_hands, fit_face = _common.PARTS["face"]
    print(f"compare with {args.compare} (reference case, {args.ref_views} views x {args.ref_frames} frames, "
          f"body+hands+face, {args.repeats} steady call(s) each):", flush=True)
    return _compare.compare(args.compare, views=args.ref_views, frames=args.ref_frames, fit_hands=fit_hands,
                            fit_face=fit_face, seed=args.seed, repeats=args.repeats, ours_commit=info["commit"],
                            cache_dir=info["compilation_cache"]["cache_dir"],
                            ours_args=("--no-landmark-offsets",) if args.no_landmark_offsets else (),
                            log=lambda text: print(text, flush=True))


def print_compare(comparison: dict, info: dict) -> None:
    rev = comparison["rev"]
    print(f"smplx_jax.fit, this checkout against {rev} ({comparison['rev_commit'][:12]}): reference case "
          f"{comparison['views']} views x {comparison['frames']} frames, body+hands+face, same synthetic case and "
          f"seed, two timing processes in the same run")
    print(_common.describe_machine(info))
    modified = " + uncommitted library changes" if info.get("library_modified") else ""
    modified += ", landmark offsets off" if comparison.get("ours_args") else ""
    rows = [{**r, "label": (f"ours ({(r['commit'] or '?')[:12]}{modified})" if r["code"] == "ours"
                            else f"{rev} ({r['commit'][:12]})")} for r in comparison["rows"]]
    print(_common.format_table(rows, [
        ("code", "label", "s"), ("first call s", "first_call_s", ".1f"), ("compile s", "compile_s", ".1f"),
        ("steady s", "steady_s", ".2f"), ("frames/s", "fps", ".2f"), ("MPJPE mm", "mpjpe_mm", ".1f"),
        ("smplx_jax imported from", "smplx_jax_file", "s")]))

    def ratio(value):
        return "-" if value is None else f"{value:.2f}"

    print(f"ratio ours / {rev}: steady {ratio(comparison['ratio_steady'])}, first call "
          f"{ratio(comparison['ratio_first_call'])} (below 1: ours is faster); {comparison['order']}; steady = "
          f"median of {comparison['repeats']} call(s) per side")
    if comparison["repeats"] < 3:
        print(f"note: {comparison['repeats']} steady call(s) per side: the steady ratio rests on single samples; "
              "use --repeats 3 or more for a median")
    if "in_process_reference" in comparison:
        own = comparison["in_process_reference"]
        print(f"for comparison, this process's reference row (same code as ours, timed before the two processes): "
              f"first call {own['first_call_s']:.1f} s, steady {own['steady_s']:.2f} s")
    if not comparison["same_case"]:
        print(f"warning: the synthetic case differs between the two versions (digests "
              f"{comparison['rows'][0]['case_sha256'][:12]} and {comparison['rows'][1]['case_sha256'][:12]}): "
              "synthetic_sequence changed, so the timings are of different data")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sweeps, fewer repeats, a 10-minute row budget")
    parser.add_argument("--views", type=int, nargs="+", help="views of the views sweep (default 2 4 8 16)")
    parser.add_argument("--frames", type=int, nargs="+", help="frames of the frames sweep (default 100 1000 10000)")
    parser.add_argument("--parts", nargs="+", choices=list(_common.PARTS), help="parts sweep (default all three)")
    parser.add_argument("--ref-views", type=int, help="views of the reference case (default 4)")
    parser.add_argument("--ref-frames", type=int, help="frames of the reference case (default 100)")
    parser.add_argument("--repeats", type=int, help="steady-state calls per row and per side of --compare (default 3, "
                        "quick 1)")
    parser.add_argument("--scipy-frames", type=int, help="frames the scipy baseline solves (default 20, quick 3)")
    parser.add_argument("--optimistix-frames", type=int, help="frames of the optimistix run (default 4, quick 2)")
    parser.add_argument("--adam-iterations", type=int, default=baselines.ADAM_ITERATIONS)
    parser.add_argument("--no-baselines", action="store_true")
    parser.add_argument("--no-landmark-offsets", action="store_true",
                        help="fit this checkout's rows (and ours in --compare) without the learnt landmark offsets "
                             "(FitConfig.landmark_offsets=False)")
    parser.add_argument("--baseline-start", choices=["staged", "base"], default="staged",
                        help="start of the baselines: the fitter's staged start (default) or problem.base (T-pose)")
    parser.add_argument("--budget-s", type=float, help="start no new fit row after this many seconds")
    parser.add_argument("--compare", metavar="REV",
                        help="also time the reference case with the code of commit REV (a temporary git worktree)")
    parser.add_argument(_cache.FLAG, action="store_true", help=_cache.HELP)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "fit_speed.json")
    args = parser.parse_args(argv)
    _common.fill_defaults(args, QUICK, FULL)
    if args.compare:
        _compare.resolve(args.compare)  # fail now, not after the sweeps

    if CACHE:
        _cache.enable()
    info = _common.machine_info()
    model = smplx_jax.load_model()
    dtype = str(np.dtype(model.dtype))
    print(f"fit speed: model {model.name} ({model.num_vertices} vertices, {model.num_betas} betas), {dtype}; "
          f"{_common.describe_machine(info)}", flush=True)
    budget = _common.Budget(args.budget_s)
    cases = sweep_cases(args)
    sequences: dict[tuple[int, int], object] = {}
    rows, skipped, reference = [], [], None
    for case in cases:
        if budget.exhausted():
            skipped.append(case)
            print(f"  skipped (budget {args.budget_s:g} s spent): {case}", flush=True)
            continue
        key = (case["views"], case["frames"])
        if key not in sequences:
            sequences.clear()
            gc.collect()
            sequences[key], generate_s = _common.synthetic_case(model, views=key[0], frames=key[1], seed=args.seed)
        sequence = sequences[key]
        repeats = args.repeats if case["frames"] < LONG_SEQUENCE_FRAMES else 1
        row, result = fit_row(model, sequence, case, repeats)
        rows.append(row)
        print(f"  {row['views']:2d} views {row['frames']:6d} frames {row['parts_label']:7s}: first call "
              f"{row['first_call_s']:7.1f} s, steady {row['steady_s']:7.2f} s, {row['fps']:7.2f} frames/s, "
              f"peak RSS {row['peak_rss_mb']:6.0f} MB, MPJPE {row['mpjpe_mm']:.1f} mm", flush=True)
        if "reference" in case["sweeps"]:
            reference = (sequence, result, row)

    baseline_rows, fit_frame_cost = [], None
    if not args.no_baselines and reference is not None:
        sequence, result, row = reference
        baseline_rows, fit_frame_cost = run_baselines(model, sequence, result, args)
        for b in baseline_rows:
            b["times_fit_time"] = b["seconds_per_frame"] / (row["steady_s"] / row["frames"])
    sequences.clear()
    reference_row = None if reference is None else reference[2]
    reference = None
    gc.collect()
    comparison = run_compare(args, info) if args.compare else None
    if comparison is not None and reference_row is not None:
        comparison["in_process_reference"] = {k: reference_row[k] for k in ("first_call_s", "steady_s",
                                                                             "steady_times_s")}
    _common.finish(info)

    # tables
    print()
    print(f"smplx_jax.fit, {dtype}, synthetic sequence of the bundled model (quality-bar corruptions); "
          f"reference {args.ref_views} views x {args.ref_frames} frames, body+hands+face"
          + (", landmark offsets off (--no-landmark-offsets)" if args.no_landmark_offsets else ""))
    print(_common.describe_machine(info))
    columns = [("sweep", "sweep", "s"), ("views", "views", "d"), ("frames", "frames", "d"),
               ("parts", "parts_label", "s"), ("windows", "windows", "d"), ("first call s", "first_call_s", ".1f"),
               ("compile s", "compile_s", ".1f"), ("steady s", "steady_s", ".2f"), ("frames/s", "fps", ".2f"),
               ("peak RSS MB", "peak_rss_mb", ".0f"), ("MPJPE mm", "mpjpe_mm", ".1f"),
               ("PA-MPJPE mm", "pa_mpjpe_mm", ".1f")]
    if any(r["device_peak_mb"] is not None for r in rows):
        columns.insert(-2, ("device peak MB", "device_peak_mb", ".0f"))
    table_rows = [{**r, "sweep": ",".join(r["sweeps"])} for r in rows]
    print(_common.format_table(table_rows, columns))
    print("first call = trace + compile + one run; compile = first call - steady; steady = median of "
          f"{args.repeats} call(s) (1 for >= {LONG_SEQUENCE_FRAMES} frames); peak RSS = process resident set "
          "size sampled during the steady calls")
    if skipped:
        print(f"skipped after the {args.budget_s:g} s budget: "
              + "; ".join(f"{c['views']} views {c['frames']} frames {c['parts']}" for c in skipped))
    if baseline_rows:
        print()
        ref_row = reference_row
        ours = {"method": "smplx_jax.fit (staged, temporal, betas)", "frames": ref_row["frames"],
                "compile_s": ref_row["compile_s"], "seconds_per_frame": ref_row["steady_s"] / ref_row["frames"],
                "fps": ref_row["fps"], "mpjpe_mm": ref_row["mpjpe_mm"], "fit_mpjpe_same_frames_mm": ref_row["mpjpe_mm"],
                "frame_cost": fit_frame_cost, "fit_frame_cost_same_frames": fit_frame_cost, "times_fit_time": 1.0}
        print(f"baselines on the reference sequence ({args.ref_views} views x {args.ref_frames} frames, full parts), "
              "same frame function, same start")
        print(_common.format_table([ours, *baseline_rows], [
            ("method", "method", "s"), ("frames", "frames", "d"), ("compile s", "compile_s", ".1f"),
            ("s/frame", "seconds_per_frame", ".3f"), ("frames/s", "fps", ".2f"),
            ("x fit time", "times_fit_time", ".1f"),
            ("MPJPE mm", "mpjpe_mm", ".1f"), ("fit MPJPE same frames", "fit_mpjpe_same_frames_mm", ".1f"),
            ("frame cost", "frame_cost", ".1f"), ("fit frame cost same frames", "fit_frame_cost_same_frames", ".1f")]))
        for b in baseline_rows:
            extra = {k: b[k] for k in ("evaluations", "steps", "success", "iterations") if k in b}
            print(f"  {b['method']}: {b['note']}; {extra}")
        print("frame cost = mean per-frame objective 0.5 |r|^2 of the joint stage's frame function, without the "
              "temporal term (data + priors, px^2), at the start betas for the baselines and at its own betas for "
              f"the fit; at the baselines' start ({args.baseline_start}): frame cost "
              f"{baseline_rows[0]['start_frame_cost']:.0f}, MPJPE {baseline_rows[0]['start_mpjpe_mm']:.1f} mm")
    if comparison is not None:
        print()
        print_compare(comparison, info)
    print()
    print("published reference points (not measured here):")
    print(_common.format_table(list(baselines.PUBLISHED), [
        ("method", "method", "s"), ("s/frame", "seconds_per_frame", ".0f"), ("source", "source", "s")]))

    result = {
        "benchmark": "fit speed", "machine": info, "dtype": dtype, "quick": args.quick,
        "model": {"name": model.name, "vertices": model.num_vertices, "betas": model.num_betas,
                  "expression": model.num_expression},
        "problem": {"reference_views": args.ref_views, "reference_frames": args.ref_frames, "views": args.views,
                    "frames": args.frames, "parts": args.parts, "seed": args.seed,
                    "window": smplx_jax.FitConfig().window, "iterations": smplx_jax.FitConfig().iterations,
                    "data": _common.SYNTHETIC_DATA},
        "memory": "peak_rss_mb: /proc/self/statm resident set size sampled every 10 ms during the steady calls; "
                  "max_rss_mb: resource.getrusage ru_maxrss (process high-water mark); device_peak_mb: "
                  "Device.memory_stats peak_bytes_in_use where available",
        "baseline_start": args.baseline_start, "rows": rows, "skipped": skipped, "baselines": baseline_rows,
        "fit_frame_cost": fit_frame_cost, "published": list(baselines.PUBLISHED), "compare": comparison,
        "elapsed_s": budget.elapsed_s,
    }
    print(f"wrote {_common.write_json(result, args.out)} ({budget.elapsed_s:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
