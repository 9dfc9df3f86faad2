"""`smplx-jax batch ROOT --out OUT`: every session under ROOT detected, fitted and exported, with a manifest.

Sessions and the manifest are ``smplx_jax.batch``'s (layout: docs/formats.md, "Batch folders"); what one session
does is :func:`fit_session`, the same steps as `fit` and `run` (``_pipeline.load_inputs``, ``_run.detect_cached``,
``_pipeline.fit_and_write``), called as functions in the worker.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import time
from pathlib import Path
from typing import Any

HELP = ("Fit many sessions: each folder under ROOT with a calibration and videos or keypoints.npz -> OUT/<session>/ "
        "(fit.npz, amass.npz, exports) and OUT/manifest.jsonl; on Ray (a local instance or a cluster) or a local "
        "process pool; a rerun skips what is done.")

BATCH_FAILED_EXIT_CODE = 1
"""Exit code when a session of the batch is failed in the manifest (2 is bad input, 3 an unusable fit)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from smplx_jax.batch import ENGINES
    from smplx_jax.cli._fit import add_fit_options

    parser.add_argument("root", type=Path, metavar="ROOT", help="folder of sessions (found at any depth)")
    parser.add_argument("--out", required=True, type=Path, help="output folder: OUT/<session>/, OUT/manifest.jsonl")
    parser.add_argument("--only", action="append", default=None, metavar="PATTERNS",
                        help="run only sessions whose name matches one of these comma-separated shell patterns "
                             "(lab1/*, s0?); may be repeated")
    parser.add_argument("--retry-failed", action="store_true", help="run again the sessions that failed before")
    parser.add_argument("--engine", choices=ENGINES, default="auto",
                        help="ray, local (a process pool), or auto: Ray where it is installed (default)")
    parser.add_argument("--address", default=None, metavar="ADDRESS",
                        help="an existing Ray cluster: ray://host:port or auto (default: start a local instance)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="sessions at once on this machine (default one per core)")
    parser.add_argument("--cpus-per-session", type=float, default=1.0, metavar="N",
                        help="CPU cores a session's Ray task asks for (default 1)")
    parser.add_argument("--gpus-per-session", type=float, default=0.0, metavar="N",
                        help="GPUs a session's Ray task asks for (default 0)")
    parser.add_argument("--cache-dir", type=Path, default=None, metavar="DIR",
                        help="JAX compilation cache shared by the workers (default $SMPLX_JAX_CACHE or each "
                             "worker's ~/.cache/smplx-jax/jax); on a cluster, a folder on shared storage")
    parser.add_argument("--by-order", action="store_true",
                        help="pair keypoint or video cameras with calibration cameras by position, not by name")
    parser.add_argument("--bvh", action="store_true", help="also export OUT/<session>/fit.bvh")
    parser.add_argument("--trc", action="store_true", help="also export OUT/<session>/fit.trc (the 55 joints)")
    add_fit_options(parser)


@dataclasses.dataclass(frozen=True)
class SessionOptions:
    """What every session of a batch is fitted and exported with (sent to the workers)."""

    config: Any
    """FitConfig."""
    model: str | None = None
    gender: str | None = None
    """--gender (None: the bundled neutral model, or the --model file's own)."""
    by_order: bool = False
    glb: bool = False
    bvh: bool = False
    trc: bool = False
    landmarks_from: Path | None = None


@functools.cache
def _model(path: str | None, gender: str | None = None):
    """The body model, loaded once per worker process."""
    import smplx_jax

    return smplx_jax.load_model(path, gender=gender)


def fit_session(session, folder: Path, *, options: SessionOptions) -> dict:
    """Detect (a videos session), fit and export one session into ``folder``; ``{"quality", "seconds"}``.

    Runs in a batch worker (``smplx_jax.batch.run_session``): bad input raises, and the batch records the line.
    """
    from smplx_jax.batch import session_inputs
    from smplx_jax.cli._pipeline import fit_and_write, fit_cameras, load_inputs, load_landmark_offsets
    from smplx_jax.cli._run import detect_cached
    from smplx_jax.io import load_cameras, load_fit, save_fit_bvh, save_fit_joints_trc

    inputs = session_inputs(session)
    began = time.perf_counter()
    if inputs.keypoints is not None:
        cameras, keypoints, start = load_inputs(inputs.calibration, inputs.keypoints, by_order=options.by_order,
                                                command="batch",
                                                body_confidence=options.config.body_confidence_threshold)
        detect_s = 0.0
    else:
        calibration = load_cameras(inputs.calibration)
        keypoints = detect_cached(list(inputs.videos), folder, frames=(None, None), quiet=True, command="batch")
        cameras = fit_cameras(calibration, keypoints, by_order=options.by_order, command="batch")
        start, detect_s = 0, time.perf_counter() - began
    model = _model(options.model, options.gender)
    offsets = load_landmark_offsets(options.landmarks_from, model)
    fitted = fit_and_write(model, cameras, keypoints, options.config, folder, frame_start=start, glb=options.glb,
                           quiet=True, landmark_offsets=offsets)
    written = time.perf_counter()
    if options.bvh or options.trc:
        fit = load_fit(folder / "fit.npz")
        if options.bvh:
            save_fit_bvh(folder / "fit.bvh", fit, model)
        if options.trc:
            save_fit_joints_trc(folder / "fit.trc", fit)
    return {"quality": fitted.result.quality.verdict,
            "seconds": {"detect_s": detect_s, "fit_s": fitted.seconds,
                        "write_s": written - began - detect_s - fitted.seconds,
                        "export_s": time.perf_counter() - written}}


def _patterns(values: list[str] | None) -> list[str] | None:
    if values is None:
        return None
    patterns = [part.strip() for value in values for part in value.split(",") if part.strip()]
    if not patterns:
        raise ValueError(f"--only {values}: expected comma-separated session name patterns")
    return patterns


def _line(record) -> str:
    if record.status == "done":
        seconds = record.seconds.get("total_s")
        took = f" in {seconds:.1f} s" if seconds is not None else ""
        retried = f" (attempt {record.attempts})" if record.attempts > 1 else ""
        return f"{record.session}: done{took}, fit quality {record.quality}{retried}"
    return f"{record.session}: failed: {record.error}"


def run(args: argparse.Namespace) -> int:
    from smplx_jax.batch import (DONE, FAILED, Resources, choose_engine, find_sessions, manifest_path, plan_batch,
                                 read_manifest, run_batch)
    from smplx_jax.cli._fit import fit_config
    from smplx_jax.cli._gender import gender_option
    from smplx_jax.cli._pipeline import check_out_dir, check_spares_inputs

    config = fit_config(args)
    gender = gender_option(args)
    engine = choose_engine(args.engine, args.address)
    resources = Resources(cpus=args.cpus_per_session, gpus=args.gpus_per_session)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: expected at least 1")
    if args.landmarks_from is not None and not args.landmarks_from.is_file():
        raise FileNotFoundError(f"--landmarks-from {args.landmarks_from}: file not found")
    sessions = find_sessions(args.root, exclude=[args.out])
    check_spares_inputs([("--out", args.out / session.name) for session in sessions],
                        [*((f"ROOT session {session.name}", session.folder) for session in sessions),
                         ("--model", None if args.model is None else Path(args.model))])
    check_out_dir(args.out)
    plan = plan_batch(sessions, read_manifest(args.out), args.out, only=_patterns(args.only),
                      retry_failed=args.retry_failed)
    check_spares_inputs([("--out", args.out / session.name) for session in plan.run],
                        [("--landmarks-from", args.landmarks_from)])  # a session run again replaces its folder
    for name, why in plan.stale.items():
        print(f"smplx-jax batch: warning: {name} is done in the manifest but {why}; it runs again", file=sys.stderr)
    skipped = [f"{len(plan.done)} done already"] if plan.done else []
    if plan.failed:
        skipped.append(f"{len(plan.failed)} failed before (--retry-failed runs them again)")
    if plan.excluded:
        skipped.append(f"{len(plan.excluded)} left out by --only")
    where = f"Ray at {args.address}" if args.address else ("a local Ray instance" if engine == "ray"
                                                           else "a local process pool")
    print(f"batch {args.root}: {len(sessions)} sessions; {len(plan.run)} to run on {where}"
          + (f"; {', '.join(skipped)}" if skipped else ""))
    chosen = [*plan.run, *plan.done, *plan.failed]
    if plan.run:
        options = SessionOptions(config=config, model=args.model, gender=gender, by_order=args.by_order,
                                 glb=args.glb, bvh=args.bvh, trc=args.trc, landmarks_from=args.landmarks_from)
        run_batch(plan.run, functools.partial(fit_session, options=options), args.out, engine=engine,
                  address=args.address, workers=args.workers, resources=resources,
                  cache_dir=str(args.cache_dir) if args.cache_dir else None, quiet=args.quiet,
                  on_record=lambda record: print(_line(record), flush=True))
    records = read_manifest(args.out)
    states = [records[s.name] for s in chosen if s.name in records]
    failed = [r for r in states if r.status == FAILED]
    unusable = [r for r in states if r.status == DONE and r.quality == "unusable"]
    print(f"batch: {sum(r.status == DONE for r in states)} done, {len(failed)} failed of {len(chosen)}; "
          f"manifest {manifest_path(args.out)}")
    if failed:
        print(f"smplx-jax batch: error: {len(failed)} sessions failed ({', '.join(r.session for r in failed[:5])}"
              f"{' ...' if len(failed) > 5 else ''}); their error lines are in the manifest; fix them and rerun with "
              "--retry-failed", file=sys.stderr)
        return BATCH_FAILED_EXIT_CODE
    if unusable and not args.accept_poor:
        from smplx_jax.cli._pipeline import UNUSABLE_EXIT_CODE

        print(f"smplx-jax batch: error: {len(unusable)} fits are unusable by the quality gate "
              f"({', '.join(r.session for r in unusable[:5])}); their files are written and flagged; pass "
              "--accept-poor to exit 0", file=sys.stderr)
        return UNUSABLE_EXIT_CODE
    return 0
