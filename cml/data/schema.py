"""The one sample schema every reader returns and every consumer accepts."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cml.data.tables import NO_CATEGORY, NUM_LANDMARKS, category_name


@dataclass
class Sample:
    """One annotated garment image.

    Attributes:
        image: (H, W, 3) uint8 RGB.
        landmarks: (8, 2) float32 pixel coordinates ``(x, y)`` in :data:`~cml.data.tables.LANDMARK_NAMES`
            order. Rows are never dropped; an absent landmark has ``visible == 0``.
        visible: (8,) uint8, 1 where the landmark is annotated and visible.
        in_picture: (8,) uint8, 1 where the landmark lies inside the picture (it may still be occluded).
        bbox: (4,) float32 ``(x1, y1, x2, y2)`` pixels, ``x2 > x1`` and ``y2 > y1``.
        category: 0-based DeepFashion-50 index, or :data:`~cml.data.tables.NO_CATEGORY`.
        depth: optional (H, W) float32 metres, 0 where invalid.
        attributes: optional (1000,) int8 in {-1, 0, 1} (DeepFashion: -1 absent, 1 present, 0 unknown).
        source: the file the sample was read from (for error messages and reports).
        meta: free-form reader extras (e.g. CTU ``shape``, fold lines, In-Lab split).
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
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def category_name(self) -> str:
        return category_name(self.category)

    def validate(self) -> None:
        """Raise ``ValueError`` naming :attr:`source` when any field breaks the schema."""
        where = self.source or "<sample>"
        img = self.image
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"{where}: image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        h, w = img.shape[:2]
        if self.landmarks.shape != (NUM_LANDMARKS, 2) or self.landmarks.dtype != np.float32:
            raise ValueError(f"{where}: landmarks must be (8, 2) float32, got {self.landmarks.shape}")
        for name in ("visible", "in_picture"):
            arr = getattr(self, name)
            if arr.shape != (NUM_LANDMARKS,):
                raise ValueError(f"{where}: {name} must be (8,), got {arr.shape}")
        if not np.all(np.isfinite(self.landmarks[self.visible > 0])):
            raise ValueError(f"{where}: visible landmark with a non-finite coordinate")
        if self.bbox.shape != (4,) or not np.all(np.isfinite(self.bbox)):
            raise ValueError(f"{where}: bbox must be 4 finite numbers, got {self.bbox}")
        x1, y1, x2, y2 = self.bbox
        if not (x2 > x1 and y2 > y1):
            raise ValueError(f"{where}: empty or negative bbox {self.bbox.tolist()}")
        if self.depth is not None and self.depth.ndim != 2:
            # Depth may have its own resolution (CTU's Xtion depth is not registered to the colour image).
            raise ValueError(f"{where}: depth must be 2-D (H, W) metres, got {self.depth.shape}")
        del h, w


def empty_landmarks() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zeroed ``(landmarks (8, 2) float32, visible (8,) uint8, in_picture (8,) uint8)``."""
    return (
        np.zeros((NUM_LANDMARKS, 2), np.float32),
        np.zeros(NUM_LANDMARKS, np.uint8),
        np.zeros(NUM_LANDMARKS, np.uint8),
    )


def as_path(p: str | Path) -> Path:
    return Path(p).expanduser()
