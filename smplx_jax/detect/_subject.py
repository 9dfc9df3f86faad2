"""Main-subject selection and tracking around a single-person detector (MediaPipe Holistic finds one person).

The rule, per view:
1. No track yet (first frame, or the subject was lost): find everyone by repeated detection, each time blanking the
   boxes of the people already found (at most `MAX_PEOPLE`). Keep the one with the best score
   `(box height / image height) * (1 - distance(box centre, image centre) / half image diagonal)`:
   the largest, most central person.
2. With a track: the tracking detector sees only the track's neighbourhood (the previous box grown by
   `SEARCH_MARGIN` of its size on every side, more after missed frames); everything else is blanked, so a person
   further away cannot take over. A detection is accepted only if it is consistent with the track: its centre moved by
   at most `MAX_JUMP` of the track's size and its size changed by at most a factor `MAX_SCALE`.
3. An inconsistent detection (the detector jumped to a neighbour) is retried once with a single-image detector on a
   tighter neighbourhood (`RETRY_MARGIN`); if that fails too the frame is missing (confidence 0).
4. After `LOST_AFTER_FRAMES` missing frames in a row the track is dropped and step 1 runs again.
Boxes are (x0, y0, x1, y1) in continuous pixels of the image the detector sees, from the body landmarks with
visibility >= `VISIBLE`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

MAX_PEOPLE = 3
"""Most people looked for when (re)starting a track."""
SEARCH_MARGIN = 0.35
"""Growth of the track box on every side, as a fraction of its size, for the tracking detector's view."""
MISS_MARGIN_STEP = 0.1
"""Extra growth per missed frame, so a subject who moved while undetected is found again."""
RETRY_MARGIN = 0.1
"""Growth of the track box for the single-image retry after an inconsistent detection."""
MAX_JUMP = 0.5
"""Largest accepted move of the box centre from one accepted frame to the next, as a fraction of the track size."""
MAX_SCALE = 1.5
"""Largest accepted change of box size (either way) between accepted frames."""
LOST_AFTER_FRAMES = 30
"""Missing frames in a row after which the track is dropped and the main subject is chosen again."""
VISIBLE = 0.5
"""Body landmarks with at least this visibility define the box (all landmarks if fewer than `MIN_BOX_POINTS`)."""
MIN_BOX_POINTS = 4


@dataclasses.dataclass(frozen=True)
class Landmarks:
    """One person's Holistic landmarks: x, y in continuous pixels of the detector's image, then confidence."""

    body: np.ndarray
    """(33, 3): x, y, visibility."""
    left_hand: np.ndarray
    """(21, 3): x, y, 1 (detected) or all zeros (not detected); the subject's own left hand."""
    right_hand: np.ndarray
    """(21, 3)."""
    face: np.ndarray
    """(478, 3): refined face mesh with irises."""


Detector = Callable[[np.ndarray], "Landmarks | None"]
"""A single-person detector: image (H, W, 3) -> the landmarks of one person, or None."""


def body_box(body: np.ndarray) -> np.ndarray:
    """Box (x0, y0, x1, y1) around the visible body landmarks of one (33, 3) body."""
    points = body[body[:, 2] >= VISIBLE, :2]
    if len(points) < MIN_BOX_POINTS:
        points = body[:, :2]
    return np.concatenate([points.min(axis=0), points.max(axis=0)])


def box_size(box: np.ndarray) -> float:
    """The larger side of a box, at least one pixel."""
    return float(max(box[2] - box[0], box[3] - box[1], 1.0))


def grow_box(box: np.ndarray, margin: float, image_size: tuple[int, int]) -> np.ndarray:
    """Grow a box by `margin` of its size on every side, clipped to the (width, height) image."""
    pad = margin * box_size(box)
    width, height = image_size
    return np.array([max(box[0] - pad, 0.0), max(box[1] - pad, 0.0),
                     min(box[2] + pad, width), min(box[3] + pad, height)])


def subject_score(box: np.ndarray, image_size: tuple[int, int]) -> float:
    """Main-subject score of a person's box: height fraction times centrality (see the module docstring)."""
    width, height = image_size
    centre = 0.5 * (box[:2] + box[2:])
    half_diagonal = 0.5 * float(np.hypot(width, height))
    centrality = max(0.0, 1.0 - float(np.hypot(*(centre - (width / 2, height / 2)))) / half_diagonal)
    return (float(box[3] - box[1]) / height) * centrality


def is_consistent(track: np.ndarray, box: np.ndarray) -> bool:
    """Whether a detected box continues the track box (centre jump and size change within limits)."""
    size, new_size = box_size(track), box_size(box)
    jump = float(np.hypot(*(0.5 * (box[:2] + box[2:]) - 0.5 * (track[:2] + track[2:]))))
    return jump <= MAX_JUMP * size and 1.0 / MAX_SCALE <= new_size / size <= MAX_SCALE


def keep_region(image: np.ndarray, box: np.ndarray) -> np.ndarray:
    """A copy of the image that is black outside `box` (continuous pixels)."""
    x0, y0 = int(np.floor(box[0])), int(np.floor(box[1]))
    x1, y1 = int(np.ceil(box[2])), int(np.ceil(box[3]))
    out = np.zeros_like(image)
    out[y0:y1, x0:x1] = image[y0:y1, x0:x1]
    return out


def blank_region(image: np.ndarray, box: np.ndarray) -> np.ndarray:
    """A copy of the image that is black inside `box`."""
    x0, y0 = int(np.floor(box[0])), int(np.floor(box[1]))
    x1, y1 = int(np.ceil(box[2])), int(np.ceil(box[3]))
    out = image.copy()
    out[y0:y1, x0:x1] = 0
    return out


def find_people(image: np.ndarray, detect: Detector) -> list[Landmarks]:
    """Everyone a single-person detector finds, by blanking each found person's (grown) box and asking again."""
    people: list[Landmarks] = []
    size = (image.shape[1], image.shape[0])
    for _ in range(MAX_PEOPLE):
        person = detect(image)
        if person is None:
            break
        people.append(person)
        image = blank_region(image, grow_box(body_box(person.body), RETRY_MARGIN, size))
    return people


@dataclasses.dataclass
class SubjectTracker:
    """The main subject's track in one view: its last accepted box and the missing frames since."""

    box: np.ndarray | None = None
    """Last accepted box (x0, y0, x1, y1), or None when there is no track."""
    misses: int = 0
    """Frames in a row without an accepted detection."""

    def state(self) -> np.ndarray:
        """The track as 5 floats (box, misses; NaN box when there is none), for the resume files."""
        box = np.full(4, np.nan) if self.box is None else self.box
        return np.append(box, self.misses).astype(np.float64)

    @classmethod
    def from_state(cls, state: np.ndarray) -> SubjectTracker:
        box = None if np.isnan(state[0]) else np.asarray(state[:4], dtype=np.float64)
        return cls(box=box, misses=int(state[4]))

    def _accept(self, person: Landmarks) -> Landmarks:
        self.box, self.misses = body_box(person.body), 0
        return person

    def _miss(self) -> None:
        self.misses += 1
        if self.misses >= LOST_AFTER_FRAMES:
            self.box, self.misses = None, 0

    def step(self, image: np.ndarray, tracking: Detector, single: Detector) -> Landmarks | None:
        """Detect the main subject in the next frame (rules in the module docstring); None when missing.

        `tracking` may keep state between frames (MediaPipe's tracking mode); `single` must not.
        """
        size = (image.shape[1], image.shape[0])
        if self.box is None:
            people = find_people(image, single)
            if not people:
                return None
            return self._accept(max(people, key=lambda person: subject_score(body_box(person.body), size)))
        region = grow_box(self.box, SEARCH_MARGIN + MISS_MARGIN_STEP * self.misses, size)
        person = tracking(keep_region(image, region))
        if person is not None and is_consistent(self.box, body_box(person.body)):
            return self._accept(person)
        if person is not None:  # the tracker jumped to someone else: look again, closer to the track
            person = single(keep_region(image, grow_box(self.box, RETRY_MARGIN, size)))
            if person is not None and is_consistent(self.box, body_box(person.body)):
                return self._accept(person)
        self._miss()
        return None
