"""The one load -> fit -> write pipeline that `fit`, `run` and both demos share.

`check_out_dir` / `check_out_file` before anything slow, `load_inputs` (calibration + keypoints, paired, frames and cameras selected),
`fit_and_write` (the fit with a progress line, then every output written atomically), `summary` for the terminal.
The commands parse their options and call these; none of them repeats a step.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Callable
from typing import Any

UNIFORM_SCALE_TOLERANCE = 0.02
"""A keypoint image size is taken for the calibration image scaled uniformly (and letterboxed) when its width and
height ratios to the calibration's differ by less than this fraction; the cameras are then rescaled to it."""
FIT_STAGES = {"start": "stage 1/2: body against the triangulated skeleton",
              "joint": "stage 2/2: all parts against the 2D detections"}
"""The stages that `smplx_jax.fit` reports progress for, in order, and how the progress line names them."""


# ---------------------------------------------------------------------------------------------------------------------
# Inputs


def check_out_dir(out: Path, *, option: str = "--out") -> None:
    """Create the output folder and check that files can be written in it, before any slow work.

    Raises ValueError naming the option when ``out`` (or a folder above it) is a file, or when it cannot be
    created or written to.
    """
    check_name_length(out, option)
    for parent in (out, *out.parents):
        if parent.exists():
            if not parent.is_dir():
                where = "is a file" if parent == out else f"lies under {parent}, which is a file"
                raise ValueError(f"{option} {out}: {where}; expected a folder")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
        _probe_write(out)
    except OSError as error:
        raise ValueError(f"{option} {out}: cannot write there ({error.strerror or error}); expected a writable "
                         "folder") from None


def check_out_file(path: Path, option: str) -> None:
    """Check, before any slow work, that the file ``path`` can be written (`atomic_write` writes it later); creates
    nothing.

    Raises IsADirectoryError when ``path`` is a folder, ValueError when its folder (or one above it) is a file or
    cannot be written in, FileNotFoundError when its folder does not exist; each names the option and the path.
    """
    path = Path(path)
    folder = path.parent
    check_name_length(path, option)
    if path.is_dir():
        raise IsADirectoryError(f"{option} {path}: is a directory; expected a file name")
    above = next(above for above in (folder, *folder.parents) if above.exists() or above == above.parent)
    if not above.is_dir():
        where = "is a file" if above == folder else f"lies under {above}, which is a file"
        raise ValueError(f"{option} {path}: folder {folder} {where}; expected a file in an existing folder")
    if not folder.is_dir():
        raise FileNotFoundError(f"{option} {path}: folder {folder} does not exist; create it first")
    try:
        _probe_write(folder)
    except OSError as error:
        raise ValueError(f"{option} {path}: cannot write in folder {folder} ({error.strerror or error}); expected a "
                         "writable folder") from None


FIT_OUTPUT_NAMES = ("fit.npz", "amass.npz", "calibration.json", "report.png", "fit.glb")
"""The files `write_outputs` may write into a fit's --out folder (`check_spares_inputs` checks them all)."""


def check_spares_inputs(outputs, inputs) -> None:
    """Refuse, before any work, a command line whose outputs would replace one of its own inputs.

    ``outputs`` and ``inputs`` are (option, path) pairs (None paths are skipped). An output clashes with an input
    when it is the same file (after resolving links, or a hard link to it), when the input lies inside it (an output
    folder that is replaced or removed), or when it lies inside an input folder (an EasyMocap calibration, a folder
    of JSON keypoints: its files are the input).

    Raises ValueError naming the output option and path and the input option and path.
    """
    chosen = [(option, Path(path)) for option, path in inputs if path is not None]
    for out_option, out_path in outputs:
        if out_path is None:
            continue
        out_path = Path(out_path)
        for in_option, in_path in chosen:
            how = _clash(out_path, in_path)
            if how:
                raise ValueError(f"{out_option} {out_path}: {how} the input {in_option} {in_path}; a command never "
                                 "replaces its own inputs: write the output elsewhere")


def _clash(output: Path, source: Path) -> str | None:
    """How writing ``output`` would replace the input ``source`` ("is", "holds", "lies in"), or None."""
    out_real, in_real = output.resolve(), source.resolve()
    if out_real == in_real:
        return "is"
    try:
        if output.exists() and source.exists() and os.path.samefile(output, source):
            return "is (a link to)"
    except OSError:
        pass
    if out_real in in_real.parents:
        return "holds"
    if in_real.is_dir() and in_real in out_real.parents:
        return "lies inside"
    return None


def check_name_length(path: Path, option: str) -> None:
    """ValueError naming the option when a part of ``path`` (its file name, a folder) is longer than the file system
    takes (checked first: `Path.exists` itself fails on such a name)."""
    from smplx_jax.io._atomic import name_max

    limit = name_max(path.parent)
    for part in path.parts:
        size = len(os.fsencode(part))
        if size > limit:
            what = "its file name" if part == path.name else f"its part {part[:12]}...{part[-12:]}"
            raise ValueError(f"{option} {path}: {what} is {size} bytes long; the file system takes names of at "
                             f"most {limit} bytes")


def _probe_write(folder: Path) -> None:
    """Create and delete an empty file in ``folder`` (OSError when that is refused). It is named like
    `atomic_write`'s temporary files, so a run killed right here leaves nothing that the next write keeps."""
    from smplx_jax.io import temporary_path

    probe = temporary_path(folder, "write-check")
    os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    os.unlink(probe)


def select_cameras(cameras, keypoints, text: str | None, *, source: Path):
    """(cameras, keypoints) restricted to the comma-separated camera names ``text`` (None: all)."""
    if text is None:
        return cameras, keypoints
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise ValueError(f"--cameras {text!r}: expected comma-separated camera names")
    missing = [name for name in names if name not in keypoints.camera_names]
    if missing:
        raise ValueError(f"--cameras: {missing} not in the keypoint file {source}, which has "
                         f"{list(keypoints.camera_names)}")
    return cameras.select(names), keypoints.select_cameras(names)


def load_inputs(calib: Path, keypoints_path: Path, *, frames: str | None = None, cameras: str | None = None,
                by_order: bool = False, command: str = "fit", folder_options: dict | None = None,
                body_confidence: float | None = None):
    """(cameras, keypoints, first frame) for a fit: loaded, paired, the frames (``"A:B"``) and cameras selected;
    with ``body_confidence`` (the config's body threshold), keypoints whose torso no two views see are refused at
    once (`check_torso_seen`).
    ``folder_options`` go to the reader of a JSON keypoint folder (layout, fps, image_size, person); the calibration's
    image sizes serve that reader when nothing beside the folder records them; a folder with several people per
    file (not Pose2Sim-associated) has its person associated across views with the paired calibration. How a folder
    was read (layout, person) is printed."""
    from smplx_jax.io import associate_people, load_cameras, load_keypoints
    from smplx_jax.io._openpose import read_openpose

    calibration = load_cameras(calib)
    paired = None
    if Path(keypoints_path).is_dir():
        read = read_openpose(keypoints_path, calibration=calibration, **(folder_options or {}))
        if read.candidates is not None:
            paired = fit_cameras(calibration, read.keypoints, by_order=by_order, command=command)
            read = associate_people(read, paired, person=(folder_options or {}).get("person", "auto"))
        print(read.describe())
        keypoints = read.keypoints
    else:
        keypoints = load_keypoints(keypoints_path, **(folder_options or {}))
    start, stop = parse_frames(frames, keypoints.num_frames)
    calibration = paired if paired is not None else fit_cameras(calibration, keypoints, by_order=by_order,
                                                                 command=command)
    calibration, keypoints = select_cameras(calibration, keypoints, cameras, source=keypoints_path)
    keypoints = keypoints.select_frames(start, stop)
    if body_confidence is not None:
        check_torso_seen(keypoints, body_confidence, source=keypoints_path)
    return calibration, keypoints, start


TORSO_LANDMARKS = (11, 12, 23, 24)
"""MediaPipe body landmarks of the torso (shoulders, hips) that the fit's start places the body from
(``smplx_jax.fitting._start.TORSO``)."""


def check_torso_seen(keypoints, min_confidence: float, *, source) -> None:
    """Refuse at once keypoints in which no frame has a torso landmark seen by two views above ``min_confidence``.

    A necessary condition of the fit's own check (``fitting.prepare``: the torso triangulated in some frame), made
    on the body array alone before any per-frame work: 100,000 empty frames are refused in a second instead of after
    minutes of triangulation. ValueError naming the file."""
    import numpy as np

    torso = np.asarray(keypoints.body)[:, :, list(TORSO_LANDMARKS), 2]
    confident = np.isfinite(torso) & (torso > min_confidence)  # (C, F, 4), as triangulate counts them
    if not (confident.sum(axis=0) >= 2).any():
        raise ValueError(f"{source}: no frame has the torso (shoulders and hips) seen by two or more views with "
                         f"confidence above {min_confidence} (of {keypoints.num_frames} frames, "
                         f"{keypoints.num_cameras} views); nothing to fit (check that the calibration matches the "
                         "videos)")


def load_landmark_offsets(path: Path | None, model):
    """The body landmark offsets (33, 3) that an earlier fit learnt (``--landmarks-from FIT``), or None.

    ValueError when the file has none, or when it was fitted with another body model (offsets are relative to a
    model's landmark map)."""
    if path is None:
        return None
    import numpy as np

    from smplx_jax.io import load_fit

    fit = load_fit(path)
    offsets = fit["extra"].get("landmark_offsets")
    if offsets is None:
        raise ValueError(f"--landmarks-from {path}: no 'extra/landmark_offsets' in it; expected a fit.npz written "
                         "by `smplx-jax fit` with landmark offsets learnt")
    offsets = np.asarray(offsets, np.float64)
    if offsets.shape != (33, 3):
        raise ValueError(f"--landmarks-from {path}: 'extra/landmark_offsets' has shape {offsets.shape}, expected "
                         "(33, 3)")
    if fit["model_sha256"] and fit["model_sha256"] != model.sha256:
        raise ValueError(f"--landmarks-from {path}: fitted with model {fit['model_name']} (sha256 "
                         f"{fit['model_sha256'][:12]}...), this fit uses {model.name} ({model.sha256[:12]}...); "
                         "offsets are relative to a model's landmark map, pass the same --model")
    if not np.isfinite(offsets).any():
        raise ValueError(f"--landmarks-from {path}: it has no learnt offsets (all NaN); fit that sequence with "
                         "landmark offsets on first")
    return offsets


def parse_frames(text: str | None, num_frames: int) -> tuple[int, int]:
    """``"A:B"`` (either end optional) -> (start, stop) within ``num_frames``; ValueError naming the range."""
    if text is None:
        return 0, num_frames
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        start = int(parts[0]) if parts[0].strip() else 0
        stop = int(parts[1]) if parts[1].strip() else num_frames
    except ValueError:
        raise ValueError(f"--frames {text}: expected A:B with whole numbers, e.g. 0:100 (either end optional)") \
            from None
    if not 0 <= start < stop <= num_frames:
        raise ValueError(f"--frames {text}: the keypoints have {num_frames} frames (0..{num_frames - 1}); expected "
                         f"A:B with 0 <= A < B <= {num_frames}")
    return start, stop


def fit_cameras(cameras, keypoints, *, by_order: bool, command: str):
    """The calibration's cameras paired with the keypoint cameras (by name or by order), rescaled to the keypoints'
    image sizes where those are the calibration images scaled uniformly; mismatches are warned about on stderr."""
    import numpy as np

    from smplx_jax.io import pair_cameras, rescale_cameras

    cameras, how = pair_cameras(cameras, keypoints.camera_names, by_order=by_order)
    if how:
        print(how)
    sizes = np.asarray(keypoints.image_size, np.float64)
    calibrated = np.asarray(cameras.image_size, np.float64)
    ratio = sizes / calibrated
    uniform = np.abs(ratio[:, 0] - ratio[:, 1]) <= UNIFORM_SCALE_TOLERANCE * ratio.max(axis=1)
    differs = np.any(sizes != calibrated, axis=1)
    if not differs.any():
        return cameras
    for c in np.flatnonzero(differs):
        name = cameras.names[c]
        (w, h), (cw, ch) = sizes[c].astype(int), calibrated[c].astype(int)
        if uniform[c]:
            print(f"smplx-jax {command}: warning: camera {name!r}: keypoints are {w}×{h}, its calibration "
                  f"{cw}×{ch}; rescaled the camera by {min(ratio[c]):.6g} (letterboxed, centred)", file=sys.stderr)
        else:
            print(f"smplx-jax {command}: warning: camera {name!r}: keypoints are {w}×{h}, its calibration "
                  f"{cw}×{ch}, not a uniform scale; the calibration is used as it is (rotated or cropped video?)",
                  file=sys.stderr)
    target = np.where((differs & uniform)[:, None], sizes, calibrated)
    return rescale_cameras(cameras, target)


# ---------------------------------------------------------------------------------------------------------------------
# Fitting


def run_fit(model, cameras, keypoints, config, *, quiet: bool = False, label: str = "fit", landmark_offsets=None):
    """`smplx_jax.fit` with a progress line (frames of the current stage); returns (FitResult, seconds)."""
    from smplx_jax import fit
    from smplx_jax._progress import Progress

    num_frames, stages = keypoints.num_frames, list(FIT_STAGES)
    progress = Progress(len(stages) * num_frames, label, unit="frames", quiet=quiet, ticker=True)
    progress.set(0, status="preparing: swap repair, triangulation, start shape (the first run compiles)")
    seen: list[str] = []

    def report(stage: str, done: int, total: int) -> None:
        if stage not in seen:
            seen.append(stage)
        index = min(seen.index(stage), len(stages) - 1)  # the stages in the order the fitter reports them
        status = FIT_STAGES[stages[index]] if stage in FIT_STAGES or len(seen) <= len(stages) else stage
        progress.set(index * num_frames + round(num_frames * done / max(total, 1)), status=status)

    began = time.perf_counter()
    try:
        result = fit(model, cameras, keypoints, config, progress=report, landmark_offsets=landmark_offsets)
    except BaseException:
        progress.close(status="stopped")
        raise
    seconds = time.perf_counter() - began
    progress.close(status=f"done in {seconds:.1f} s")
    return result, seconds


def as_dtype(cameras, dtype):
    """The cameras with float arrays of ``dtype`` (the model's), so that every run of the fitter sees one dtype."""
    import jax.numpy as jnp

    from smplx_jax import Cameras

    return Cameras(cameras.names, cameras.image_size, *(jnp.asarray(getattr(cameras, name), dtype)
                                                        for name in ("K", "dist", "R", "t")))


# ---------------------------------------------------------------------------------------------------------------------
# Outputs


def fit_params(result) -> dict:
    """The fit's BodyParams fields as numpy (leading F; ``betas (B,)`` shared)."""
    import numpy as np

    params = {name: np.asarray(value) for name, value in result.params.as_dict().items()}
    params["betas"] = np.asarray(result.betas)
    return params


def write_outputs(out: Path, result, model, cameras, *, frame_start: int = 0, glb: bool = False,
                  calibration: bool = True, extra_files: dict | None = None) -> list[Path]:
    """Write DIR/fit.npz, DIR/amass.npz, DIR/calibration.json (the cameras used) and optionally DIR/fit.glb; the
    model's gender (``model.gender``) is recorded in fit.npz, amass.npz and the GLB.

    All files are first written to temporary names and renamed only once every one of them is complete, so a
    failure leaves earlier outputs untouched. ``extra_files`` maps more file names to writers ``f(path)``.
    """
    import contextlib

    import numpy as np

    from smplx_jax.io import atomic_write, save_amass, save_cameras, save_fit, save_fit_glb

    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file; expected a folder")
    out.mkdir(parents=True, exist_ok=True)
    params = fit_params(result)
    means = {} if model.flat_hand_mean else {"hand_mean_left": np.asarray(model.hand_mean_left),
                                            "hand_mean_right": np.asarray(model.hand_mean_right)}
    writers = {
        "fit.npz": lambda path: save_fit(
            path, params=params, joints=result.joints, reprojection_error_px=result.reprojection_error_px,
            camera_names=result.camera_names, fps=result.fps, model_name=result.model_name,
            model_sha256=result.model_sha256, gender=model.gender,
            extra={"interpolated": np.asarray(result.interpolated, bool), "swapped": np.asarray(result.swapped, bool),
                   "rejected": np.asarray(result.rejected, bool),
                   **({} if result.robust_error_px is None else {
                       "robust_error_px": np.asarray(result.robust_error_px, np.float64),
                       "disagreeing": np.asarray(result.disagreeing, bool),
                       "swapped_parts": np.asarray(result.swapped_parts, bool)}),
                   "frame_index": frame_start + np.arange(result.num_frames),
                   "quality": np.array(result.quality.to_json()),
                   "landmark_offsets": np.asarray(result.landmark_offsets, np.float64)}),
        "amass.npz": lambda path: save_amass(path, params=params, gender=model.gender, fps=result.fps,
                                             model_name=result.model_name, model_sha256=result.model_sha256,
                                             **means),
        **(extra_files or {}),
    }
    if calibration:
        writers["calibration.json"] = lambda path: save_cameras(cameras, path)
    writers["report.png"] = lambda path: path.write_bytes(fit_report(result, frame_start))
    if glb:
        writers["fit.glb"] = lambda path: save_fit_glb(  # the same GLB as `smplx-jax export --glb`
            path, {"params": params, "fps": result.fps, "model_name": result.model_name,
                   "model_sha256": result.model_sha256, "gender": model.gender}, model)
    with contextlib.ExitStack() as stack:
        for name, writer in writers.items():
            writer(stack.enter_context(atomic_write(out / name)))
    return [out / name for name in writers]


def fit_report(result, frame_start: int = 0) -> bytes:
    """report.png of a fit: reprojection error per view over the frames (swapped, left-out and interpolated frames
    marked), the cost before and after each stage, the betas against their prior."""
    import numpy as np

    from smplx_jax.viz import StageCost, plot_fit_report

    stages = [StageCost(s.name, s.initial_cost, s.cost, int(sum(s.steps)), s.seconds) for s in result.stats.stages]
    robust = result.robust_error_px is not None
    error = np.asarray(result.robust_error_px if robust else result.reprojection_error_px, np.float64)
    error = np.where(np.asarray(result.rejected).T, np.nan, error)
    verdict = result.quality.verdict if result.quality is not None else "not assessed"
    return plot_fit_report(error, result.camera_names, frame_numbers=frame_start + np.arange(result.num_frames),
                           swapped=np.asarray(result.swapped) | np.asarray(result.rejected),
                           disagreeing=result.disagreeing, error_kind="median" if robust else "mean",
                           interpolated=np.asarray(result.interpolated), betas=np.asarray(result.betas),
                           stages=stages, title=f"{result.num_frames} frames x {len(result.camera_names)} views, "
                                                f"{result.model_name}; fit quality: {verdict}")


def summary(result, seconds: float, *, parts: str) -> str:
    """Lines describing a fit: frames, reprojection error per view, speed, repaired swaps, interpolated frames."""
    import numpy as np

    error = np.asarray(result.reprojection_error_px, np.float64)
    names = result.camera_names
    lines = [f"fitted {result.num_frames} frames x {len(names)} views ({parts}) with {result.model_name} in "
             f"{seconds:.1f} s: {result.num_frames / seconds:.1f} frames/s (JIT compilation included)"]
    per_view = [f"{name} {np.nanmean(error[:, c]):.1f}" if np.isfinite(error[:, c]).any() else f"{name} n/a"
                for c, name in enumerate(names)]
    overall = np.nanmean(error) if np.isfinite(error).any() else float("nan")
    lines.append(f"reprojection error, body keypoints, mean px: {'  '.join(per_view)}  (all {overall:.1f})")
    swapped = np.asarray(result.swapped)
    repaired = [f"{name} {int(swapped[c].sum())} frames" for c, name in enumerate(names) if swapped[c].any()]
    lines.append(f"left/right swaps repaired: {', '.join(repaired) if repaired else 'none'}")
    rejected = np.asarray(result.rejected)
    left_out = [f"{name} {frame_runs(np.flatnonzero(rejected[c]))}" for c, name in enumerate(names) if rejected[c].any()]
    lines.append(f"views left out where they follow someone else: {', '.join(left_out) if left_out else 'none'}")
    interpolated = np.flatnonzero(np.asarray(result.interpolated))
    shown = ", ".join(str(f) for f in interpolated[:10]) + (" ..." if len(interpolated) > 10 else "")
    lines.append(f"interpolated frames (torso not seen by two views): "
                 f"{f'{len(interpolated)} ({shown})' if len(interpolated) else 'none'}")
    lines.append(str(result.quality))
    return "\n".join(lines)


def frame_runs(frames) -> str:
    """'12 frames (5-12, 40-43)': a count and the runs of consecutive frame indices."""
    import numpy as np

    frames = np.asarray(frames)
    breaks = np.flatnonzero(np.diff(frames) > 1) + 1
    runs = [f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in np.split(frames, breaks) if len(r)]
    shown = ", ".join(runs[:6]) + (", ..." if len(runs) > 6 else "")
    return f"{len(frames)} frames ({shown})"


def parts_text(config, keypoints=None) -> str:
    """The parts a fit uses: the body, and hands and face where the config fits them and (given ``keypoints``) some
    camera detected them."""
    def seen(part: str) -> bool:
        import numpy as np

        return keypoints is None or bool(np.any(np.asarray(getattr(keypoints, part))[..., 2] > 0))

    hands = config.fit_hands and (seen("left_hand") or seen("right_hand"))
    return ", ".join(["body"] + (["hands"] if hands else []) + (["face"] if config.fit_face and seen("face") else []))


# ---------------------------------------------------------------------------------------------------------------------
# The whole step


@dataclass(frozen=True)
class FitRun:
    """A finished fit and its files: ``result`` (FitResult), ``seconds`` (wall time of the fit, compilation
    included), ``written`` (the paths written, in order)."""

    result: Any
    seconds: float
    written: list[Path]


def fit_and_write(model, cameras, keypoints, config, out: Path, *, frame_start: int = 0, glb: bool = False,
                  calibration: bool = True, quiet: bool = False, landmark_offsets=None,
                  extra_files: dict[str, Callable[[Path], None]] | None = None) -> FitRun:
    """Fit ``keypoints`` seen by ``cameras`` with ``model`` and ``config`` (progress on stderr), then write
    DIR/fit.npz, amass.npz, calibration.json (unless ``calibration=False``), fit.glb (``glb``) and ``extra_files``,
    all atomically. ``out`` should have passed `check_out_dir` first."""
    cameras = as_dtype(cameras, model.dtype)
    result, seconds = run_fit(model, cameras, keypoints, config, quiet=quiet, landmark_offsets=landmark_offsets)
    written = write_outputs(out, result, model, cameras, frame_start=frame_start, glb=glb, calibration=calibration,
                            extra_files=extra_files)
    return FitRun(result, seconds, written)


def report(run: FitRun, config, *, before: tuple[Path, ...] = (), after: tuple[Path, ...] = (),
           keypoints=None) -> None:
    """Print the fit's summary and the files written (``before`` and ``after`` the fit's own); with ``keypoints``
    the parts named are those they hold."""
    print(summary(run.result, run.seconds, parts=parts_text(config, keypoints)))
    print("wrote " + ", ".join(str(path) for path in [*before, *run.written, *after]))


UNUSABLE_EXIT_CODE = 3
"""Exit code of a command whose fit the quality gate calls unusable (2 is bad input); its files are written and
flagged (``extra/quality`` in fit.npz) so they can be inspected."""


def quality_exit_code(run: FitRun, *, accept_poor: bool, command: str) -> int:
    """0, or ``UNUSABLE_EXIT_CODE`` with one line on stderr when the quality gate calls the fit unusable and
    ``--accept-poor`` was not given."""
    quality = run.result.quality
    if quality.usable or accept_poor:
        return 0
    print(f"smplx-jax {command}: error: the fit is unusable by the quality gate (see 'fit quality' above; its files "
          "are written, flagged in fit.npz extra/quality); check the calibration and keypoints, or pass "
          "--accept-poor to exit 0", file=sys.stderr)
    return UNUSABLE_EXIT_CODE
