"""The one sample schema every reader returns and every consumer accepts.

Readers parse annotation files into :class:`Annotation` records (no pixels, cheap to hold for 300k images);
:func:`load_sample` reads the pixels and returns a validated :class:`Sample`. Repairs of small real-world defects
(a bbox a pixel past the image edge, placeholder coordinates on landmarks that are not in the picture) happen in one
place, :func:`repair_and_check`, the same way for every dataset, and are reported as warnings.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from cml.data.errors import DataError, ProblemReport
from cml.data.io import read_depth, read_image
from cml.data.tables import NO_CATEGORY, NUM_CATEGORIES, NUM_LANDMARKS, category_name

#: How far (pixels) a bbox or visible landmark may stick out of the image and still be repaired by clipping.
EDGE_TOLERANCE_PX = 2.0


@dataclass
class Annotation:
    """One annotated garment image, without its pixels.

    Attributes:
        image_path: the colour image file.
        landmarks: (8, 2) float32 pixel ``(x, y)`` in :data:`~cml.data.tables.LANDMARK_NAMES` order (image-left/right,
            DeepFashion's convention). Rows are never dropped.
        visible: (8,) uint8, 1 where the landmark is annotated and visible.
        in_picture: (8,) uint8, 1 where the landmark lies inside the picture (it may still be occluded).
        bbox: (4,) float32 ``(x1, y1, x2, y2)`` pixels.
        category: 0-based DeepFashion-50 index, or :data:`~cml.data.tables.NO_CATEGORY`.
        attributes: optional (1000,) int8 in {-1, 0, 1} (DeepFashion: -1 absent, 1 present, 0 unknown).
        depth_path: optional 16-bit millimetre depth PNG.
        source: ``file:line`` of the annotation (for messages).
        split: ``train`` / ``val`` / ``test`` or ``""``.
        meta: reader extras (CTU polygon and fold lines, garment type, ...).
    """

    image_path: Path
    landmarks: np.ndarray
    visible: np.ndarray
    in_picture: np.ndarray
    bbox: np.ndarray
    category: int = NO_CATEGORY
    attributes: np.ndarray | None = None
    depth_path: Path | None = None
    source: str = ""
    split: str = ""
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def category_name(self) -> str:
        return category_name(self.category)


@dataclass
class Sample:
    """An :class:`Annotation` with its pixels.

    Attributes:
        image: (H, W, 3) uint8 RGB.
        landmarks, visible, in_picture, bbox, category, attributes, source, split, meta: as in :class:`Annotation`.
        depth: optional (H_d, W_d) float32 metres, 0 where invalid. Its resolution may differ from the image's
            (CTU's depth is not registered to the colour image); ``meta["depth_registered"]`` says.
    """

    image: np.ndarray
    landmarks: np.ndarray
    visible: np.ndarray
    in_picture: np.ndarray
    bbox: np.ndarray
    category: int = NO_CATEGORY
    depth: np.ndarray | None = None
    attributes: np.ndarray | None = None
    source: str = ""
    split: str = ""
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def category_name(self) -> str:
        return category_name(self.category)


def empty_landmarks() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zeroed ``(landmarks (8, 2) float32, visible (8,) uint8, in_picture (8,) uint8)``."""
    return (
        np.zeros((NUM_LANDMARKS, 2), np.float32),
        np.zeros(NUM_LANDMARKS, np.uint8),
        np.zeros(NUM_LANDMARKS, np.uint8),
    )


def check_annotation(ann: Annotation, report: ProblemReport | None = None) -> Annotation:
    """Checks that need no pixels; repairs placeholder coordinates. Returns a (possibly repaired) copy.

    Raises:
        DataError: NaN or infinite coordinates on an in-picture landmark or the bbox, an empty or negative bbox,
            an unknown category, malformed arrays.
    """
    where = ann.source or str(ann.image_path)
    if ann.landmarks.shape != (NUM_LANDMARKS, 2):
        raise DataError.at(where, f"landmarks must be (8, 2), got {ann.landmarks.shape}")
    for name in ("visible", "in_picture"):
        if getattr(ann, name).shape != (NUM_LANDMARKS,):
            raise DataError.at(where, f"{name} must have 8 entries, got {getattr(ann, name).shape}")
    if not (ann.category == NO_CATEGORY or 0 <= ann.category < NUM_CATEGORIES):
        raise DataError.at(where, f"unknown category index {ann.category} (expected 0..{NUM_CATEGORIES - 1} or -1)")
    bbox = np.asarray(ann.bbox, np.float32)
    if bbox.shape != (4,) or not np.all(np.isfinite(bbox)):
        raise DataError.at(where, f"bbox must be 4 finite numbers, got {bbox.tolist()}")
    if not (bbox[2] > bbox[0] and bbox[3] > bbox[1]):
        raise DataError.at(where, f"empty or negative bbox (x1, y1, x2, y2) = {bbox.tolist()}")
    visible = ann.visible.astype(np.uint8)
    in_picture = ann.in_picture.astype(np.uint8)
    if np.any(visible & ~in_picture.astype(bool)):
        raise DataError.at(where, "a landmark is marked visible but not in the picture")
    lms = ann.landmarks.astype(np.float32).copy()
    if not np.all(np.isfinite(lms[in_picture > 0])):
        bad = [i for i in range(NUM_LANDMARKS) if in_picture[i] and not np.all(np.isfinite(lms[i]))]
        raise DataError.at(where, f"non-finite coordinate on in-picture landmark(s) {bad}")
    placeholder = (in_picture == 0) & np.any(lms != 0, axis=1)
    if np.any(placeholder):
        lms[placeholder] = 0.0
        if report is not None:
            report.warn(where, "placeholder coordinates on landmarks not in the picture zeroed")
    return replace(ann, landmarks=lms, visible=visible, in_picture=in_picture, bbox=bbox)


def repair_and_check(sample: Sample, report: ProblemReport | None = None) -> Sample:
    """Checks that need the image size; clips a bbox or landmark just past the edge. Returns a repaired sample.

    Raises:
        DataError: a bbox or in-picture landmark more than :data:`EDGE_TOLERANCE_PX` outside the image, a bbox
            that does not overlap the image.
    """
    where = sample.source
    h, w = sample.image.shape[:2]
    bbox = sample.bbox.copy()
    lo = np.array([0, 0, 0, 0], np.float32)
    hi = np.array([w, h, w, h], np.float32)
    outside = np.maximum(lo - bbox, 0) + np.maximum(bbox - hi, 0)
    if np.any(outside > EDGE_TOLERANCE_PX):
        raise DataError.at(where, f"bbox {bbox.tolist()} lies outside the {w}x{h} image")
    if np.any(outside > 0):
        bbox = np.clip(bbox, lo, hi)
        if report is not None:
            report.warn(where, "bbox past the image edge clipped")
    lms = sample.landmarks.copy()
    inpic = sample.in_picture > 0
    lim = np.array([w - 1, h - 1], np.float32)
    over = np.maximum(-lms, 0) + np.maximum(lms - lim, 0)
    far = inpic & np.any(over > EDGE_TOLERANCE_PX, axis=1)
    if np.any(far):
        idx = np.flatnonzero(far).tolist()
        raise DataError.at(where, f"landmark(s) {idx} at {lms[far].tolist()} outside the {w}x{h} image")
    near = inpic & np.any(over > 0, axis=1)
    if np.any(near):
        lms[near] = np.clip(lms[near], 0, lim)
        if report is not None:
            report.warn(where, "landmark just past the image edge clipped")
    return replace(sample, bbox=bbox, landmarks=lms)


def load_sample(ann: Annotation, report: ProblemReport | None = None, *, with_depth: bool = True) -> Sample:
    """Read an annotation's pixels (and depth) and return a checked :class:`Sample`.

    Raises:
        DataError: missing/corrupt image or depth, or any check of :func:`check_annotation` / :func:`repair_and_check`.
    """
    ann = check_annotation(ann, report)
    image = read_image(ann.image_path)
    depth = read_depth(ann.depth_path) if (with_depth and ann.depth_path is not None) else None
    sample = Sample(
        image=image,
        landmarks=ann.landmarks,
        visible=ann.visible,
        in_picture=ann.in_picture,
        bbox=ann.bbox,
        category=ann.category,
        depth=depth,
        attributes=ann.attributes,
        source=ann.source or str(ann.image_path),
        split=ann.split,
        meta=dict(ann.meta),
    )
    return repair_and_check(sample, report)
