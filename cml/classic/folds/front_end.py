"""The front end both fold detectors share, and the common tail that assembles their result.

Step 1 of either method (depth units, frame checks, table plane, garment mask by HSV, depth or an oracle, the
closed contour polygon, the table mask) in :func:`front_end`; the stage timer; and :func:`finish`, which turns a
pick, a raw place and a fold line into a :class:`~cml.classic.folds.result.FoldDetection` (unit direction, place
clipped to the table, timings). :mod:`cml.classic.folds.paper` and :mod:`cml.classic.folds.improved` import this
module and nothing of each other.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from cml.classic.folds.config import FoldConfig
from cml.classic.folds.preprocess import (
    clip_to_mask,
    contour_polygon,
    depth_to_metres,
    fit_table_plane,
    garment_mask_depth,
    garment_mask_hsv,
    height_above_plane,
    masked_box_mean,
    table_mask,
)
from cml.classic.folds.result import CandidatePath, FoldDetection

__all__ = ["Frame", "StageTimer", "check_rgb", "finish", "front_end"]


class StageTimer:
    """Wall-clock milliseconds per named stage (``lap(name)`` closes the stage that started at the last lap)."""

    def __init__(self) -> None:
        self.t0 = self.last = time.perf_counter()
        self.ms: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + (now - self.last) * 1e3
        self.last = now

    def done(self) -> dict[str, float]:
        self.ms["total"] = (time.perf_counter() - self.t0) * 1e3
        return self.ms


@dataclass
class Frame:
    """The shared front end of one frame (step 1 of both detectors).

    Attributes:
        depth_m: (H, W) float32 metres, 0 invalid.
        valid: (H, W) bool.
        height_m: (H, W) float32 metres above the fitted table plane (0 invalid).
        garment: (H, W) bool.
        polygon: (N, 2) float32 closed RDP polygon.
        table: (H, W) bool.
        plane: (3,) inverse-depth table plane ``1/z = a u + b v + c``.
    """

    depth_m: np.ndarray
    valid: np.ndarray
    height_m: np.ndarray
    garment: np.ndarray
    polygon: np.ndarray
    table: np.ndarray
    plane: np.ndarray


def check_rgb(rgb: np.ndarray | None, shape: tuple[int, ...]) -> None:
    """Raise ``ValueError`` unless ``rgb`` is ``None`` or (H, W, 3) uint8 with the depth's ``shape`` (H, W)."""
    if rgb is None:
        return
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if rgb.shape[:2] != shape:
        raise ValueError(f"rgb {rgb.shape[:2]} must be registered to the depth {shape} for the HSV background")


def front_end(
    depth: np.ndarray,
    rgb: np.ndarray | None,
    config: FoldConfig,
    timer: StageTimer,
    oracle_garment: np.ndarray | None = None,
) -> Frame:
    """Step 1: depth in metres, table plane, garment mask (HSV, depth or oracle), polygon, table mask."""
    depth_m, valid = depth_to_metres(depth)
    background = config.background
    if background == "auto":
        background = "hsv" if rgb is not None else "depth"
    if background == "hsv" and rgb is None:
        raise ValueError("FoldConfig.background='hsv' needs an rgb image")
    check_rgb(rgb, depth_m.shape)
    coef = fit_table_plane(depth_m, valid, config)
    height_m = height_above_plane(depth_m, valid, coef)
    garment = None
    if oracle_garment is not None:
        garment = oracle_garment.astype(bool)
    elif background == "hsv":
        assert rgb is not None
        off_table = valid & (np.abs(height_m) > config.table_band_m)
        garment = garment_mask_hsv(rgb, config, allowed=~off_table)
        if garment.sum() < config.min_garment_frac * garment.size:
            garment = None  # no cloth colour in view: fall back to depth
    if garment is None:
        garment = garment_mask_depth(masked_box_mean(height_m, valid, config.smooth_px), valid, config)
    table = table_mask(height_m, valid, garment, config)
    timer.lap("background")
    polygon = contour_polygon(garment, config)
    timer.lap("polygon")
    return Frame(depth_m, valid, height_m, garment, polygon, table, coef)


def finish(
    method: str,
    frame: Frame,
    regions: np.ndarray,
    region_heights: np.ndarray,
    flap: np.ndarray,
    paths: list[CandidatePath],
    chosen: int,
    pick: np.ndarray,
    raw_place: np.ndarray,
    fold_line: np.ndarray,
    timer: StageTimer,
) -> FoldDetection:
    """Unit direction, place clipped to the table along the move, timings: the common tail of both detectors."""
    move = raw_place - pick
    n = float(np.linalg.norm(move))
    direction = (move / n if n > 1e-6 else paths[chosen].end - paths[chosen].start).astype(np.float32)
    direction /= max(float(np.linalg.norm(direction)), 1e-6)
    pick_in = pick.copy()
    h, w = frame.garment.shape
    if not frame.table[int(np.clip(round(pick[1]), 0, h - 1)), int(np.clip(round(pick[0]), 0, w - 1))]:
        ys, xs = np.nonzero(frame.garment)
        nearest = int(np.argmin((xs - pick[0]) ** 2 + (ys - pick[1]) ** 2))
        pick_in = np.array([xs[nearest], ys[nearest]], np.float32)
    place, clipped = clip_to_mask(pick_in, raw_place, frame.table)
    timer.lap("pick_place")
    return FoldDetection(
        method=method,
        garment=frame.garment,
        polygon=frame.polygon,
        regions=regions,
        region_heights=region_heights,
        flap=flap,
        paths=paths,
        chosen=chosen,
        direction=direction,
        pick=pick_in.astype(np.float32),
        place=place,
        fold_line=fold_line.astype(np.float32),
        table=frame.table,
        place_clipped=clipped,
        timings_ms=timer.done(),
    )
