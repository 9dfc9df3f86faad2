"""Import folders of OpenPose-style JSON (OpenPose, Pose2Sim, RTMPose / mmpose exports), one folder per camera, as
MediaPipe-layout `Keypoints`.

Layouts (`smplx_jax.io._openpose_table.LAYOUTS`): BODY_25 (+ the `face_keypoints_2d` and `hand_*_keypoints_2d`
fields when OpenPose ran with `--face --hand`), BODY_25B, OpenPose COCO-18, HALPE_26 (Pose2Sim's default), COCO-17,
COCO-WholeBody-133 (body, feet, iBUG-68 face and both hands inside `pose_keypoints_2d`) and BlazePose-33. The layout
is Pose2Sim's Config.toml `[pose] pose_model` when the project has one, else the one with that many keypoints, else
(BODY_25 or BODY_25B) the anatomy decides (`smplx_jax.io._openpose_layout`).
Frame files are the `*.json` of a camera folder named like most of them (OpenPose's `<video>_<frame>_keypoints.json`,
Pose2Sim's `<video>.<frame>.json`), paired across cameras by the number in their name (the last one); other JSON
files are left out with one warning naming them, and a frame a camera lacks is a miss. A person entry that is
empty (`{}`, Pose2Sim's association placeholder) or has an empty `pose_keypoints_2d` (OpenPose's) is no person. A
point written as NaN (or null), as Pose2Sim and Anipose write a missed point, is a miss: confidence 0, counted.
Warnings go to the `smplx_jax.io` logger (printed on stderr unless logging is set up otherwise). With several people
in a frame the one with the largest summed body confidence is kept (`person="best"`), or the given index in
`people`; Pose2Sim's `pose-associated/` folders keep the same person at the same index in every camera, so there the
default is index 0.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
from pathlib import Path

import numpy as np

from smplx_jax.io._openpose_table import (BODY_FROM_FACE70, FACE_FROM_IBUG68, LAYOUTS, NUM_IBUG, NUM_OPENPOSE_FACE,
                                          NUM_OPENPOSE_HAND, KeypointLayout)
from smplx_jax.landmarks import PART_SIZES, Keypoints

LAYOUT_CHOICES = ("auto", *LAYOUTS)
POSE_FIELD = "pose_keypoints_2d"
SIDE_FIELDS = {"face": ("face_keypoints_2d", (NUM_OPENPOSE_FACE, NUM_IBUG)),
               "left_hand": ("hand_left_keypoints_2d", (NUM_OPENPOSE_HAND,)),
               "right_hand": ("hand_right_keypoints_2d", (NUM_OPENPOSE_HAND,))}
"""Optional per-person fields: Holistic part -> (OpenPose field, accepted keypoint counts); empty means absent."""
POSE2SIM_FOLDER_SUFFIX = "_json"
"""Pose2Sim names each camera's folder `<video>_json`; the camera is called `<video>`."""


LOG = logging.getLogger("smplx_jax.io")
"""Where readers report what they repaired (NaN points read as misses): a warning line on stderr by default."""


def _natural_key(name: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


ASSOCIATED_FOLDER = "pose-associated"
"""Pose2Sim's person-association output, preferred to `pose/` in a trial folder (as its triangulation does)."""
POSE_FOLDER = "pose"


@dataclasses.dataclass(frozen=True)
class OpenPoseRead:
    """What `read_openpose` found: the keypoints and how they were read (for a command's summary)."""

    keypoints: Keypoints
    """The cameras' keypoints in MediaPipe Holistic layout."""
    folder: Path
    """The folder whose camera sub-folders were read (a trial's `pose-associated/` or `pose/`, or the one given)."""
    layout: KeypointLayout
    """The layout read."""
    layout_reason: str
    """How the layout was chosen: Config.toml, the keypoint count, the anatomy, or as asked."""
    person: str
    """Which person: "best (...)" or "index N (...)"."""
    people: int
    """Most people found in one file."""
    left_out: tuple[Path, ...]
    """JSON files that are not frame files (named unlike the rest of their folder)."""
    candidates: tuple[tuple[tuple[dict[str, np.ndarray], ...], ...], ...] | None = None
    """When files hold several people and the folder is not Pose2Sim's `pose-associated/` (nor `person="best"`):
    per camera, per frame, every person present, in the file's order, as Holistic parts (`to_holistic`), for
    `smplx_jax.io.associate_people` to choose across views; None otherwise."""

    def describe(self) -> str:
        """One line: the folder, layout and why, person."""
        return (f"keypoints {self.folder}: layout {self.layout.name} ({self.layout_reason}), person {self.person}"
                f"{f', {len(self.left_out)} non-frame files left out' if self.left_out else ''}")


def frame_files(camera_folder: Path) -> tuple[dict[int, Path], list[Path]]:
    """`({frame number: file}, left out)` for one camera folder: the JSON files named like most of them (their
    name with the last number replaced), numbered by that number; the others are left out."""
    files = sorted(camera_folder.glob("*.json"), key=lambda p: _natural_key(p.name))
    def pattern(path: Path) -> str | None:
        match = list(re.finditer(r"\d+", path.name))
        return None if not match else path.name[:match[-1].start()] + "#" + path.name[match[-1].end():]
    patterns = [pattern(path) for path in files]
    counted = [p for p in patterns if p is not None]
    if not counted:
        return {}, files
    common = max(set(counted), key=lambda p: (counted.count(p), p))
    frames: dict[int, Path] = {}
    left_out = []
    for path, name in zip(files, patterns):
        number = int(re.findall(r"\d+", path.name)[-1]) if name == common else None
        if number is None or number in frames:
            left_out.append(path)
        else:
            frames[number] = path
    return frames, left_out


def _values(path, where: str, field: str, raw, counts: tuple[int, ...]) -> tuple[np.ndarray | None, int]:
    """One field as `(K, 3)` with NaN points zeroed (None when empty), and how many points were NaN."""
    if raw is None or (isinstance(raw, list) and len(raw) == 0):
        return None, 0
    try:
        values = np.asarray(raw, dtype=np.float64)  # null -> NaN
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {where}.{field}: not a list of numbers") from None
    if values.ndim != 1 or values.size not in tuple(3 * c for c in counts):
        expected = " or ".join(f"{3 * c}" for c in counts)
        raise ValueError(f"{path}: {where}.{field}: {values.size} numbers found, expected {expected} (keypoints × x, "
                         f"y, confidence) or an empty list")
    points = values.reshape(-1, 3)
    if np.any(np.isinf(points)):
        raise ValueError(f"{path}: {where}.{field}: infinite values; expected numbers, or NaN for a missed point")
    missed = np.any(np.isnan(points), axis=1)
    points[missed] = 0
    return points, int(missed.sum())


POSE_COUNTS = tuple(sorted({layout.num_keypoints for layout in LAYOUTS.values()}))


def read_people(path: Path, layout: str = "auto") -> tuple[list[dict | None], int]:
    """The people of one frame file, in the order of its `people` list: per person `{"pose": (K, 3),
    "face"|"left_hand"|"right_hand": (n, 3) or None}`, or None for an empty entry (`{}` or an empty
    `pose_keypoints_2d`); and the number of NaN points read as misses. `layout` other than "auto" fixes K."""
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise ValueError(f"{path}: missing key 'people' (a list); expected an OpenPose-style keypoints JSON file")
    counts = POSE_COUNTS if layout == "auto" else (LAYOUTS[layout].num_keypoints,)
    found: list[dict | None] = []
    missed = 0
    for index, entry in enumerate(people):
        where = f"people[{index}]"
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: {where}: a {type(entry).__name__}, expected an object with {POSE_FIELD}")
        raw = entry.get(POSE_FIELD)
        if raw is None or (isinstance(raw, list) and len(raw) == 0):
            found.append(None)  # a placeholder: nobody
            continue
        count = len(raw) if isinstance(raw, list) else 0
        if count not in tuple(3 * c for c in counts):
            asked = "" if layout == "auto" else ", as asked"
            accepted = ", ".join(f"{3 * lay.num_keypoints} ({lay.name}{asked})" for lay in LAYOUTS.values()
                                 if lay.num_keypoints in counts and (layout == "auto" or lay == LAYOUTS[layout]))
            raise ValueError(f"{path}: {where}.{POSE_FIELD}: {count} numbers found, expected {accepted}: x, y, "
                             f"confidence per keypoint")
        pose, nan_count = _values(path, where, POSE_FIELD, raw, counts)
        person = {"pose": pose}
        missed += nan_count
        for part, (field, side_counts) in SIDE_FIELDS.items():
            person[part], nan_count = _values(path, where, field, entry.get(field), side_counts)
            missed += nan_count
        found.append(person)
    return found, missed


def to_holistic(person: dict, layout: KeypointLayout) -> dict[str, np.ndarray]:
    """One person's arrays -> MediaPipe Holistic parts `(33|21|478, 3)`; landmarks without a source are zeros."""
    out = {part: np.zeros((count, 3)) for part, count in PART_SIZES.items()}
    pose = person["pose"]
    for target, source in layout.body.items():
        out["body"][target] = pose[source]
    face = person["face"] if layout.face_start is None else pose[layout.face_start:layout.face_start + NUM_IBUG]
    hands = {"left_hand": layout.left_hand_start, "right_hand": layout.right_hand_start}
    for part, start in hands.items():
        hand = person[part] if start is None else pose[start:start + NUM_OPENPOSE_HAND]
        if hand is not None:
            out[part][:] = hand
    if face is not None:
        for target, source in BODY_FROM_FACE70.items():
            out["body"][target] = face[source]
        for source, target in FACE_FROM_IBUG68.items():
            if source < len(face):  # the pupils 68 / 69 are OpenPose's only
                out["face"][target] = face[source]
    for array in out.values():
        array[:, 2] = np.clip(array[:, 2], 0, 1)
        array[array[:, 2] == 0] = 0  # a miss is confidence 0; normalise x = y = 0 too
    return out


def _choose(people: list[dict | None], person) -> dict | None:
    present = [p for p in people if p is not None]
    if not present:
        return None
    if person == "best":
        return max(present, key=lambda p: float(p["pose"][:, 2].sum()))
    return people[person] if person < len(people) else None


def camera_folders(folder: Path) -> list[Path]:
    """The camera sub-folders of `folder` that hold JSON files, in natural order; for a Pose2Sim trial folder those
    of its `pose-associated/`, else of its `pose/`."""
    def with_json(root: Path) -> list[Path]:
        return sorted((p for p in root.iterdir() if p.is_dir() and any(p.glob("*.json"))),
                      key=lambda p: _natural_key(p.name))

    found = with_json(folder)
    for inner in (ASSOCIATED_FOLDER, POSE_FOLDER):
        if not found and (folder / inner).is_dir():
            found = with_json(folder / inner)  # a Pose2Sim trial folder
    return found


def camera_name(camera_folder: Path) -> str:
    """`cam01` for Pose2Sim's `cam01_json`, else the folder's name."""
    name = camera_folder.name
    return name[:-len(POSE2SIM_FOLDER_SUFFIX)] if name.endswith(POSE2SIM_FOLDER_SUFFIX) else name


def _pose_model(trial: Path) -> tuple[str, str] | None:
    from smplx_jax.io._pose2sim_project import config_value

    found = config_value(trial, "pose", "pose_model")
    return None if found is None or not isinstance(found[0], str) else (found[0], str(found[1]))


def load_openpose(folder, *, fps: float | None = None, image_size=None, camera_names=None, person="auto",
                  layout: str = "auto", calibration=None) -> Keypoints:
    """Read OpenPose-style JSON, one sub-folder per camera, as MediaPipe-layout `Keypoints`
    (`read_openpose(...).keypoints`; see there)."""
    return read_openpose(folder, fps=fps, image_size=image_size, camera_names=camera_names, person=person,
                         layout=layout, calibration=calibration).keypoints


def read_openpose(folder, *, fps: float | None = None, image_size=None, camera_names=None, person="auto",
                  layout: str = "auto", calibration=None) -> OpenPoseRead:
    """Read OpenPose-style JSON, one sub-folder per camera, as MediaPipe-layout `Keypoints`, with how it was read.

    Args:
        folder: a folder whose sub-folders (natural order) each hold one camera's JSON frame files: OpenPose's
            output folders, Pose2Sim's `pose/` or `pose-associated/` folder (`<video>_json/`), or a Pose2Sim trial
            folder holding them (`pose-associated/` preferred).
        fps: frame rate (None: from the videos or Pose2Sim's Config.toml, inherited as Pose2Sim does).
        image_size: `(w, h)` for every camera, or `(C, 2)` per camera (None: from the videos, or a Pose2Sim
            calibration beside the pose folder, else from `calibration`; see `smplx_jax.io._pose2sim_project`).
        camera_names: names for the sub-folders' cameras (default: the folder names, `_json` removed).
        person: "auto" (index 0 in a Pose2Sim `pose-associated/` folder, else "best"), "best" (largest summed body
            confidence per frame and camera) or the index in the `people` list.
        layout: "auto" (Config.toml, keypoint count, anatomy) or a name of `LAYOUTS` ("body25", "body25b", ...).
        calibration: `Cameras` whose image sizes serve when nothing beside the folder records them (paired with
            the camera folders by `smplx_jax.io.pair_names`' rule, by position when that fails and counts agree).

    Raises:
        FileNotFoundError: `folder` missing or without camera sub-folders of JSON files.
        ValueError: a file is malformed (named in the message), people of several layouts, a layout that the
            count and anatomy cannot decide (both named), or the image size or frame rate not given and not found.
    Logs:
        warnings on `smplx_jax.io`: NaN points read as misses, files left out (named), frames a camera lacks.
    """
    from smplx_jax.io._openpose_layout import choose_layout
    from smplx_jax.io._pose2sim_project import find_video_info

    folder = Path(folder)
    if layout not in LAYOUT_CHOICES:
        raise ValueError(f"layout: {layout!r} found, expected one of {list(LAYOUT_CHOICES)}")
    if person not in ("auto", "best") and not (isinstance(person, int) and person >= 0):
        raise ValueError(f"person: {person!r} found, expected 'auto', 'best' or a person index >= 0")
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: OpenPose folder not found")
    cameras = camera_folders(folder)
    if not cameras:
        raise FileNotFoundError(f"{folder}: no camera sub-folders with JSON files; expected one folder of OpenPose "
                                f"*_keypoints.json or Pose2Sim <video>_json/<video>_000000.json files per camera")
    pose_folder = cameras[0].parent
    names = [camera_name(p) for p in cameras] if camera_names is None else [str(n) for n in camera_names]
    if len(names) != len(cameras):
        raise ValueError(f"{folder}: {len(names)} camera_names given for {len(cameras)} camera folders "
                         f"{[p.name for p in cameras]}")
    numbered, left_out = [], []
    for camera_folder in cameras:
        frames, stray = frame_files(camera_folder)
        numbered.append(frames)
        left_out += stray
    if left_out:
        shown = ", ".join(str(p) for p in left_out[:6]) + (f" and {len(left_out) - 6} more" if len(left_out) > 6
                                                           else "")
        LOG.warning(f"{pose_folder}: left out {len(left_out)} JSON files named unlike the frame files of their "
                    f"folder: {shown}")
    numbers = sorted(set().union(*(frames.keys() for frames in numbered)))
    if not numbers:
        raise FileNotFoundError(f"{pose_folder}: no frame files (JSON files with a frame number in their name)")
    people: list[list[list[dict | None] | None]] = []  # camera -> frame -> people (None: no file)
    missed, lacking = 0, {}
    for camera_folder, frames in zip(cameras, numbered):
        per_frame: list[list[dict | None] | None] = []
        for number in numbers:
            if number not in frames:
                per_frame.append(None)
                continue
            found, nan_count = read_people(frames[number], layout)
            missed += nan_count
            per_frame.append(found)
        lack = [n for n in numbers if n not in frames]
        if lack:
            lacking[camera_folder.name] = lack
        people.append(per_frame)
    counts: dict[int, Path] = {}
    for camera_folder, per_frame, frames in zip(cameras, people, numbered):
        for number, in_frame in zip(numbers, per_frame):
            for entry in in_frame or ():
                if entry is not None:
                    counts.setdefault(len(entry["pose"]), frames[number])
    if len(counts) > 1:
        seen = ", ".join(f"{' or '.join(lay.name for lay in LAYOUTS.values() if lay.num_keypoints == count)} "
                         f"({count} keypoints, {path})" for count, path in counts.items())
        raise ValueError(f"{pose_folder}: files in several layouts: {seen}; expected one layout for every camera")
    if not counts:
        raise ValueError(f"{pose_folder}: no person in any file; expected OpenPose-style people with "
                         f"{POSE_FIELD}")
    (num_keypoints, _), = counts.items()
    if layout != "auto":
        chosen, reason = LAYOUTS[layout], "as asked"
    else:
        best = [_choose(in_frame, "best") for per_frame in people for in_frame in per_frame if in_frame]
        poses = np.array([entry["pose"] for entry in best if entry is not None])  # bystanders left out
        chosen, reason = choose_layout(num_keypoints, poses, where=str(pose_folder),
                                       pose_model=_pose_model(pose_folder.parent))
    most = max(sum(entry is not None for entry in in_frame or ()) for per_frame in people for in_frame in per_frame)
    asked = person
    if person == "auto":
        person = 0 if pose_folder.name == ASSOCIATED_FOLDER else "best"
        why = "first associated person, as Pose2Sim's person association ordered them" if person == 0 else \
            "the largest summed confidence per frame and camera"
    else:
        why = "as asked"
    described = (f"index {person} of up to {most} ({why})" if person != "best" else
                 f"best of up to {most} ({why})")
    empty = {part: np.zeros((count, 3)) for part, count in PART_SIZES.items()}
    per_camera = []
    for per_frame in people:
        holistic = []
        for in_frame in per_frame:
            chosen_person = _choose(in_frame, person) if in_frame is not None else None
            holistic.append(to_holistic(chosen_person, chosen) if chosen_person is not None else empty)
        per_camera.append({part: np.stack([f[part] for f in holistic]) for part in PART_SIZES})
    candidates = None
    if most > 1 and asked != "best":  # Pose2Sim's own association is checked too: it can pair other people
        candidates = tuple(tuple(() if in_frame is None else tuple(to_holistic(p, chosen) for p in in_frame
                                                                     if p is not None) for in_frame in per_frame)
                           for per_frame in people)
    if lacking:
        LOG.warning(f"{pose_folder}: frames missing in some cameras, read as misses: " +
                    "; ".join(f"{name} lacks {len(lack)} (numbers {lack[:5]}{'...' if len(lack) > 5 else ''})"
                              for name, lack in lacking.items()))
    if image_size is None or fps is None:
        calibration_sizes = None
        if calibration is not None:
            calibration_sizes = _calibration_sizes(calibration, names)
        image_size, fps = find_video_info(cameras, names, calibration_sizes=calibration_sizes,
                                          image_size=image_size, fps=fps)
    size = np.asarray(image_size, dtype=np.int64)
    size = np.tile(size, (len(names), 1)) if size.shape == (2,) else size
    if missed:
        LOG.warning(f"{folder}: {missed} keypoints written as NaN read as missed (confidence 0)")
    keypoints = Keypoints(camera_names=tuple(names), fps=float(fps), image_size=size,
                          **{part: np.stack([cam[part] for cam in per_camera]) for part in PART_SIZES})
    return OpenPoseRead(keypoints=keypoints, folder=pose_folder, layout=chosen, layout_reason=reason,
                        person=described, people=most, left_out=tuple(left_out), candidates=candidates)


def _calibration_sizes(calibration, names: list[str]) -> np.ndarray | None:
    """The calibration's image sizes for the cameras `names` (paired by name, else by position), or None."""
    from smplx_jax.io._matching import pair_names

    try:
        chosen, _ = pair_names(calibration.names, names)
    except ValueError:
        if len(calibration.names) != len(names):
            return None
        chosen = list(calibration.names)
    return np.asarray(calibration.select(chosen).image_size, dtype=np.int64)
