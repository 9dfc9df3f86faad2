"""Cross-view person association for OpenPose-style folders that hold several people per file.

OpenPose and Pose2Sim's `pose/` folders list the people of each camera in no particular order, so the same index (or
the most confident person) can be a different person in each camera. As Pose2Sim's `personAssociation` does for a
single-person analysis (`best_persons_and_cameras_combination`), every combination of one person per camera (or
none) is triangulated with the calibration and the combination that reprojects best is one person; the views left
over are associated again for the next person. The people of consecutive frames are then linked by the distance of
their triangulated landmarks (Pose2Sim links its people over time in its triangulation step), and one of them is
followed: by default the one seen in the most views over the sequence.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import numpy as np

from smplx_jax.cameras import Cameras, triangulate
from smplx_jax.landmarks import PART_SIZES, Keypoints

ASSOCIATION_ERROR_PX = 20.0
"""A view belongs to a person when its body landmarks reproject within this median distance, in pixels, of the
person's triangulation (Pose2Sim's `reproj_error_threshold_association` default)."""
MIN_CONFIDENCE = 0.3
"""Body landmarks at or below this confidence take no part in associating (Pose2Sim's
`likelihood_threshold_association` default)."""
MIN_LANDMARKS = 5
"""A person in a view needs this many confident body landmarks, and a combination this many triangulated ones."""
TRACK_STEP_M = 0.5
"""A person continues a track when their triangulated landmarks lie on average within this many metres of the
track's last position."""
MAX_COMBINATIONS = 4096
"""At most this many combinations are triangulated per frame; beyond, the least confident people of the most crowded
views are left out until the count fits."""


@dataclasses.dataclass(frozen=True)
class Association:
    """People associated across views and followed over time, most complete first."""

    chosen: np.ndarray
    """(P, C, F) int: the index, among the people present in camera c's file of frame f, of person p; -1 where the
    person is not associated in that view."""
    error_px: np.ndarray
    """(P, F) mean over the person's views of their median body reprojection error in pixels; NaN where unseen."""

    @property
    def num_people(self) -> int:
        return self.chosen.shape[0]

    def views(self) -> np.ndarray:
        """(P,) the number of (camera, frame) views each person is associated in."""
        return (self.chosen >= 0).sum(axis=(1, 2))


def _bodies(people: tuple[dict[str, np.ndarray], ...]) -> tuple[np.ndarray, np.ndarray]:
    """Body landmarks (n, 33, 3) of a view's people with confidence at or below MIN_CONFIDENCE zeroed, and the
    indices (n,) of those with MIN_LANDMARKS confident landmarks."""
    if not people:
        return np.zeros((0, PART_SIZES["body"], 3)), np.zeros(0, np.int64)
    body = np.stack([p["body"] for p in people]).astype(np.float64)
    body[..., 2] = np.where(body[..., 2] > MIN_CONFIDENCE, body[..., 2], 0.0)
    usable = np.flatnonzero((body[..., 2] > 0).sum(-1) >= MIN_LANDMARKS)
    return body, usable


def _limit(usable: list[np.ndarray], bodies: list[np.ndarray]) -> list[np.ndarray]:
    """Leave out the least confident people of the most crowded views until the combinations fit MAX_COMBINATIONS."""
    usable = [u.copy() for u in usable]
    while np.prod([len(u) + 1 for u in usable], dtype=np.float64) > MAX_COMBINATIONS:
        c = int(np.argmax([len(u) for u in usable]))
        weakest = int(np.argmin(bodies[c][usable[c], :, 2].sum(-1)))
        usable[c] = np.delete(usable[c], weakest)
    return usable


def associate_frame(cameras: Cameras, people: list[tuple[dict[str, np.ndarray], ...]]
                    ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The people of one frame, associated across views.

    Args:
        cameras: the C cameras, in the order of `people` and in its pixels.
        people: per camera, the people of its file (Holistic parts; `body` (33, 3) is used).
    Returns:
        per person found, best first: (combination (C,) int, -1 for a view without them; triangulated body
        landmarks (33, 3) world metres, NaN where not triangulated; mean per-view median reprojection error px).
    """
    num_cameras = len(people)
    prepared = [_bodies(view) for view in people]
    bodies = [b for b, _ in prepared]
    usable = _limit([u for _, u in prepared], bodies)
    combos = np.array(list(itertools.product(*[[-1, *u] for u in usable])), np.int64).reshape(-1, num_cameras)
    combos = combos[(combos >= 0).sum(1) >= 2]
    if not len(combos):
        return []
    # keypoints[c, m] = camera c's body in combination m (zeros: not in it)
    keypoints = np.zeros((num_cameras, len(combos), PART_SIZES["body"], 3))
    for c in range(num_cameras):
        members = combos[:, c] >= 0
        keypoints[c, members] = bodies[c][combos[members, c]]
    found = triangulate(cameras, keypoints)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: views outside the combination
        per_view = np.nanmedian(found.error_px, axis=-1)  # (C, M): each view's median over its landmarks
    in_combo = combos.T >= 0
    per_view = np.where(in_combo, np.nan_to_num(per_view, nan=np.inf), np.nan)
    enough = np.isfinite(found.points).all(-1).sum(-1) >= MIN_LANDMARKS
    agree = np.all(np.where(in_combo, per_view < ASSOCIATION_ERROR_PX, True), axis=0) & enough
    error = np.nanmean(np.where(in_combo, per_view, np.nan), axis=0)  # every combination has >= 2 views
    ranked = sorted((int(m) for m in np.flatnonzero(agree)),
                    key=lambda m: (-int(in_combo[:, m].sum()), float(error[m])))
    taken: list[set[int]] = [set() for _ in range(num_cameras)]
    result = []
    for m in ranked:
        combo = combos[m]
        if any(combo[c] in taken[c] for c in range(num_cameras) if combo[c] >= 0):
            continue
        for view in np.flatnonzero(combo >= 0):
            taken[int(view)].add(int(combo[view]))
        result.append((combo, found.points[m], float(error[m])))
    return result


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (m) over the landmarks both (33, 3) place; inf when none."""
    both = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
    return float(np.linalg.norm(a[both] - b[both], axis=-1).mean()) if both.any() else np.inf


def track_people(frames: list[list[tuple[np.ndarray, np.ndarray, float]]], num_cameras: int) -> Association:
    """Link each frame's associated people (as `associate_frame` returns them) into people followed over time: a
    person continues the track whose last position is nearest (within TRACK_STEP_M), nearest pairs first; the others
    start new tracks. Tracks are ordered by the views they hold, most first, then by their mean error."""
    num_frames = len(frames)
    tracks: list[dict] = []
    for f, found in enumerate(frames):
        pairs = sorted((_distance(points, track["last"]), i, t) for i, (_, points, _) in enumerate(found)
                       for t, track in enumerate(tracks))
        joined: dict[int, int] = {}
        for distance, i, t in pairs:
            if distance <= TRACK_STEP_M and i not in joined and t not in joined.values():
                joined[i] = t
        for i, (combo, points, person_error) in enumerate(found):
            if i not in joined:
                tracks.append({"frames": {}, "last": points})
                joined[i] = len(tracks) - 1
            track = tracks[joined[i]]
            track["frames"][f] = (combo, person_error)
            track["last"] = np.where(np.isfinite(points), points, track["last"])
    chosen = np.full((len(tracks), num_cameras, num_frames), -1, np.int64)
    error = np.full((len(tracks), num_frames), np.nan)
    for p, track in enumerate(tracks):
        for f, (combo, err) in track["frames"].items():
            chosen[p, :, f] = combo
            error[p, f] = err
    views = (chosen >= 0).sum(axis=(1, 2))
    seen = np.isfinite(error)
    mean_error = np.where(seen.any(1), np.where(seen, error, 0).sum(1) / np.maximum(seen.sum(1), 1), np.inf)
    order = np.lexsort((mean_error, -views))
    return Association(chosen=chosen[order], error_px=error[order])


def associate(cameras: Cameras, candidates) -> Association:
    """Associate the people of every frame across views and follow them over time.

    Args:
        cameras: C cameras in the order of `candidates`, in its pixels.
        candidates: per camera, per frame, the people of its file (`OpenPoseRead.candidates`).
    """
    if len(cameras.names) != len(candidates):
        raise ValueError(f"associating people: {len(cameras.names)} cameras {list(cameras.names)} for "
                         f"{len(candidates)} camera folders; expected one camera per folder")
    num_frames = len(candidates[0])
    frames = [associate_frame(cameras, [view[f] for view in candidates]) for f in range(num_frames)]
    return track_people(frames, len(candidates))


def associated_keypoints(keypoints: Keypoints, candidates, chosen: np.ndarray) -> Keypoints:
    """`keypoints` (for names, fps and sizes) holding, per camera and frame, the candidate `chosen` (C, F) picks
    (a miss where -1)."""
    parts = {part: np.zeros((len(candidates), len(candidates[0]), count, 3)) for part, count in PART_SIZES.items()}
    for c, f in zip(*np.nonzero(chosen >= 0)):
        person = candidates[c][f][chosen[c, f]]
        for part in PART_SIZES:
            parts[part][c, f] = person[part]
    return Keypoints(camera_names=keypoints.camera_names, fps=keypoints.fps, image_size=keypoints.image_size,
                     **parts)


def associate_people(read, cameras: Cameras, person="auto"):
    """The `OpenPoseRead` with its keypoints replaced by one person associated across views (unchanged when it kept
    no candidates: one person per file, or a Pose2Sim `pose-associated/` folder).

    Args:
        read: what `read_openpose` returned.
        cameras: the calibration paired with `read.keypoints`' cameras (same order, in their pixels).
        person: "auto" (the person seen in the most views) or N, the N-th of the associated people ordered so.
    Raises:
        ValueError: `person` is not "auto" or a whole number, or names a person beyond those associated.
    """
    if read.candidates is None:
        return read
    if person != "auto" and not (isinstance(person, (int, np.integer)) and not isinstance(person, bool)
                                 and person >= 0):
        raise ValueError(f"person: {person!r} found, expected 'auto' or an associated person's index 0, 1, ...")
    found = associate(cameras, read.candidates)
    index = 0 if person == "auto" else int(person)
    if index >= found.num_people:
        raise ValueError(f"{read.folder}: person {index} asked, but {found.num_people} people were associated "
                         f"across views (0..{found.num_people - 1}, most views first); expected one of those")
    chosen = found.chosen[index]
    views, frames = found.views(), int((chosen >= 0).any(0).sum())
    num_frames = chosen.shape[1]
    error = float(np.median(found.error_px[index][np.isfinite(found.error_px[index])]))  # seen in >= 1 frame
    others = (f"; the next: {int(views[1])} views" if found.num_people > 1 else "")
    described = (f"associated across views ({found.num_people} people seen, following the one "
                 f"{'seen in the most views' if person == 'auto' else f'{index} as asked'}: {frames} of "
                 f"{num_frames} frames, {int(views[index])} of {chosen.size} views, median {error:.1f} px{others}; "
                 f"up to {read.people} per file)")
    return dataclasses.replace(read, keypoints=associated_keypoints(read.keypoints, read.candidates, chosen),
                               person=described)
