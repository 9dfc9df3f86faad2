"""Real video against the peer: Pose2Sim's own triangulation and filtering against our fit, in each held-out view.

For every choice of the held-out view of the shared Pose2Sim sequence, the other three views' MediaPipe detections
go to two pipelines:

- **Pose2Sim** (``pose2sim==0.10.49``, run in-process): a temporary Pose2Sim project is written from our keypoints
  (``pose/<camera>_json/<camera>_<frame>.json`` with the 33 MediaPipe body landmarks in pixels and their confidences,
  ``calibration/Calib.toml`` of the three cameras, and Pose2Sim's shipped ``Config.toml``); its
  ``triangulation.triangulate_all`` and ``filtering.filter_all`` run with the shipped defaults, changed only where a
  project needs it (``CONFIG_CHANGES``: the ``BLAZEPOSE`` skeleton, the videos' frame rate, which "auto" would read
  from videos we do not copy, and no figure windows, which need Qt). Its filtered TRC is Y-up (its ``zup2yup``);
  it is turned back into the calibration's world (``read_trc_points``).
- **ours**: ``smplx_jax.fit`` with the default ``FitConfig`` (and, unless ``--no-map-only``, with the landmark
  offsets off: the model map only).

Both are projected into the held-out view and scored as ``benchmarks/heldout.py`` does (``held_out_errors``): the
median pixel distance to that view's confident (confidence > 0.5) body landmarks 11-32, over the landmarks every
method places. Plain DLT (confidence-weighted, every view with confidence > 0.5, lens distortion removed, no view
rejected) and our consensus triangulation (``smplx_jax.triangulate``) are printed beside them. Both pipelines get
the same cameras: the calibration rescaled to the keypoints' image sizes as ``smplx-jax fit`` does (cam01 and cam02
are 1080 px wide, the calibration says 1088). Detections are cached in ``--cache`` (shared with heldout.py).

    pip install -e ".[peer]" && pip install --no-deps pose2sim==0.10.49
    python benchmarks/peer_pose2sim.py [--data ../shared/data/pose2sim_demo] [--cache benchmarks/results/heldout]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_DATA = HERE.parent.parent / "shared" / "data" / "pose2sim_demo"
PEER = "pose2sim"
PEER_VERSION = "0.10.49"
POSE_MODEL = "BLAZEPOSE"
"""Pose2Sim's skeleton for MediaPipe BlazePose (skeletons.py): its node ids are the 33 MediaPipe landmark indices."""
NUM_BODY = 33
DLT_MIN_CONFIDENCE = 0.5
"""Views whose detection is at most this confident are left out of plain DLT and the consensus triangulation."""
CALIBRATION_NAME = "Calib.toml"
PEER_LABEL = "Pose2Sim triangulation + filtering"
FIT_LABEL = "SMPL-X fit, fitted landmarks (default FitConfig)"
MAP_LABEL = "SMPL-X fit, model map only (landmark_offsets=False)"
DLT_LABEL = "plain DLT"
CONSENSUS_LABEL = "our consensus triangulation"
RATIO_BAR = 0.85
"""Issue 21, "Done when": every held-out view's fitted-landmark error at most this fraction of Pose2Sim's ..."""
MEAN_BAR_PX = 12.0
"""... and their mean at most this many pixels."""
PROJECT_NAME = "peer"
"""Name of the temporary Pose2Sim project folder (its TRC files are named after it)."""


def config_changes(fps: float) -> dict:
    """The changes to Pose2Sim's shipped Config.toml (Demo_SinglePerson): the BLAZEPOSE skeleton, the frame rate
    that ``frame_rate = 'auto'`` reads from the project's videos (we write none), and no figure windows or saved
    plots (they need Qt; they change no figure)."""
    return {"pose": {"pose_model": POSE_MODEL}, "project": {"frame_rate": int(round(fps))},
            "filtering": {"display_figures": False, "save_filt_plots": False}}


# --------------------------------------------------------------------------------------------------------------------
# Pose2Sim's side


@contextlib.contextmanager
def captured_output():
    """Pose2Sim's log messages (INFO and above, on the root logger, whose handlers are set aside meanwhile) and its
    stderr (progress bars) go to the StringIO yielded, not to the terminal. Importing Pose2Sim logs too (its
    matplotlib fallback), which would otherwise install a stderr handler on the root logger for good, and sets
    numpy's print options to legacy 1.21 for the whole process: they are put back too."""
    captured = io.StringIO()
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    printing = np.get_printoptions()
    for handler in handlers:
        root.removeHandler(handler)
    root.addHandler(logging.StreamHandler(captured))
    root.setLevel(logging.INFO)
    try:
        with contextlib.redirect_stderr(captured):
            yield captured
    finally:
        for handler in list(root.handlers):
            root.removeHandler(handler)
        for handler in handlers:
            root.addHandler(handler)
        root.setLevel(level)
        np.set_printoptions(**printing)


def blazepose_order() -> list[tuple[str, int]]:
    """(Pose2Sim marker name, MediaPipe landmark index) of the points Pose2Sim triangulates for BLAZEPOSE, in its
    order (its ``RenderTree`` walk of the skeleton, nodes with an id; the TRC columns follow it)."""
    from anytree import RenderTree
    from Pose2Sim import skeletons

    return [(node.name, int(node.id)) for _, _, node in RenderTree(getattr(skeletons, POSE_MODEL))
            if node.id is not None]


def frame_json(body: np.ndarray) -> dict:
    """One OpenPose-style frame file of one person: ``body (33, 3)`` pixels and confidence as pose_keypoints_2d (a
    landmark with confidence 0 is written 0, 0, 0, OpenPose's miss)."""
    points = np.where(body[:, 2:3] > 0, body, 0.0).astype(np.float64)
    return {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": points.ravel().tolist()}]}


def write_project(folder: Path, cameras, body: np.ndarray) -> Path:
    """A Pose2Sim project in ``folder``: ``calibration/Calib.toml`` (``cameras``, in order), ``pose/<name>_json/
    <name>_<frame:06d>.json`` from ``body (C, F, 33, 3)`` and Pose2Sim's shipped ``Config.toml``; returns the folder.

    Pose2Sim pairs the pose folders (sorted by their last number) with the calibration's cameras by order, so the
    camera names must sort in the calibration's order (cam01 < cam02 < ...); ValueError otherwise.
    """
    import Pose2Sim

    from smplx_jax.io import save_cameras

    body = np.asarray(body)
    if body.ndim != 4 or body.shape[0] != len(cameras.names) or body.shape[2:] != (NUM_BODY, 3):
        raise ValueError(f"write_project: body: shape {body.shape} found, expected ({len(cameras.names)}, F, "
                         f"{NUM_BODY}, 3) for cameras {list(cameras.names)}")
    with captured_output():
        from Pose2Sim.common import sort_stringlist_by_last_number

    folders = [f"{name}_json" for name in cameras.names]
    if sort_stringlist_by_last_number(list(folders)) != folders:
        raise ValueError(f"write_project: cameras {list(cameras.names)}: Pose2Sim would pair their pose folders with "
                         f"the calibration in another order; expected names that sort by their last number in "
                         f"calibration order")
    (folder / "calibration").mkdir(parents=True, exist_ok=True)
    save_cameras(cameras, folder / "calibration" / CALIBRATION_NAME, format="pose2sim")
    for name, views in zip(cameras.names, body):
        pose = folder / "pose" / f"{name}_json"
        pose.mkdir(parents=True, exist_ok=True)
        for f, points in enumerate(views):
            (pose / f"{name}_{f:06d}.json").write_text(json.dumps(frame_json(points)))
    shutil.copyfile(Path(Pose2Sim.__file__).parent / "Demo_SinglePerson" / "Config.toml", folder / "Config.toml")
    return folder


def run_pose2sim(project: Path, fps: float) -> dict:
    """Pose2Sim's triangulation then filtering of ``project``, in-process, with its Config.toml and
    ``config_changes``. Returns ``trc`` (the filtered TRC), ``seconds`` of each step and ``log`` (Pose2Sim's log
    messages and progress bars, captured)."""
    seconds = {}
    with captured_output() as captured:
        from Pose2Sim.filtering import filter_all
        from Pose2Sim.Pose2Sim import read_config_files
        from Pose2Sim.triangulation import triangulate_all

        overrides = config_changes(fps)
        overrides["project"]["project_dir"] = str(project)
        _, (config,) = read_config_files(overrides)  # the project's Config.toml, then the changes
        for step, run in (("triangulation", triangulate_all), ("filtering", filter_all)):
            began = time.perf_counter()
            run(config)
            seconds[step] = time.perf_counter() - began
    filtered = sorted((project / "pose-3d").glob("*_filt_*.trc"))
    if len(filtered) != 1:
        raise RuntimeError(f"{project / 'pose-3d'}: {len(filtered)} filtered TRC files found, expected 1; Pose2Sim "
                           f"said:\n{captured.getvalue()[-3000:]}")
    return {"trc": filtered[0], "seconds": seconds, "log": captured.getvalue()}


def read_trc_points(path: Path, num_frames: int) -> np.ndarray:
    """The points of a Pose2Sim TRC as ``(num_frames, 33, 3)`` in the calibration's (Z-up) world, metres, by
    MediaPipe landmark index; NaN for landmarks Pose2Sim does not triangulate and frames it did not write.

    Pose2Sim writes Z-up world points (x, y, z) as (X, Y, Z) = (y, z, x) (its ``zup2yup``), and the frame numbers
    of the pose files (from 0) in the ``Frame#`` column.
    """
    with captured_output():
        from Pose2Sim.common import read_trc

    data, frames, _, markers, _ = read_trc(path)
    order = blazepose_order()
    if markers != [name for name, _ in order]:
        raise ValueError(f"{path}: markers {markers} found, expected Pose2Sim's {POSE_MODEL} order "
                         f"{[name for name, _ in order]}")
    yup = data.to_numpy(np.float64).reshape(len(data), len(order), 3)
    points = np.full((num_frames, NUM_BODY, 3), np.nan)
    rows = np.asarray(frames, dtype=np.int64)
    inside = (rows >= 0) & (rows < num_frames)
    world = yup[..., [2, 0, 1]]  # x <- Z, y <- X, z <- Y: the inverse of zup2yup
    points[rows[inside][:, None], [index for _, index in order]] = world[inside]
    return points


# --------------------------------------------------------------------------------------------------------------------
# Triangulation baselines


def plain_dlt(cameras, body: np.ndarray, min_confidence: float = DLT_MIN_CONFIDENCE) -> np.ndarray:
    """Confidence-weighted DLT of every view with confidence > ``min_confidence`` (none rejected), on undistorted
    normalised coordinates: ``body (C, F, 33, 3)`` -> ``(F, 33, 3)`` world metres, NaN where fewer than 2 views."""
    import jax.numpy as jnp

    from smplx_jax import undistort_points

    body = np.asarray(body, np.float64)
    xy = np.asarray(undistort_points(cameras, jnp.asarray(body[..., :2].reshape(len(body), -1, 2))), np.float64)
    weight = np.where(body[..., 2] > min_confidence, body[..., 2], 0.0).reshape(len(body), -1)  # (C, N)
    projection = np.concatenate([np.asarray(cameras.R, np.float64), np.asarray(cameras.t, np.float64)[:, :, None]],
                                axis=2)  # (C, 3, 4)
    # rows[c, n, r, :] = weight * (u P_3 - P_r) for r in (x, y): the DLT system A [X; 1] = 0
    rows = weight[..., None, None] * (xy[..., :, None] * projection[:, None, 2:3, :] - projection[:, None, :2, :])
    system = rows.transpose(1, 0, 2, 3).reshape(rows.shape[1], -1, 4)  # (N, 2C, 4)
    _, _, vt = np.linalg.svd(system)
    homogeneous = vt[:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        points = homogeneous[:, :3] / homogeneous[:, 3:]
    enough = (weight > 0).sum(axis=0) >= 2
    points[~enough] = np.nan
    return points.reshape(body.shape[1], NUM_BODY, 3)


# --------------------------------------------------------------------------------------------------------------------
# The benchmark


@dataclasses.dataclass
class HeldOutView:
    """The pixel errors ``(F, 33)`` of each method in one held-out view and the seconds each took."""

    errors: dict[str, np.ndarray]
    seconds: dict[str, float]
    notes: dict[str, str]


def measure_view(model, cameras, keypoints, held: str, *, map_only: bool, keep: Path | None) -> HeldOutView:
    """Every method on the views other than ``held``, scored in ``held``."""
    import smplx_jax
    from smplx_jax.cli._demo import held_out_errors

    used = [name for name in keypoints.camera_names if name != held]
    seen = keypoints.select_cameras(used)
    target = cameras.select([held])
    body = keypoints.select_cameras([held]).body[0].astype(np.float64)
    errors, seconds, notes = {}, {}, {}

    with tempfile.TemporaryDirectory(prefix="peer-pose2sim-") as temporary:
        project = write_project(Path(temporary) / PROJECT_NAME, cameras.select(used), seen.body)
        began = time.perf_counter()
        peer = run_pose2sim(project, keypoints.fps)
        seconds[PEER_LABEL] = time.perf_counter() - began
        points = read_trc_points(peer["trc"], keypoints.num_frames)
        errors[PEER_LABEL] = held_out_errors(target, body, points)
        recap = [line.strip() for line in peer["log"].splitlines()
                 if "Mean reprojection error for all points" in line or "was excluded" in line]
        notes[PEER_LABEL] = " ".join(recap) + " ({})".format(
            ", ".join(f"{step} {t:.2f} s" for step, t in peer["seconds"].items()))
        if keep is not None:

            shutil.copytree(project, keep / held, dirs_exist_ok=True)

    variants: dict[str, dict] = {FIT_LABEL: {}}
    if map_only:
        variants[MAP_LABEL] = {"landmark_offsets": False}
    for label, changes in variants.items():
        config = dataclasses.replace(smplx_jax.FitConfig(), **changes)
        began = time.perf_counter()
        result = smplx_jax.fit(model, cameras.select(used), seen, config)
        seconds[label] = time.perf_counter() - began
        errors[label] = held_out_errors(target, body, np.asarray(result.landmarks)[:, :NUM_BODY])
        swaps = ", ".join(f"{n} {int(s.sum())}" for n, s in zip(used, np.asarray(result.swapped)) if s.any())
        notes[label] = (f"swaps repaired: {swaps or 'none'}; left out: {int(np.asarray(result.rejected).sum())} "
                        f"view-frames")

    began = time.perf_counter()
    errors[DLT_LABEL] = held_out_errors(target, body, plain_dlt(cameras.select(used), seen.body))
    seconds[DLT_LABEL] = time.perf_counter() - began
    began = time.perf_counter()
    consensus = smplx_jax.triangulate(cameras.select(used), seen.body, min_confidence=DLT_MIN_CONFIDENCE)
    errors[CONSENSUS_LABEL] = held_out_errors(target, body, consensus.points)
    seconds[CONSENSUS_LABEL] = time.perf_counter() - began
    return HeldOutView(errors, seconds, notes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--cache", type=Path, default=HERE / "results" / "heldout",
                        help="folder of the detection cache keypoints.npz (made on first use; shared with heldout.py)")
    parser.add_argument("--no-map-only", dest="map_only", action="store_false",
                        help="skip the fit with the landmark offsets off (halves the fitting time)")
    parser.add_argument("--keep", type=Path, default=None, help="copy each held-out view's Pose2Sim project here")
    parser.add_argument("--out", type=Path, default=HERE / "results" / "peer_pose2sim.json")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(HERE))
    import _common

    try:
        import Pose2Sim  # noqa: F401
    except ImportError:
        print(f"Pose2Sim is not installed: pip install -e \".[peer]\" && pip install --no-deps "
              f"{PEER}=={PEER_VERSION}", file=sys.stderr)
        return 2
    installed = _common._package_version(PEER)
    if installed != PEER_VERSION:
        print(f"warning: {PEER} {installed} installed, the figures were measured with {PEER_VERSION}", file=sys.stderr)
    import smplx_jax

    if not args.data.is_dir():
        print(f"{args.data}: not found; pass --data DIR (the shared Pose2Sim sequence)", file=sys.stderr)
        return 2
    model = smplx_jax.load_model()
    keypoints, cameras = _common.real_sequence(args.data, args.cache, model.dtype)
    info = _common.machine_info()
    names = list(keypoints.camera_names)
    print(f"held-out view error against Pose2Sim {installed}, {len(names)} views x {keypoints.num_frames} frames of "
          f"{args.data.name} ({keypoints.fps:g} fps)\n{_common.describe_machine(info)}", flush=True)
    views: dict[str, HeldOutView] = {}
    for held in names:
        views[held] = measure_view(model, cameras, keypoints, held, map_only=args.map_only, keep=args.keep)
        view = views[held]
        both = np.all([np.isfinite(e) for e in view.errors.values()], axis=0)
        print(f"  held out {held} ({int(both.sum())} landmarks; load {_common.load_average()[0]:.2f}):", flush=True)
        for method, error in view.errors.items():
            note = view.notes.get(method, "")
            print(f"    {method:<52} {np.median(error[both]):7.2f} px  {view.seconds[method]:7.2f} s"
                  + (f"  ({note})" if note else ""), flush=True)
    _common.finish(info)

    methods = list(next(iter(views.values())).errors)
    table: dict[str, dict[str, float]] = {method: {} for method in methods}
    seconds: dict[str, dict[str, float]] = {method: {} for method in methods}
    counts: dict[str, int] = {}
    for held, view in views.items():
        both = np.all([np.isfinite(e) for e in view.errors.values()], axis=0)
        counts[held] = int(both.sum())
        for method in methods:
            table[method][held] = float(np.median(view.errors[method][both]))
            seconds[method][held] = view.seconds[method]
    print(f"\n{_common.describe_machine(info)}")
    print(f"median px in the held-out view over the body landmarks 11-32 with confidence > 0.5 that every method "
          f"places ({min(counts.values())}-{max(counts.values())} per view); wall s per held-out view: the first "
          f"(fits compile unless the persistent cache holds them; Pose2Sim imports) and the median of the other "
          f"{len(names) - 1}")
    print(f"  {'method (3 views)':<52}" + "".join(f"{name:>9}" for name in names)
          + f"{'mean':>9}{'first s':>9}{'later s':>9}")
    for method in methods:
        values = [table[method][name] for name in names]
        times = [seconds[method][name] for name in names]
        print(f"  {method:<52}" + "".join(f"{v:>9.2f}" for v in values) + f"{np.mean(values):>9.2f}"
              f"{times[0]:>9.2f}{np.median(times[1:]):>9.2f}")
    ratio = {name: table[FIT_LABEL][name] / table[PEER_LABEL][name] for name in names}
    mean_fit = float(np.mean([table[FIT_LABEL][name] for name in names]))
    ratio_met = all(r <= RATIO_BAR for r in ratio.values())
    mean_met = mean_fit <= MEAN_BAR_PX
    verdict = {True: "met", False: "not met"}
    print("  fitted landmarks / Pose2Sim: " + ", ".join(f"{n} {r:.3f}" for n, r in ratio.items()))
    print(f"  issue 21 bars: every view <= {RATIO_BAR} x Pose2Sim: {verdict[ratio_met]}; mean {mean_fit:.2f} <= "
          f"{MEAN_BAR_PX:g} px: {verdict[mean_met]}")
    command = " ".join(["python", "benchmarks/peer_pose2sim.py", *(sys.argv[1:] if argv is None else argv)])
    result = {"benchmark": "peer_pose2sim", "command": command,
              "machine": info, "peer": {"package": PEER, "version": installed, "pose_model": POSE_MODEL,
                                        "config_changes": config_changes(keypoints.fps)},
              "data": {"sequence": args.data.name, "views": names, "frames": keypoints.num_frames,
                       "fps": keypoints.fps},
              "measure": "median px in the held-out view over body landmarks 11-32 with confidence > 0.5 that every "
                         "method places", "landmarks_per_view": counts, "table_px": table, "wall_s": seconds,
              "fitted_over_pose2sim": ratio,
              "issue_21_bars": {"every_view_ratio_at_most": RATIO_BAR, "every_view_met": ratio_met,
                                "mean_px_at_most": MEAN_BAR_PX, "mean_met": mean_met},
              "notes": {held: view.notes for held, view in views.items()}}
    print(f"wrote {_common.write_json(result, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
