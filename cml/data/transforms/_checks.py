"""Argument checks shared by the transforms (one wording for every bad value)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"cml.data.transforms: {name} must be a finite number {need}, got {value!r}")
    return value


def _probability(value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"cml.data.transforms: p must be in [0, 1], got {value!r}")
    return value


def _border_value(name: str, value: Any) -> float | tuple[float, ...]:
    """A fill value as OpenCV wants it: one number, or one per channel (any sequence, e.g. a Hydra ListConfig)."""
    try:
        return float(value) if isinstance(value, (int, float, np.number)) else tuple(float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"cml.data.transforms: {name} must be a number or one number per channel, got {value!r}"
        ) from err


def _first_bbox_px(bboxes: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """(4,) float64 pixel ``(x1, y1, x2, y2)`` of the first albumentations-normalised bbox, or None."""
    if bboxes is None or len(bboxes) == 0:
        return None
    h, w = shape[:2]
    return np.asarray(bboxes[0][:4], np.float64) * np.array([w, h, w, h], np.float64)
