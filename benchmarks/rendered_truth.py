"""Truth measured through the real detector: render known bodies, detect them with MediaPipe, fit, compare.

Each body is a shape of the bundled open model of its sex (``load_model(gender=...)`` where the male and female
files load, else the neutral model; ``--gender``) chosen by its stature and waist girth (the smallest betas, in the
unit-variance PCA, whose zero-pose mesh has them: the most probable body of the population with those
measurements), moved by the synthetic motion generator (``smplx_jax.evaluation.synthetic_motion``, the demo's),
and rendered with the project's rasteriser (``smplx_jax.viz.render_mesh``: z-buffer, Lambert shading, per-vertex
clothing colours) in a ring of cameras like the demo's (``ring_cameras``: jittered poses, small lens distortion).
Every body gets one scene variation (background, light, clothing, camera distance), so that the figure is not one
lucky picture. The views are written as H.264 videos (``smplx_jax.viz.VideoWriter``) and detected by
``smplx_jax.detect.detect_videos`` (MediaPipe Holistic, as ``smplx-jax detect``), then fitted by ``smplx_jax.fit``
with the default ``FitConfig``.

Figures per body:
- detected view-frames: view-frames in which Holistic found a body;
- detection px: median over the confident (visibility > 0.5) body landmarks of the distance from the detection to
  the truth's mapped landmark (the model's MediaPipe map on the true mesh, projected with the true camera);
- MPJPE / PA-MPJPE: the 55 kinematic joints, world coordinates, no alignment / per-frame similarity Procrustes
  (``smplx_jax.evaluation.evaluate``);
- shape mm: the mean vertex distance between the fitted betas' zero-pose mesh and the true betas', both with zero
  pose and zero translation, not aligned (the JSON also has it after removing the mean offset);
- stature and waist of both zero-pose meshes (``body_measurements``).

    python benchmarks/rendered_truth.py [--quick] [--bodies average tall ...] [--frames 30] [--views 4]
                                        [--gender auto|neutral|male|female] [--work DIR [--reuse]] [--cache]
                                        [--set FIELD=VALUE ...] [--diagnose]
                                        [--sheet docs/rendered_truth.png] [--out benchmarks/results/rendered_truth.json]

About 8 minutes for the seven bodies on a loaded 2-core machine (load average 5-12), of which detection is half and
the first fit's compile one minute (later fits take 2-5 s). ``--work DIR --reuse`` takes the videos and detections
of an earlier run with ``--work DIR`` (the truth is recomputed: it is seeded), so that FitConfig variants
(``--set shape_reg_scale=3 --set landmark_offsets=false``) cost only the fits. ``--diagnose`` adds where the error
sits (``_truth_diagnosis.py``): MPJPE per joint group and after each alignment (pelvis, centroid, rigid, one scale,
similarity), the detector's gap per body landmark in its joint's frame (the triangulated detections minus the true
mapped landmark, what the learnt landmark offsets should absorb) beside the offsets the fit learnt, and an oracle fit
given each body's measured gap as fixed offsets.
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _cache  # noqa: E402

CACHE = _cache.configure()  # before jax and smplx_jax are imported: the persistent cache off unless --cache

import _common  # noqa: E402
import cv2  # noqa: E402
import numpy as np  # noqa: E402

import smplx_jax  # noqa: E402
from smplx_jax.evaluation import evaluate, ring_cameras, synthetic_motion  # noqa: E402
from smplx_jax.evaluation._numpy_forward import keypoints_np, pose_np  # noqa: E402
from smplx_jax.model import FIELDS, tables  # noqa: E402
from smplx_jax.viz import Light, VideoWriter, draw_keypoints, noise_background, put_label, render_mesh, tile_views  # noqa: E402
from smplx_jax.viz._render import mesh_normals  # noqa: E402

FULL = {"frames": 30, "views": 4, "bodies": None}
QUICK = {"frames": 20, "views": 4, "bodies": ["average", "heavy", "child"]}
FPS = 30.0
IMAGE_SIZE = (720, 1280)
"""Portrait width x height of the rendered views, pixels (the shared real sequence is 1080 x 1920)."""
FOCAL_RANGE = (1000.0, 1150.0)
"""Focal lengths (px), drawn per camera: an adult 3.5 m away is about 500 px tall, a child 2.6 m away about 480."""
CAMERA_RADIUS_M = 3.5
VIDEO_CRF = 16
"""libx264 quality of the rendered videos (visually lossless; the detector sees the render, not the codec)."""
CONFIDENT = 0.5
"""Body landmarks whose MediaPipe visibility exceeds this enter the detection error."""
SHAPE_SOLVE_STEPS = 4
"""Newton-chord steps of `solve_shape` (one Jacobian at the model's mean, re-measured each step)."""
BARS_MM = {"mpjpe_mm": 10.0, "shape_mm": 15.0}
"""Issue 21's bars for each adult body: MPJPE of the 55 joints, zero-pose shape error."""
PLAIN_BACKGROUND = (46, 40, 36)  # BGR, the demo's dark grey-blue
EYE_RADIUS_M = 0.011
"""Vertices this close to an eye's surface point are painted dark (pupils: a face the face detector can read)."""
SHEET_CELL = (180, 240)
"""Width x height of one view in the contact sheet (a crop around the body)."""
HEAD_ABOVE_NOSE = 0.1
"""The crop reaches this fraction of the detections' height above the highest one (the top of the head)."""


@dataclasses.dataclass(frozen=True)
class Scene:
    """How one body is shown: the varied setting and the clothing."""

    name: str
    """What is varied, for the table."""
    background: str = "plain"
    """"plain" (``PLAIN_BACKGROUND``) or "noise" (`noise_background`, seeded per view)."""
    light: Light | None = None
    """A directional light (world, Z up); None: a light at each camera."""
    radius_m: float = CAMERA_RADIUS_M
    """Distance of the cameras from the ring's centre, metres."""
    shirt: tuple[int, int, int] = (150, 90, 40)
    """BGR of the torso and upper arms."""
    trousers: tuple[int, int, int] = (60, 50, 45)
    """BGR of the pelvis and legs."""
    skin: tuple[int, int, int] = (140, 170, 210)
    """BGR of the head, forearms and hands."""
    shoes: tuple[int, int, int] = (30, 30, 30)


@dataclasses.dataclass(frozen=True)
class Body:
    """One rendered subject: a target shape, its sex, a scene and a motion seed."""

    name: str
    stature_m: float
    """Target stature of the zero-pose mesh."""
    waist_m: float
    """Target waist girth of the zero-pose mesh."""
    sex: str
    """"male" or "female" (the model variant used where `load_model` has ``gender``; else the neutral model)."""
    scene: Scene
    seed: int
    """Motion and camera seed."""
    adult: bool = True
    """Whether the issue's bars apply (the child's figure is stated, not held to them)."""


BODIES = (
    Body("average", 1.72, 0.80, "male", Scene("plain background, camera light (the demo's)"), 0),
    Body("tall", 1.90, 0.84, "male", Scene("noise background", background="noise", shirt=(60, 140, 60)), 1),
    Body("short", 1.55, 0.72, "female",
         Scene("side light, low ambient", light=Light((1.0, 0.3, -0.4), intensity=1.1, ambient=0.15),
               shirt=(80, 80, 190), trousers=(120, 100, 70), skin=(110, 140, 190)), 2),
    Body("slim", 1.78, 0.66, "male",
         Scene("dim light, dark clothes", light=Light((-0.3, 0.8, -0.5), intensity=0.55, ambient=0.2),
               shirt=(50, 45, 40), trousers=(35, 35, 35), skin=(60, 85, 120)), 3),
    Body("heavy", 1.70, 1.02, "male",
         Scene("far cameras (5 m)", radius_m=5.0, shirt=(200, 200, 200), trousers=(140, 90, 50)), 4),
    Body("child", 1.20, 0.56, "female",
         Scene("near cameras (2.6 m), bright clothes", radius_m=2.6, shirt=(40, 200, 230), trousers=(170, 60, 150)),
         5, adult=False),
    Body("stocky", 1.62, 0.92, "female",
         Scene("noise background, light from above", background="noise",
               light=Light((0.2, -0.3, -1.0), intensity=1.2, ambient=0.3), shirt=(30, 30, 160),
               trousers=(90, 130, 150), skin=(90, 120, 170)), 6),
)
BODY_NAMES = tuple(body.name for body in BODIES)

SKIN_JOINTS = ("neck", "head", "jaw", "left_eye_smplhf", "right_eye_smplhf", "left_elbow", "right_elbow",
               "left_wrist", "right_wrist")
TROUSER_JOINTS = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee")
SHOE_JOINTS = ("left_ankle", "right_ankle", "left_foot", "right_foot")
"""Clothing by skinning joint: the rest (spine, collars, shoulders) wear the shirt; the fingers are skin."""


# --------------------------------------------------------------------------------------------------------------------
# Shapes


def _measurements():
    """``(body_measurements, girth_sensitivity)`` from the model floor (stature and girths of a zero-pose body)."""
    try:
        from smplx_jax.model import body_measurements, girth_sensitivity  # type: ignore[attr-defined]
    except ImportError:
        from smplx_jax.model._measure import body_measurements, girth_sensitivity
    return body_measurements, girth_sensitivity


STATURE, WAIST = 0, 2
"""Rows of ``girth_sensitivity``'s measurements (stature, chest, waist, hip) that `solve_shape` targets."""


def solve_shape(model, stature_m: float, waist_m: float, mean_and_jacobian) -> np.ndarray:
    """The smallest betas (B,) whose zero-pose mesh has this stature and waist girth.

    Newton-chord: the Jacobian of (stature, waist) at the model's mean (``girth_sensitivity``) is kept, and each
    step moves the betas by its minimum-norm solution for the remaining gap, measured on the mesh; with
    unit-variance betas the minimum norm is the most probable body of the population with these measurements.
    """
    body_measurements, _ = _measurements()
    mean, jacobian = mean_and_jacobian
    rows = jacobian[[STATURE, WAIST]]  # (2, B)
    target = np.array([stature_m, waist_m])
    betas = np.zeros(model.num_betas)
    current = mean[[STATURE, WAIST]]
    for _ in range(SHAPE_SOLVE_STEPS):
        betas = betas + np.linalg.pinv(rows) @ (target - current)
        current = body_measurements(model, betas).as_array()[[STATURE, WAIST]]
    return betas


def rest_mesh(model, betas: np.ndarray) -> np.ndarray:
    """Zero-pose, zero-translation vertices (V, 3) of a shape, float64."""
    shapedirs = np.asarray(model.shapedirs, np.float64)[..., : len(betas)]
    return np.asarray(model.v_template, np.float64) + shapedirs @ np.asarray(betas, np.float64)


def shape_error_mm(model, fitted: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Mean vertex distance (mm) of the two zero-pose meshes: as they are, and after removing the mean offset."""
    difference = rest_mesh(model, fitted) - rest_mesh(model, truth)
    centred = difference - difference.mean(axis=0)
    return (1000.0 * float(np.linalg.norm(difference, axis=1).mean()),
            1000.0 * float(np.linalg.norm(centred, axis=1).mean()))


def load_models(bodies, gender_option: str) -> tuple[dict, str]:
    """The model per sex the bodies need, and a note on what was used.

    ``auto``: each body's sex where ``load_model`` has ``gender=`` and its variants load, else the neutral model for
    every body; ``neutral``: the neutral model; ``male`` / ``female``: that variant for every body (an error if it
    cannot be loaded)."""
    has_gender = "gender" in inspect.signature(smplx_jax.load_model).parameters
    neutral_note = "neutral model for every body"
    if gender_option == "neutral":
        model = smplx_jax.load_model()
        return {sex: model for sex in ("male", "female")}, neutral_note
    if not has_gender:
        if gender_option != "auto":
            raise ValueError(f"--gender {gender_option}: this checkout's smplx_jax.load_model has no gender "
                             "argument; expected --gender auto or neutral")
        model = smplx_jax.load_model()
        return ({sex: model for sex in ("male", "female")},
                neutral_note + " (this checkout's load_model has no gender= yet)")
    sexes = {body.sex for body in bodies} if gender_option == "auto" else {gender_option}
    try:
        models = {sex: smplx_jax.load_model(gender=sex) for sex in sexes}  # type: ignore[call-arg]
    except FileNotFoundError as error:
        if gender_option != "auto":
            raise ValueError(f"--gender {gender_option}: {error}") from None
        model = smplx_jax.load_model()
        return ({sex: model for sex in ("male", "female")},
                neutral_note + " (load_model(gender=...) exists but its male/female files are not built here)")
    if gender_option != "auto":
        return {sex: models[gender_option] for sex in ("male", "female")}, f"the {gender_option} model for every body"
    return models, "each body's own sex (male / female models)"


# --------------------------------------------------------------------------------------------------------------------
# Rendering


def clothing_colors(model, scene: Scene, rest: np.ndarray) -> np.ndarray:
    """(V, 3) BGR per vertex: each joint's garment colour blended by the skinning weights, dark pupils."""
    joint_colors = np.tile(np.asarray(scene.shirt, np.float64), (tables.NUM_JOINTS, 1))
    for names, color in ((SKIN_JOINTS, scene.skin), (TROUSER_JOINTS, scene.trousers), (SHOE_JOINTS, scene.shoes)):
        joint_colors[[tables.JOINT_INDEX[n] for n in names]] = color
    joint_colors[list(tables.LEFT_HAND_JOINTS + tables.RIGHT_HAND_JOINTS)] = scene.skin
    colors = np.asarray(model.weights, np.float64) @ joint_colors  # (V, 55) @ (55, 3)
    extra = np.asarray(model.extra_vertex_ids)
    for name in ("left_eye", "right_eye"):
        eye = rest[extra[tables.JOINT_INDEX[name] - tables.NUM_JOINTS]]
        colors[np.linalg.norm(rest - eye, axis=1) < EYE_RADIUS_M] = (35, 30, 30)
    return colors


def backgrounds(scene: Scene, views: int, seed: int) -> list[np.ndarray]:
    width, height = IMAGE_SIZE
    if scene.background == "noise":
        return [noise_background((height, width), seed=seed * 100 + view, base=(120, 125, 130), contrast=70.0)
                for view in range(views)]
    return [np.full((height, width, 3), PLAIN_BACKGROUND, np.uint8) for _ in range(views)]


def camera_arrays(cameras, view: int) -> tuple[np.ndarray, ...]:
    return tuple(np.asarray(getattr(cameras, name)[view], np.float64) for name in ("K", "dist", "R", "t"))


@dataclasses.dataclass(frozen=True)
class ViewJob:
    """One view's video: what a render worker needs."""

    path: Path
    camera: tuple[np.ndarray, ...]
    """K, dist, R, t (float64)."""
    background: np.ndarray
    vertices: np.ndarray
    """(F, V, 3) world metres."""
    faces: np.ndarray
    colors: np.ndarray
    light: Light | None
    keep_frame: int


def render_view(job: ViewJob) -> np.ndarray:
    """Render every frame of one view into its video; returns frame ``keep_frame`` (for the contact sheet)."""
    kept = job.background
    with VideoWriter(job.path, FPS, crf=VIDEO_CRF) as writer:
        for frame, points in enumerate(job.vertices):
            image = render_mesh(job.background, points, job.faces, *job.camera, alpha=1.0,
                                normals=mesh_normals(points, job.faces), light=job.light, vertex_colors=job.colors)
            writer.write(image)
            if frame == job.keep_frame:
                kept = image
    return kept


def render_videos(model, cameras, vertices: np.ndarray, colors: np.ndarray, scene: Scene, folder: Path,
                  seed: int, keep_frame: int) -> tuple[list[Path], list[np.ndarray]]:
    """Render every frame in every view into ``folder/<camera>.mp4``, the views in parallel processes (one per
    core); returns the paths and frame ``keep_frame`` of each view."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    faces = np.asarray(model.faces, np.int64)
    views = len(cameras.names)
    backdrops = backgrounds(scene, views, seed)
    jobs = [ViewJob(folder / f"{name}.mp4", camera_arrays(cameras, view), backdrops[view], vertices, faces, colors,
                    scene.light, keep_frame) for view, name in enumerate(cameras.names)]
    workers = min(views, os.cpu_count() or 1)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        kept = list(pool.map(render_view, jobs))
    return [job.path for job in jobs], kept


# --------------------------------------------------------------------------------------------------------------------
# Truth and errors


def project(cameras, points: np.ndarray) -> np.ndarray:
    """World points (F, N, 3) -> pixels (C, F, N, 2) with OpenCV's model (what the renderer used)."""
    out = []
    for view in range(len(cameras.names)):
        K, dist, R, t = camera_arrays(cameras, view)
        rvec, _ = cv2.Rodrigues(R)
        pixels, _ = cv2.projectPoints(np.nan_to_num(points.reshape(-1, 3)), rvec, t, K, dist)
        out.append(pixels.reshape(points.shape[:-1] + (2,)))
    return np.stack(out)


def detection_error(body: np.ndarray, truth: np.ndarray) -> tuple[int, float, int]:
    """Detected view-frames, the median px error of confident body landmarks with a truth, and how many those are.

    body: (C, F, 33, 3) detections (x, y, visibility); truth: (C, F, 33, 2) pixels, NaN where the model has no
    counterpart."""
    detected = int((body[..., 2] > 0).any(axis=-1).sum())
    usable = (body[..., 2] > CONFIDENT) & np.isfinite(truth).all(axis=-1)
    errors = np.linalg.norm(body[..., :2] - np.nan_to_num(truth), axis=-1)[usable]
    return detected, float(np.median(errors)) if errors.size else float("nan"), int(errors.size)


# --------------------------------------------------------------------------------------------------------------------
# One body


def run_body(body: Body, model, sensitivity, args, work: Path) -> tuple[dict, list[np.ndarray], np.ndarray]:
    """Render, detect, fit and score one body; returns its row, the kept frame of each view and its detections."""
    from smplx_jax.detect import detect_videos

    body_measurements, _ = _measurements()
    timings = {}
    began = time.perf_counter()
    betas = solve_shape(model, body.stature_m, body.waist_m, sensitivity)
    truth_measured = body_measurements(model, betas)
    params = synthetic_motion(model, args.frames, fps=FPS, seed=body.seed, betas=betas)
    arrays = {k: np.asarray(getattr(params, k), np.float64) for k in FIELDS}
    joints, landmarks, _ = keypoints_np(model, arrays)  # (F, 127, 3), (F, 553, 3)
    vertices = pose_np(model, arrays, np.arange(model.num_vertices))[1]
    cameras = ring_cameras(args.views, radius=body.scene.radius_m, image_size=IMAGE_SIZE, focal_range=FOCAL_RANGE,
                           seed=body.seed, dtype=model.dtype)
    colors = clothing_colors(model, body.scene, rest_mesh(model, betas))
    folder = work / body.name
    folder.mkdir(parents=True, exist_ok=True)
    timings["truth_s"] = time.perf_counter() - began

    keep = args.frames // 2
    reused = args.reuse and (folder / "keypoints.npz").is_file()
    if reused:  # the videos and detections of an earlier run with the same bodies, frames and views
        keypoints = reuse_detections(folder, cameras, args.frames)
        kept = [read_frame(folder / f"{name}.mp4", keep) for name in cameras.names]
        timings["render_s"] = timings["detect_s"] = 0.0
    else:
        start = time.perf_counter()
        videos, kept = render_videos(model, cameras, vertices, colors, body.scene, folder, body.seed, keep)
        timings["render_s"] = time.perf_counter() - start

        start = time.perf_counter()
        summary = detect_videos(videos, folder / "keypoints.npz", show_progress=False)
        timings["detect_s"] = time.perf_counter() - start
        keypoints = summary.keypoints
    truth_px = project(cameras, landmarks[:, : keypoints.body.shape[2]])
    detected, detection_px, counted = detection_error(np.asarray(keypoints.body, np.float64), truth_px)

    start = time.perf_counter()
    result = smplx_jax.fit(model, cameras, keypoints, args.fit_config)
    timings["fit_s"] = time.perf_counter() - start
    metrics = evaluate(result.joints, joints, fps=FPS)["groups"]["body"]
    fitted_betas = np.asarray(result.betas, np.float64)
    shape_mm, shape_centred_mm = shape_error_mm(model, fitted_betas, betas)
    fitted_measured = body_measurements(model, fitted_betas)
    bars = (metrics["mpjpe_mm"] <= BARS_MM["mpjpe_mm"]) and (shape_mm <= BARS_MM["shape_mm"])
    row = {
        "body": body.name, "sex": body.sex, "model": model.name,
        "model_gender": getattr(model, "gender", "neutral"), "adult": body.adult,
        "shape": f"{truth_measured.stature_m:.2f} m, waist {truth_measured.waist_m:.2f} m",
        "scene": body.scene.name, "seed": body.seed, "camera_names": list(cameras.names),
        "view_frames": args.views * args.frames, "detected": detected,
        "detected_text": f"{detected}/{args.views * args.frames}",
        "detection_px": detection_px, "detection_points": counted,
        "mpjpe_mm": metrics["mpjpe_mm"], "pa_mpjpe_mm": metrics["pa_mpjpe_mm"],
        "shape_mm": shape_mm, "shape_centred_mm": shape_centred_mm,
        "stature_true_m": truth_measured.stature_m, "stature_fit_m": fitted_measured.stature_m,
        "waist_true_m": truth_measured.waist_m, "waist_fit_m": fitted_measured.waist_m,
        "chest_true_m": truth_measured.chest_m, "chest_fit_m": fitted_measured.chest_m,
        "hip_true_m": truth_measured.hip_m, "hip_fit_m": fitted_measured.hip_m,
        "stature_text": f"{truth_measured.stature_m:.3f}/{fitted_measured.stature_m:.3f}",
        "waist_text": f"{truth_measured.waist_m:.2f}/{fitted_measured.waist_m:.2f}",
        "betas_true": betas, "betas_fit": fitted_betas,
        "beta_error_max": float(np.abs(fitted_betas - betas).max()),
        "beta_fit_abs_max": float(np.abs(fitted_betas).max()),
        "reprojection_px": float(np.nanmedian(result.reprojection_error_px)),
        "quality": str(getattr(result.quality, "verdict", "")),
        "bars_met": bool(bars) if body.adult else None,
        "reused_detections": reused,
        **timings,
    }
    if args.diagnose:
        row["diagnosis"] = diagnose(model, cameras, keypoints, result, joints, landmarks, arrays, betas, args)
    body_detections = np.asarray(keypoints.body, np.float64)[:, keep]
    return row, kept, body_detections


def reuse_detections(folder: Path, cameras, frames: int):
    """The detections an earlier run wrote into ``folder`` (``--reuse``), checked against this run's rig."""
    from smplx_jax.io import load_keypoints

    keypoints = load_keypoints(folder / "keypoints.npz")
    if tuple(keypoints.camera_names) != tuple(cameras.names) or keypoints.num_frames != frames:
        raise ValueError(f"{folder / 'keypoints.npz'}: cameras {list(keypoints.camera_names)} x "
                         f"{keypoints.num_frames} frames, expected {list(cameras.names)} x {frames} (--reuse needs "
                         "the --views and --frames of the run that wrote it)")
    return keypoints


def read_frame(path: Path, index: int) -> np.ndarray:
    """Frame ``index`` of a video (for the contact sheet of a ``--reuse`` run)."""
    capture = cv2.VideoCapture(str(path))
    try:
        capture.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = capture.read()
    finally:
        capture.release()
    if not ok:
        raise ValueError(f"{path}: cannot read frame {index}")
    return image


def fit_config(settings: list[str]) -> "smplx_jax.FitConfig":
    """The default FitConfig with ``FIELD=VALUE`` settings (``--set``): float, int, bool and str fields, tuples
    comma-separated (``body_keypoint_weights=0.5,0.2,...``)."""
    config = smplx_jax.FitConfig()
    kinds = {field.name: str(field.type) for field in dataclasses.fields(config)}
    changes: dict = {}
    for setting in settings:
        name, sep, text = setting.partition("=")
        if not sep or name not in kinds:
            raise ValueError(f"--set {setting}: expected FIELD=VALUE with a FitConfig field ({', '.join(kinds)})")
        kind = kinds[name]
        try:
            if kind == "bool":
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                changes[name] = text.lower() in ("true", "1")
            elif kind in ("float", "int", "str"):
                changes[name] = {"float": float, "int": int, "str": str}[kind](text)
            elif kind in ("tuple[float, ...]", "tuple[int, ...]"):  # comma-separated
                item = float if "float" in kind else int
                changes[name] = tuple(item(part) for part in text.split(",") if part.strip())
            else:
                raise ValueError(f"--set {setting}: FitConfig.{name} is {kind}; --set takes float, int, bool, str "
                                 "and comma-separated tuple fields")
        except ValueError as error:
            if str(error).startswith("--set"):
                raise
            raise ValueError(f"--set {setting}: '{text}' is not {'an' if kind == 'int' else 'a'} {kind}") from None
    return dataclasses.replace(config, **changes)


def diagnose(model, cameras, keypoints, result, joints, landmarks, arrays, betas, args) -> dict:
    """``--diagnose``: per joint group, after each alignment, the detector's gap per landmark, and the fit with that
    gap given as fixed offsets (``_truth_diagnosis``)."""
    import _truth_diagnosis as diagnosis

    rotations = pose_np(model, arrays, np.arange(0))[2]  # (F, 55, 3, 3)
    cameras = cameras.select(keypoints.camera_names)
    gaps = diagnosis.landmark_gaps(model, cameras, np.asarray(keypoints.body, np.float64), landmarks, rotations,
                                   result.landmark_offsets, result.landmarks, CONFIDENT)
    out = {"joints": diagnosis.joint_diagnosis(result.joints, joints), **gaps}
    start = time.perf_counter()
    oracle = smplx_jax.fit(model, cameras, keypoints, args.fit_config,
                           landmark_offsets=diagnosis.oracle_offsets(gaps, args.fit_config.landmark_offset_landmarks))
    oracle_metrics = evaluate(oracle.joints, joints, fps=FPS)["groups"]["body"]
    out["oracle"] = {"mpjpe_mm": oracle_metrics["mpjpe_mm"], "pa_mpjpe_mm": oracle_metrics["pa_mpjpe_mm"],
                     "shape_mm": shape_error_mm(model, np.asarray(oracle.betas, np.float64), betas)[0],
                     "stature_fit_m": _measurements()[0](model, np.asarray(oracle.betas, np.float64)).stature_m,
                     "joints": diagnosis.joint_diagnosis(oracle.joints, joints),
                     "fit_s": time.perf_counter() - start}
    return out


def print_diagnosis(rows: list[dict]) -> None:
    """The ``--diagnose`` tables: joints by group and alignment, the landmark gaps over the bodies, the oracle."""
    import _truth_diagnosis as diagnosis
    from smplx_jax.landmarks import BODY_LANDMARK_NAMES

    print()
    print("Where the joint error sits (mm, mean over frames): MPJPE of the 55 joints, of pelvis + 21 body joints, "
          "then after removing per frame the pelvis offset, the centroid, the rigid motion, one sequence scale "
          "(true/fit), the similarity (PA); per group; worst joints")
    groups = list(diagnosis.JOINT_GROUPS)
    table = []
    for row in rows:
        d = row["diagnosis"]["joints"]
        table.append({"body": row["body"], **{k: d[k] for k in ("mpjpe_mm", "body22_mm", "root_relative_mm",
                      "centred_mm", "rigid_mm", "scaled_mm", "pa_mm", "scale_true_over_fit")},
                      **{g: d["groups_mm"][g] for g in groups}, "worst": ", ".join(d["worst"][:3])})
    print(_common.format_table(table, [
        ("body", "body", "s"), ("55 joints", "mpjpe_mm", ".1f"), ("body 22", "body22_mm", ".1f"),
        ("root-free", "root_relative_mm", ".1f"), ("centred", "centred_mm", ".1f"), ("rigid", "rigid_mm", ".1f"),
        ("scaled", "scaled_mm", ".1f"), ("PA", "pa_mm", ".1f"), ("scale", "scale_true_over_fit", ".3f")]
        + [(g, g, ".1f") for g in groups] + [("worst", "worst", "s")]))
    print()
    print("Detector gap per body landmark (mm, in the true frame of its joint: x the body's left, y up, z forward): "
          "triangulated detections minus the true mapped landmark, mean over frames and bodies; its spread across "
          "bodies and over frames (RMS); the fit's learnt offsets (mean over bodies); the fit's landmarks' mean "
          "distance from the truth")
    print(_common.format_table(diagnosis.landmark_table([r["diagnosis"] for r in rows], BODY_LANDMARK_NAMES),
                               diagnosis.LANDMARK_COLUMNS))
    print()
    print("Oracle: the same fit with each body's measured mean gap given as fixed landmark offsets")
    print(_common.format_table([{"body": r["body"], "mpjpe": r["mpjpe_mm"], "shape": r["shape_mm"],
                                 "stature": r["stature_text"], **{f"o_{k}": v for k, v in
                                                                  r["diagnosis"]["oracle"].items()
                                                                  if not isinstance(v, dict)}} for r in rows], [
        ("body", "body", "s"), ("MPJPE mm", "mpjpe", ".1f"), ("shape mm", "shape", ".1f"),
        ("stature true/fit", "stature", "s"), ("oracle MPJPE mm", "o_mpjpe_mm", ".1f"),
        ("oracle PA mm", "o_pa_mpjpe_mm", ".1f"), ("oracle shape mm", "o_shape_mm", ".1f"),
        ("oracle stature m", "o_stature_fit_m", ".3f")]))


def direction_table(models: dict, rows: list[dict]) -> str:
    """Which shape directions go wrong: per body, the fitted minus the true betas, each component's share of the
    zero-pose vertex error (mm: mean vertex distance moved by that component's error alone, in the body's own model:
    ``models[row["sex"]]``), and the girths."""
    table = []
    for row in rows:
        shapedirs = np.asarray(models[row["sex"]].shapedirs, np.float64)
        error = np.asarray(row["betas_fit"]) - np.asarray(row["betas_true"])
        # v k: vertex v moved by component k's error, mean over vertices of its length
        moved = 1000.0 * np.linalg.norm(shapedirs[..., : len(error)] * error, axis=1).mean(axis=0)
        line = {"body": row["body"]}
        for k, (value, mm) in enumerate(zip(error, moved)):
            line[f"b{k}"] = f"{value:+.2f} ({mm:.0f})"
        for name in ("chest", "waist", "hip"):
            line[name] = f"{row[f'{name}_true_m']:.2f}/{row[f'{name}_fit_m']:.2f}"
        table.append(line)
    columns = [("body", "body", "s")] + [(f"Δβ{k} (mm)", f"b{k}", "s") for k in range(len(error))] + [
        (f"{name} m true/fit", name, "s") for name in ("chest", "waist", "hip")]
    return _common.format_table(table, columns)


# --------------------------------------------------------------------------------------------------------------------
# Contact sheet


def crop_box(image_size, pixels: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, w, h) around the points (N, 2), padded, in the sheet cell's aspect, inside the image."""
    width, height = image_size
    (x0, y0), (x1, y1) = np.nanmin(pixels, axis=0), np.nanmax(pixels, axis=0)
    y0 -= HEAD_ABOVE_NOSE * (y1 - y0)  # the detections stop at the eyes; the crown lies above
    box_h = min(height, max((y1 - y0) * 1.25, (x1 - x0) * 1.25 * SHEET_CELL[1] / SHEET_CELL[0]))
    box_w = box_h * SHEET_CELL[0] / SHEET_CELL[1]
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    left = int(np.clip(cx - box_w / 2, 0, max(0, width - box_w)))
    top = int(np.clip(cy - box_h / 2, 0, max(0, height - box_h)))
    return left, top, int(box_w), int(box_h)


def sheet_row(name: str, camera_names, frames: list[np.ndarray], detections: np.ndarray) -> list[np.ndarray]:
    """One body's cells: each view's kept frame cropped around the detections (what MediaPipe saw), the confident
    body landmarks in green."""
    cells = []
    for view, image in enumerate(frames):
        points = detections[view]
        found = points[:, 2] > CONFIDENT
        image = draw_keypoints(image, points[:, :2], points[:, 2], (0, 220, 0), threshold=CONFIDENT, radius=3)
        box = crop_box(IMAGE_SIZE, points[found, :2]) if found.sum() >= 3 else (0, 0, *IMAGE_SIZE)
        x0, y0, w, h = box
        cell = cv2.resize(image[y0 : y0 + h, x0 : x0 + w], SHEET_CELL, interpolation=cv2.INTER_AREA)
        cells.append(put_label(cell, f"{name} {camera_names[view]}", scale=0.45))
    return cells


def write_sheet(path: Path, cells: list[np.ndarray], columns: int) -> None:
    from smplx_jax.io import atomic_write

    with atomic_write(path) as temp:
        if not cv2.imwrite(str(temp), tile_views(cells, columns=columns)):
            raise ValueError(f"{path}: OpenCV could not write the PNG")


# --------------------------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 bodies (average, heavy, child), 20 frames")
    parser.add_argument("--bodies", nargs="+", choices=BODY_NAMES, help=f"bodies to run (default all: "
                        f"{' '.join(BODY_NAMES)})")
    parser.add_argument("--frames", type=int, help="frames per body (default 30, quick 20)")
    parser.add_argument("--views", type=int, help="cameras in the ring (default 4)")
    parser.add_argument("--gender", choices=("auto", "neutral", "male", "female"), default="auto",
                        help="auto: each body's sex where load_model(gender=...) loads, else the neutral model "
                        "(default); neutral, male, female: that model for every body")
    parser.add_argument("--work", type=Path, default=None, help="folder for the videos and detections (default a "
                        "temporary one, removed at the end)")
    parser.add_argument("--sheet", type=Path, default=None, help="write a contact sheet PNG of the renders")
    parser.add_argument("--reuse", action="store_true", help="with --work: take each body's videos and detections "
                        "from an earlier run's work folder where they exist (same --frames and --views)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a FitConfig field for "
                        "the fit (repeatable; float, int, bool, str, tuples comma-separated), e.g. --set "
                        "shape_reg_scale=3")
    parser.add_argument("--diagnose", action="store_true", help="also print where the error sits: joint groups, "
                        "alignments, the detector's gap per landmark, and a fit given that gap (one more fit per "
                        "body)")
    parser.add_argument(_cache.FLAG, action="store_true", help=_cache.HELP)
    parser.add_argument("--out", type=Path, default=_common.RESULTS / "rendered_truth.json")
    args = parser.parse_args(argv)
    _common.fill_defaults(args, QUICK, FULL)
    if args.frames < 3:
        raise SystemExit(f"rendered_truth.py: error: --frames {args.frames}: expected at least 3")
    if args.views < 2:
        raise SystemExit(f"rendered_truth.py: error: --views {args.views}: expected at least 2")
    if args.reuse and args.work is None:
        raise SystemExit("rendered_truth.py: error: --reuse needs --work DIR (the folder of an earlier run)")
    bodies = [b for b in BODIES if args.bodies is None or b.name in args.bodies]
    try:
        args.fit_config = fit_config(args.set)
    except ValueError as error:
        raise SystemExit(f"rendered_truth.py: error: {error}") from None
    config_note = "default FitConfig" + (f" with {', '.join(args.set)}" if args.set else "")

    if CACHE:
        _cache.enable()
    info = _common.machine_info()
    began = time.perf_counter()
    try:
        models, model_note = load_models(bodies, args.gender)
    except ValueError as error:
        raise SystemExit(f"rendered_truth.py: error: {error}") from None
    _, girth_sensitivity = _measurements()
    sensitivities = {id(m): girth_sensitivity(m) for m in {id(m): m for m in models.values()}.values()}
    print(f"rendered truth: {len(bodies)} bodies, {args.views} views x {args.frames} frames at {IMAGE_SIZE[0]}x"
          f"{IMAGE_SIZE[1]}; {model_note}; {config_note}; {_common.describe_machine(info)}", flush=True)

    work = Path(tempfile.mkdtemp(prefix="rendered_truth_")) if args.work is None else args.work
    work.mkdir(parents=True, exist_ok=True)
    rows, cells = [], []
    try:
        for body in bodies:
            model = models[body.sex]
            row, kept, detections = run_body(body, model, sensitivities[id(model)], args, work)
            rows.append(row)
            cells += sheet_row(body.name, row["camera_names"], kept, detections)
            print(f"  {body.name}: detected {row['detected_text']}, {row['detection_px']:.1f} px; MPJPE "
                  f"{row['mpjpe_mm']:.1f} mm, PA {row['pa_mpjpe_mm']:.1f} mm, shape {row['shape_mm']:.1f} mm; "
                  f"stature {row['stature_text']} m (render {row['render_s']:.0f} s, detect {row['detect_s']:.0f} s, "
                  f"fit {row['fit_s']:.0f} s)", flush=True)
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    elapsed = time.perf_counter() - began
    _common.finish(info)

    print()
    print(f"Rendered truth through MediaPipe Holistic, {args.views} views x {args.frames} frames, {IMAGE_SIZE[0]}x"
          f"{IMAGE_SIZE[1]} px, {model_note}, {config_note}")
    print(_common.describe_machine(info))
    table = [{**r, "bars": "-" if r["bars_met"] is None else ("yes" if r["bars_met"] else "no")} for r in rows]
    print(_common.format_table(table, [
        ("body", "body", "s"), ("model", "model_gender", "s"), ("shape", "shape", "s"), ("scene", "scene", "s"),
        ("detected", "detected_text", "s"), ("det px", "detection_px", ".1f"), ("MPJPE mm", "mpjpe_mm", ".1f"),
        ("PA-MPJPE mm", "pa_mpjpe_mm", ".1f"), ("shape mm", "shape_mm", ".1f"),
        ("stature m true/fit", "stature_text", "s"), ("waist m true/fit", "waist_text", "s"),
        ("max |β| fit", "beta_fit_abs_max", ".1f"), ("fit s", "fit_s", ".0f"), ("bars", "bars", "s")]))
    print(f"det px: median distance of the confident (> {CONFIDENT:g}) body detections from the truth's mapped "
          "landmarks; MPJPE/PA: 55 joints; shape: mean vertex distance of the zero-pose meshes (zero pose, zero "
          f"translation, not aligned); bars (adults): MPJPE <= {BARS_MM['mpjpe_mm']:g} mm and shape <= "
          f"{BARS_MM['shape_mm']:g} mm; fit s includes the first fit's compile")
    print(f"wall time {elapsed:.0f} s")
    print()
    print("Shape directions: fitted minus true betas, in brackets the mean vertex distance (mm) that component's "
          "error alone moves the zero-pose mesh")
    print(direction_table(models, rows))
    if args.sheet is not None:
        write_sheet(args.sheet, cells, args.views)
        print(f"wrote {args.sheet}")
    result = {
        "benchmark": "rendered truth", "machine": info, "quick": args.quick, "wall_s": elapsed,
        "problem": {"frames": args.frames, "views": args.views, "image_size": IMAGE_SIZE, "fps": FPS,
                    "focal_range_px": FOCAL_RANGE, "models": model_note, "video_crf": VIDEO_CRF,
                    "fit_config": dict(s.partition("=")[::2] for s in args.set)},
        "bars_mm": BARS_MM, "rows": rows,
    }
    print(f"wrote {_common.write_json(result, args.out)}")
    if args.diagnose:
        print_diagnosis(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
