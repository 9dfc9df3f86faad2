"""Starting point of a fit: repair left/right swaps, triangulate, body shape from bone lengths, global placement.

Everything here works on the MediaPipe body layout (33 landmarks) and is cheap next to the solve.
"""

from __future__ import annotations

import warnings

import numpy as np

from smplx_jax.cameras import Cameras, project_np, triangulate, triangulate_leave_one_out
from smplx_jax.landmarks import KeypointTable
from smplx_jax.model import PointModel

BODY_SWAP = np.array([0, 4, 5, 6, 1, 2, 3, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17, 20, 19, 22, 21, 24, 23,
                      26, 25, 28, 27, 30, 29, 32, 31])
"""MediaPipe pose landmark index of each landmark's left/right mirror (nose stays)."""
TORSO = np.array([11, 12, 23, 24])
"""Shoulders and hips: the rigid part that fixes global orientation and translation."""
BONES = np.array([(11, 13), (13, 15), (12, 14), (14, 16), (23, 25), (25, 27), (24, 26), (26, 28), (11, 12),
                  (23, 24), (11, 23), (12, 24), (27, 29), (28, 30)])
"""Landmark pairs whose distances fix the body shape: arms, legs, shoulder and hip width, torso sides, heels."""
SWAP_GROUPS = {"upper": np.arange(0, 23), "lower": np.arange(23, 33)}
"""The parts whose left/right labels the detector mirrors on their own (MediaPipe can mirror the arms and leave the
legs, or the reverse): the head and arms with the hand points (0-22; the hands' own landmarks follow them) and the
legs (23-32). A whole-body swap is both. Each part's mirror keeps it inside the part (``BODY_SWAP``)."""
SWAP_JUDGED = {"upper": np.arange(11, 23), "lower": np.arange(23, 33)}
"""The landmarks each part is judged by: the face points (0-10) lie too close together for their mirror to stand
out of the noise (judged alone they flagged the wrong views of the shared real sequence), so the upper part is
judged by the shoulders and arms and its face points follow them."""
SWAP_RATIO = 0.6
"""A part of a view-frame counts as swapped when its mirrored labels reproject at most this fraction of the error."""
SWAP_STRONG_RATIO = 0.3
"""... and a swap shorter than ``SWAP_MIN_FRAMES`` is kept when the mirrored labels reproject at most this fraction
(against references that the other views agree on): one-frame swaps are real (the shared real sequence has them in
cam02, frames 65 and 81) and such evidence is not noise."""
SWAP_MIN_ERROR = 0.03
"""... and the unswapped error exceeds this fraction of the subject's height in pixels (a real swap is large)."""
SWAP_MIN_ERROR_TWO_VIEWS = 0.005
"""With two views a swap hides partly in the triangulation itself, so its error is smaller: this fraction."""
SWAP_GAP_FRAMES = 6
"""Unflagged frames this close to a flagged stretch join it when mirroring still lowers their error."""
SWAP_MIN_FRAMES = 3
"""Swaps come in stretches: shorter flagged runs are taken as noise unless their evidence is strong
(``SWAP_STRONG_RATIO``)."""
SWAP_ROUNDS = 2
"""Greedy rounds: the clearest swapped view of each frame is repaired first, then the others are judged again."""
SWAP_MIN_SEEN = 6
"""A part's error in a view-frame is judged on at least this many confident landmarks (fewer than half of the
legs' 10 ... then half of the part's landmarks)."""


def quiet_nanmedian(values: np.ndarray, axis: int) -> np.ndarray:
    """np.nanmedian that returns NaN for all-NaN slices without warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(values, axis=axis)


def part_mirror(part: np.ndarray) -> np.ndarray:
    """(33,) the labelling with only ``part``'s landmarks mirrored (``BODY_SWAP`` inside the part, the rest kept)."""
    mirror = np.arange(len(BODY_SWAP))
    mirror[part] = BODY_SWAP[part]
    return mirror


def _view_error(camera: Cameras, points: np.ndarray, body: np.ndarray, part: np.ndarray | None = None) -> np.ndarray:
    """Median reprojection error (px) of one view's confident body landmarks per frame (of ``part``'s landmarks
    only, when given): (F,), NaN where too few are seen (``SWAP_MIN_SEEN``, at most half of the part)."""
    judged = np.arange(body.shape[1]) if part is None else part
    projected, _ = project_np(camera, np.nan_to_num(points[:, judged]))
    error = np.linalg.norm(projected[:, 0] - body[:, judged, :2], axis=-1)
    seen = (body[:, judged, 2] > 0.5) & np.all(np.isfinite(points[:, judged]), axis=-1)
    error = np.where(seen, error, np.nan)
    enough = min(SWAP_MIN_SEEN, max(len(judged) // 2, 1))
    return quiet_nanmedian(np.where(seen.sum(-1, keepdims=True) >= enough, error, np.nan), axis=-1)


def _labelling_error(views: list[Cameras], references: np.ndarray, labels: np.ndarray, height: np.ndarray,
                     part: np.ndarray | None = None) -> np.ndarray:
    """(F,) how badly a labelling of the views agrees: the sum over views of each view's median error (of the part's
    landmarks) against the triangulation of the others (as a fraction of the subject's height in it; views that see
    too little add 0)."""
    total = np.zeros(labels.shape[1])
    for view, camera in enumerate(views):
        with np.errstate(divide="ignore", invalid="ignore"):  # a collapsed view has no height
            error = _view_error(camera, references[view], labels[view], part) / height[view]
        total += np.where(np.isfinite(error), error, 0.0)
    return total


def detect_swaps(cameras: Cameras, body: np.ndarray) -> np.ndarray:
    """Find the view-frames whose body left/right labels are mirrored, part by part (``SWAP_GROUPS``).

    With three or more views, each part of each view is compared with the triangulation of the other views
    (:func:`detect_part_swaps`); the upper body first, then the legs judged with it repaired. With two views the
    whole body is judged at once (:func:`_detect_swaps_two_views`; both parts get its flags).

    Args:
        cameras: C cameras.
        body: (C, F, 33, 3) body keypoints.
    Returns:
        (C, F, G) bool, G = len(SWAP_GROUPS) in its order: which parts to mirror in which view-frames.
    """
    num_cameras, num_frames = body.shape[:2]
    swapped = np.zeros((num_cameras, num_frames, len(SWAP_GROUPS)), bool)
    if num_cameras < 2:
        return swapped
    height = _pixel_height(body)
    if num_cameras == 2:
        return np.repeat(_detect_swaps_two_views(cameras, body, height)[..., None], len(SWAP_GROUPS), axis=-1)
    current = np.asarray(body, np.float64).copy()
    for g, (name, part) in enumerate(SWAP_GROUPS.items()):
        swapped[..., g] = detect_part_swaps(cameras, current, part, SWAP_JUDGED[name], height)
        mirror = part_mirror(part)
        current = np.where(swapped[..., g][:, :, None, None], current[:, :, mirror], current)
    return swapped


def detect_part_swaps(cameras: Cameras, body: np.ndarray, part: np.ndarray, judged: np.ndarray, height: np.ndarray
                      ) -> np.ndarray:
    """Find view-frames whose labels of one part (landmark indices ``part``) are mirrored, with three or more views.

    Each view is compared with the triangulation of the other views: when mirroring its part's labels cuts the
    part's reprojection error well below the original one, and the original error is large for the subject's size,
    it is a candidate. Greedily, frame by frame, the candidate that makes all views agree best is repaired first and
    the others are judged again (a swapped view corrupts the reference that the other views are judged by). A
    labelling and its mirror image fit equally well, so of the two the one that flags fewer views is kept (on a tie,
    the one whose part faces forward, :func:`chirality`). Decisions are then cleaned over time: short gaps are filled
    where mirroring still helps, runs shorter than ``SWAP_MIN_FRAMES`` dropped unless their evidence is strong
    (``SWAP_STRONG_RATIO``).

    Args:
        cameras: C >= 3 cameras.
        body: (C, F, 33, 3) body keypoints.
        part: indices of the part's landmarks, mirrored together (one of ``SWAP_GROUPS``).
        judged: the landmarks its mirror is judged by (``SWAP_JUDGED``).
        height: (C, F) the subject's height in pixels (:func:`_pixel_height`).
    Returns:
        (C, F) bool.
    """
    num_cameras, num_frames = body.shape[:2]
    swapped = np.zeros((num_cameras, num_frames), bool)
    mirror = part_mirror(part)
    current = body.copy()
    views = [cameras.select([name]) for name in cameras.names]
    # Frames are judged independently, so each round looks only at the frames the previous one repaired (the others
    # would be judged as before), and each trial only at the frames where it is a candidate
    active = np.arange(num_frames)
    for _ in range(SWAP_ROUNDS):
        # each view is judged against the other views only (a swapped view would pull its own reference to itself)
        labels, scale = current[:, active], height[:, active]
        references = triangulate_leave_one_out(cameras, labels, min_confidence=0.5)
        score = _labelling_error(views, references, labels, scale, judged)
        gain, best = np.zeros(len(active)), np.full(len(active), -1)
        for view in range(num_cameras):
            plain = _view_error(views[view], references[view], labels[view], judged)
            mirrored = _view_error(views[view], references[view], labels[view][:, mirror], judged)
            candidate = np.flatnonzero((mirrored < SWAP_RATIO * plain) & (plain > SWAP_MIN_ERROR * scale[view])
                                       & ~swapped[view, active])
            if not len(candidate):
                continue
            # of the candidates of a frame, repair the one that makes all views agree best (the clearest by its own
            # ratio can be a view judged against references that another swapped view spoils)
            trial = labels[:, candidate]
            trial[view] = trial[view][:, mirror]
            trial_score = _labelling_error(views, triangulate_leave_one_out(cameras, trial, min_confidence=0.5),
                                           trial, scale[:, candidate], judged)
            # a repair must leave the part facing forward: with three views, mirroring the wrong one of two can
            # make them agree as well as the right one (the shared real sequence's legs, cam02 against cam04)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                backward = chirality(triangulate(cameras, trial, min_confidence=0.5).points, judged) < 0
            better = (score[candidate] - trial_score > gain[candidate]) & ~backward
            gain[candidate[better]] = (score[candidate] - trial_score)[better]
            best[candidate[better]] = view
        repaired = np.flatnonzero(best >= 0)
        if not len(repaired):
            break
        frames = active[repaired]
        swapped[best[repaired], frames] = True
        current[best[repaired], frames] = current[best[repaired], frames][:, mirror]
        active = frames
    # A labelling and its mirror image fit the views equally well (flags on views A and B = a flag on view C, part
    # mirrored): keep the one that flags fewer of the views that see the part; on a tie, the one that faces forward
    seeing = (body[:, :, judged, 2] > 0.5).sum(-1) >= min(SWAP_MIN_SEEN, len(judged) // 2)  # (C, F)
    flagged, seen = swapped.sum(0), seeing.sum(0)
    flip = 2 * flagged > seen
    tie = np.flatnonzero((2 * flagged == seen) & (flagged > 0))
    if len(tie):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            front = chirality(triangulate(cameras, current[:, tie], min_confidence=0.5).points, part)
        flip[tie[front < 0]] = True
    swapped[:, flip] = ~swapped[:, flip] & seeing[:, flip]
    current = np.where(swapped[:, :, None, None], body[:, :, mirror], body)
    # Judge every view-frame once more against references built with all repairs made: a stretch swapped in one view
    # spoils the references of the others, so a flag raised (or a gap filled) against those is not evidence. A flag
    # stays where the repaired labels still fit better than the detector's; gaps are filled, within a stretch, where
    # mirroring still helps; short runs are dropped unless the evidence is strong.
    references = triangulate_leave_one_out(cameras, current, min_confidence=0.5)
    for view in range(num_cameras):
        detected = body[view]
        as_detected = _view_error(views[view], references[view], detected, judged)
        mirrored = _view_error(views[view], references[view], detected[:, mirror], judged)
        helps = mirrored < as_detected
        kept = swapped[view] & helps
        filled = _fill_gaps(kept, helps, SWAP_GAP_FRAMES)
        strong = filled & (mirrored < SWAP_STRONG_RATIO * as_detected) & (as_detected > SWAP_MIN_ERROR * height[view])
        swapped[view] = _drop_short_runs(filled, SWAP_MIN_FRAMES, keep=strong)
    return swapped


OTHER_MIN_PX = 40.0
"""A view-frame follows someone else when its torso lies farther than this from where the other views put it ..."""
OTHER_MIN_TORSO_FRACTION = 0.5
"""... and farther than this fraction of its torso's size (the mean shoulder-to-hip distance in that view)."""
OTHER_MIN_FRAMES = 3
"""Such view-frames come in runs (a bystander crossing): shorter runs are taken as noise."""
TORSO_CONFIDENCE = 0.5


def detect_other_subject(cameras: Cameras, body: np.ndarray) -> np.ndarray:
    """Find view-frames whose detections follow someone else (a bystander): the view's torso (shoulders and hips)
    lies far from the triangulation of the other views, in pixels and as a fraction of the torso's size in the view.

    Needs three or more views (with two there is no independent reference). A frame keeps at least two views: the
    view-frames that disagree most are left out first, while two or more views that see the torso remain.

    Args:
        cameras: C cameras.
        body: (C, F, 33, 3) body keypoints (after the swap repair).
    Returns:
        (C, F) bool: leave these view-frames out.
    """
    num_cameras, num_frames = body.shape[:2]
    rejected = np.zeros((num_cameras, num_frames), bool)
    if num_cameras < 3:
        return rejected
    torso = body[:, :, TORSO]
    seen = np.asarray((torso[..., 2] > TORSO_CONFIDENCE).all(-1))  # (C, F)
    size = 0.5 * (np.linalg.norm(torso[:, :, 0, :2] - torso[:, :, 2, :2], axis=-1)
                  + np.linalg.norm(torso[:, :, 1, :2] - torso[:, :, 3, :2], axis=-1))
    views = [cameras.select([name]) for name in cameras.names]
    current = body.copy()
    # like the swap repair: the worst view of a frame first, then the others judged again (a view that follows
    # someone else spoils the references of the others)
    for _ in range(num_cameras - 2):
        error = _torso_error(views, triangulate_leave_one_out(cameras, current, min_confidence=TORSO_CONFIDENCE),
                             torso, seen)
        far = (error > OTHER_MIN_PX) & (error > OTHER_MIN_TORSO_FRACTION * size) & ~rejected
        far = np.stack([_drop_short_runs(row, OTHER_MIN_FRAMES) for row in far])
        remaining = (seen & ~rejected).sum(0)
        # of a frame's far views, leave out the one whose absence makes the remaining views agree best (the farthest
        # by its own error can be a view judged against references that the culprit spoils)
        score = np.full((num_cameras, num_frames), np.inf)
        for view in np.flatnonzero(far.any(1)):
            frames = np.flatnonzero(far[view])  # frames are judged independently: only where the view is far
            trial = current[:, frames]
            trial[view, :, :, 2] = 0.0
            kept = (seen & ~rejected)[:, frames]
            kept[view] = False
            score[view, frames] = _agreement(cameras, views, trial, torso[:, frames], kept)
        best = np.argmin(score, axis=0)
        frames = np.flatnonzero(far.any(0) & (remaining > 2) & np.isfinite(score.min(0)))
        if not len(frames):
            break
        rejected[best[frames], frames] = True
        current[best[frames], frames, :, 2] = 0.0
    if not rejected.any():
        return rejected
    # a view-frame left out but in agreement with the views that remain was blamed for another's fault: it returns
    error = _torso_error(views, triangulate_leave_one_out(cameras, current, min_confidence=TORSO_CONFIDENCE),
                         torso, seen)
    agrees = ~((error > OTHER_MIN_PX) & (error > OTHER_MIN_TORSO_FRACTION * size))
    rejected &= ~agrees
    return np.stack([_drop_short_runs(row, OTHER_MIN_FRAMES) for row in rejected])


def _agreement(cameras: Cameras, views: list[Cameras], body: np.ndarray, torso: np.ndarray, kept: np.ndarray
               ) -> np.ndarray:
    """(F,) mean over the ``kept`` (C, F) views of their torso's median pixel distance from the triangulation of
    those views together (inf where fewer than two are kept)."""
    points = triangulate(cameras, body, min_confidence=TORSO_CONFIDENCE).points[:, TORSO]  # (F, 4, 3)
    total, count = np.zeros(body.shape[1]), kept.sum(0)
    for view, camera in enumerate(views):
        pixels, _ = project_np(camera, np.nan_to_num(points))
        distance = np.median(np.linalg.norm(pixels[:, 0] - torso[view, :, :, :2], axis=-1), axis=-1)
        total += np.where(kept[view] & np.isfinite(distance), distance, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((count >= 2) & np.isfinite(points).all(-1).all(-1), total / np.maximum(count, 1), np.inf)


def _torso_error(views: list[Cameras], references: np.ndarray, torso: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(C, F) median pixel distance of each view's detected torso (C, F, 4, 3) from the triangulation of the other
    views (references (C, F, 33, 3)); NaN where either is missing."""
    error = np.full(seen.shape, np.nan)
    for view, camera in enumerate(views):
        points = references[view][:, TORSO]  # (F, 4, 3)
        pixels, depth = project_np(camera, np.nan_to_num(points))
        distance = np.linalg.norm(pixels[:, 0] - torso[view, :, :, :2], axis=-1)
        ok = np.isfinite(points).all(-1).all(-1) & (depth[:, 0] > 0).all(-1) & seen[view]
        error[view] = np.where(ok, np.median(distance, axis=-1), np.nan)
    return error


def _pixel_height(body: np.ndarray) -> np.ndarray:
    """(C, F) the subject's height in pixels: the span of its confident body landmarks (inf where none)."""
    seen = body[..., 2] > 0.5
    ys = np.where(seen, body[..., 1], 0.0)
    return np.where(seen.any(-1), np.max(np.where(seen, ys, -np.inf), -1) - np.min(np.where(seen, ys, np.inf), -1),
                    np.inf)


def chirality(points: np.ndarray, part: np.ndarray | None = None) -> np.ndarray:
    """(F,) how far the nose and toes lie in front of the torso (metres), for 3D body landmarks (F, 33, 3).

    Front is left x up, with left from the right to the left shoulder and hip and up from the hips to the
    shoulders: positive when the labels are the right way round, negative when left and right are exchanged (a
    mirrored body puts its face behind itself). With ``part`` (one of ``SWAP_GROUPS``) only that part's labels are
    judged: left from its shoulders (upper) or hips (lower), and its own cue (the nose, or the toes). NaN where
    the torso or the cues are missing.
    """
    upper = part is None or 11 in part
    lower = part is None or 31 in part
    sides = ([11] if upper else []) + ([23] if lower else [])
    left = points[:, sides].mean(1) - points[:, [s + 1 for s in sides]].mean(1)
    up = points[:, [11, 12]].mean(1) - points[:, [23, 24]].mean(1)
    front = np.cross(left, up)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        front = front / np.linalg.norm(front, axis=-1, keepdims=True)
        cues = []
        if upper:
            cues.append(np.einsum("fi,fi->f", points[:, 0] - points[:, [11, 12]].mean(1), front)[:, None])
        if lower:
            cues.append(np.einsum("fsi,fi->fs", points[:, [31, 32]] - points[:, [29, 30]], front))
        return np.nanmean(np.concatenate(cues, axis=1), axis=1)


def _detect_swaps_two_views(cameras: Cameras, body: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Swaps with two views: a swap shows as a triangulation that reprojects far better with one view's labels
    mirrored; which view it is, the two views cannot say by votes, but the anatomy can: of the two skeletons (view 1
    mirrored, or view 0), the one whose face and toes point forward (:func:`chirality`) is right."""
    num_frames = body.shape[1]
    plain_tri = triangulate(cameras, body, min_confidence=0.5)
    mirrored_body = np.stack([body[0], body[1][:, BODY_SWAP]])
    mirrored_tri = triangulate(cameras, mirrored_body, min_confidence=0.5)
    plain = np.zeros((2, num_frames))
    mirrored = np.zeros((2, num_frames))
    for view in range(2):
        camera = cameras.select([cameras.names[view]])
        plain[view] = _view_error(camera, plain_tri.points, body[view])
        mirrored[view] = _view_error(camera, mirrored_tri.points, mirrored_body[view])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plain_error, mirrored_error = np.nanmax(plain, 0), np.nanmax(mirrored, 0)
        ratio = mirrored_error / plain_error
        candidate = (ratio < SWAP_RATIO) & (plain_error > SWAP_MIN_ERROR_TWO_VIEWS * np.nanmin(height, 0))
        front = chirality(mirrored_tri.points)
    flags = _drop_short_runs(_fill_gaps(candidate, ratio < 1.0, SWAP_GAP_FRAMES), SWAP_MIN_FRAMES)
    # one decision per stretch: the mirrored triangulation is right (front > 0) when view 1 was the swapped one,
    # its label mirror when view 0 was
    swapped = np.zeros((2, num_frames), bool)
    for start, stop in _runs(flags):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            side = np.nanmedian(front[start:stop])
        if np.isfinite(side) and side != 0:
            swapped[1 if side > 0 else 0, start:stop] = True
    return swapped


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each stretch of True."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def _fill_gaps(flags: np.ndarray, allowed: np.ndarray, length: int) -> np.ndarray:
    """Set unflagged frames at most ``length`` frames from a flagged one, where ``allowed``."""
    flagged = np.flatnonzero(flags)
    if not len(flagged):
        return flags.copy()
    frames = np.arange(len(flags))
    after = np.searchsorted(flagged, frames).clip(max=len(flagged) - 1)
    before = (after - 1).clip(min=0)
    distance = np.minimum(np.abs(flagged[after] - frames), np.abs(flagged[before] - frames))
    return flags | (allowed & (distance <= length))


def _drop_short_runs(flags: np.ndarray, length: int, keep: np.ndarray | None = None) -> np.ndarray:
    """Unset the stretches of flagged frames shorter than ``length`` (those with a ``keep`` frame stay)."""
    out = flags.copy()
    for start, stop in _runs(flags):
        if stop - start < length and not (keep is not None and keep[start:stop].any()):
            out[start:stop] = False
    return out


def repair_swaps(parts: dict[str, np.ndarray], swapped: np.ndarray) -> dict[str, np.ndarray]:
    """Undo the swaps: mirror each flagged part's body labels, and exchange the hands where the upper body (which
    carries the wrists they are told apart by) was mirrored.

    Args:
        parts: "body" (C, F, 33, 3), "left_hand" and "right_hand" (C, F, 21, 3), and any others (kept).
        swapped: (C, F, G) per part of ``SWAP_GROUPS`` (:func:`detect_swaps`), or (C, F): the whole body.
    """
    swapped = np.asarray(swapped, bool)
    if swapped.ndim == 2:
        swapped = np.repeat(swapped[..., None], len(SWAP_GROUPS), axis=-1)
    body = parts["body"]
    for g, part in enumerate(SWAP_GROUPS.values()):
        body = np.where(swapped[..., g][:, :, None, None], body[:, :, part_mirror(part)], body)
    hands = swapped[..., list(SWAP_GROUPS).index("upper")][:, :, None, None]
    left = np.where(hands, parts["right_hand"], parts["left_hand"])
    right = np.where(hands, parts["left_hand"], parts["right_hand"])
    return {**parts, "body": body, "left_hand": left, "right_hand": right}


def rest_landmarks_affine(points_model: PointModel, table: KeypointTable) -> tuple[np.ndarray, np.ndarray]:
    """The fitted keypoints in the zero pose as an affine function of the betas: (A (K, 3), D (K, 3, B)) with
    keypoints(betas) = A + D betas, in float64 NumPy (no compile).

    In the zero full pose every joint transform is the identity, so joints are the shaped rest joints and vertices
    the shaped template (pose correctives vanish): both linear in the betas. The fit's zero parameters keep the
    hands at their mean pose, which moves only finger points; none of those enter the bone lengths or the torso.
    """
    num_betas = points_model.num_betas

    def coefficient_rows(template, dirs):
        template, dirs = np.asarray(template, np.float64), np.asarray(dirs, np.float64)[..., :num_betas]
        return template, dirs

    joints_a, joints_d = coefficient_rows(points_model.joint_template, points_model.joint_dirs)
    verts_a, verts_d = coefficient_rows(points_model.v_template, points_model.dirs)
    rows, bary = np.asarray(points_model.lmk_rows), np.asarray(points_model.lmk_bary_coords, np.float64)
    extra = np.asarray(points_model.extra_rows)
    all_a = np.concatenate([joints_a, verts_a[extra], np.einsum("lic,li->lc", verts_a[rows], bary)])
    all_d = np.concatenate([joints_d, verts_d[extra], np.einsum("lick,li->lck", verts_d[rows], bary)])
    point_rows = np.asarray(points_model.point_rows)
    points_a, points_d = verts_a[point_rows], verts_d[point_rows]
    joint_index, is_joint = np.asarray(table.joint_index), np.asarray(table.is_joint)
    corners, weights = np.asarray(table.point_rows), np.asarray(table.point_weights, np.float64)
    if len(point_rows):
        from_points_a = np.einsum("kic,ki->kc", points_a[corners], weights)
        from_points_d = np.einsum("kicb,ki->kcb", points_d[corners], weights)
    else:
        from_points_a = np.zeros((len(joint_index), 3))
        from_points_d = np.zeros((len(joint_index), 3, num_betas))
    a = np.where(is_joint[:, None], all_a[joint_index], from_points_a)
    d = np.where(is_joint[:, None, None], all_d[joint_index], from_points_d)
    return a, d


BONE_ITERATIONS = 30
"""Gauss-Newton iterations of the bone-length fit (10 unknowns; converged long before)."""
BONE_SIGMA_M = 0.03
"""Spread of a detected bone's median length about the model's (metres): the detector's landmarks sit a few
centimetres from the model map's in a way that repeats in every frame, so the median length carries that gap. With
1 cm (the earlier weight) the shared real sequence started at |beta| 3.1 (waist 0.97 m on a slim man); with 3 cm at
1.1 (waist 0.86 m), the stature unchanged."""


def fit_shape_to_bones(rest: tuple[np.ndarray, np.ndarray], points: np.ndarray, *,
                       reg: float = BONE_SIGMA_M**2) -> np.ndarray:
    """Betas whose rest-pose bone lengths match the median triangulated ones (Gauss-Newton in NumPy), under the
    population prior: minimises sum over bones (length - median)^2 / sigma^2 + |betas|^2.

    Args:
        rest: (A (33, 3), D (33, 3, B)) the body landmarks in the zero pose, affine in the betas
            (:func:`rest_landmarks_affine`).
        points: (F, 33, 3) triangulated body landmarks, NaN where missing.
        reg: sigma^2, the weight of |betas|^2 (metres^2 per unit^2; ``BONE_SIGMA_M`` squared).
    Returns:
        (B,) betas.
    """
    a, d = rest
    num_betas = d.shape[-1]
    lengths = np.linalg.norm(points[:, BONES[:, 0]] - points[:, BONES[:, 1]], axis=-1)
    target = quiet_nanmedian(lengths, axis=0)
    known = np.isfinite(target)
    if not known.any() or num_betas == 0:
        return np.zeros(num_betas)
    target, mask = np.where(known, target, 0.0), known.astype(np.float64)
    bone_a = a[BONES[:, 0]] - a[BONES[:, 1]]  # (N, 3)
    bone_d = d[BONES[:, 0]] - d[BONES[:, 1]]  # (N, 3, B)
    betas = np.zeros(num_betas)
    for _ in range(BONE_ITERATIONS):
        vector = bone_a + bone_d @ betas
        length = np.maximum(np.linalg.norm(vector, axis=-1), 1e-9)
        residual = mask * (length - target)
        jacobian = mask[:, None] * np.einsum("nc,ncb->nb", vector / length[:, None], bone_d)
        hessian = jacobian.T @ jacobian + reg * np.eye(num_betas)
        step = np.linalg.solve(hessian, -(jacobian.T @ residual + reg * betas))
        betas = betas + step
        if np.max(np.abs(step)) < 1e-10:
            break
    return betas


def procrustes(source: np.ndarray, target: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation c minimising sum_i w_i |R source_i + c - target_i|^2 (Kabsch, no scale)."""
    w = weights / max(weights.sum(), 1e-12)
    mu_s, mu_t = w @ source, w @ target
    cov = ((target - mu_t) * w[:, None]).T @ (source - mu_s)
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    rotation = u @ np.diag([1.0, 1.0, d]) @ vt
    return rotation, mu_t - rotation @ mu_s


def axis_angles(rotations: np.ndarray) -> np.ndarray:
    """(F, 3) axis-angle vectors of rotation matrices (F, 3, 3), by OpenCV's Rodrigues (NumPy: nothing compiles)."""
    import cv2

    return np.array([cv2.Rodrigues(np.ascontiguousarray(r, np.float64))[0].ravel() for r in rotations]
                    ).reshape(len(rotations), 3)


def place_globally(rest_body: np.ndarray, pelvis: np.ndarray, points: np.ndarray, confidence: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame global orientation and translation from the torso (Procrustes), interpolated where it is unseen.

    Args:
        rest_body: (33, 3) model body landmarks in the rest pose (no translation).
        pelvis: (3,) model pelvis joint in the rest pose.
        points: (F, 33, 3) triangulated landmarks (NaN where missing).
        confidence: (F, 33).
    Returns:
        global_orient (F, 3) axis-angle, transl (F, 3), placed (F,) bool (False = interpolated).
    """
    num_frames = points.shape[0]
    orient = np.zeros((num_frames, 3))
    transl = np.zeros((num_frames, 3))
    placed = np.zeros(num_frames, bool)
    # torso plus the head and knees when seen: more points, better conditioned rotation
    use = np.concatenate([TORSO, [0, 25, 26]])
    rotations = np.tile(np.eye(3), (num_frames, 1, 1))
    for f in range(num_frames):
        ok = np.all(np.isfinite(points[f, use]), axis=-1)
        if ok[: len(TORSO)].sum() < 3:
            continue
        weights = np.where(ok, confidence[f, use], 0.0) * np.where(np.arange(len(use)) < len(TORSO), 1.0, 0.3)
        rotation, offset = procrustes(rest_body[use][ok], points[f, use][ok], weights[ok])
        # posed = R (p - J0) + J0 + transl = R p + offset  =>  transl = offset - J0 + R J0
        rotations[f] = rotation
        transl[f] = offset - pelvis + rotation @ pelvis
        placed[f] = True
    orient = axis_angles(rotations)
    if placed.any() and not placed.all():
        frames = np.arange(num_frames)
        nearest = np.array([frames[placed][np.argmin(np.abs(frames[placed] - f))] for f in frames])
        for missing in np.flatnonzero(~placed):
            orient[missing] = orient[nearest[missing]]
        for axis in range(3):
            transl[:, axis] = np.interp(frames, frames[placed], transl[placed, axis])
    return orient, transl, placed
