"""The paper's fold detector, and the entry point shared by both detectors.

Method ("Towards Robotic Garment Folding: A Vision Approach for Fold Detection"):

1. Background removal (HSV saturation/value on a white table, or the fitted table plane from depth); the garment
   contour approximated by a closed Ramer-Douglas-Peucker polygon; every polygon edge is a candidate fold axis.
2. Depth as a grayscale height map; watershed into regions of similar height; the region with the highest mean
   is the fold (the flap lying on top).
3. Paths from that region's centroid to every edge midpoint; bumpiness ``B = sum_i |path(i) - path(i-1)|`` of
   each path's height profile; the lowest ``B`` is the unfold direction.
4. Pick: where that line crosses the highest region's border, the crossing farthest from the garment border.
   Place: the pick reflected through the point where the line meets the garment edge.

Usage::

    det = detect_folds(depth_uint16_mm, rgb=None, method="improved")
    det.pick, det.place, det.direction   # pixels (x, y); unit vector
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from cml.classic.folds.config import FoldConfig, improved_config, paper_config
from cml.classic.folds.preprocess import (
    clip_to_mask,
    contour_polygon,
    depth_to_metres,
    fit_table_plane,
    garment_mask_depth,
    garment_mask_hsv,
    height_above_plane,
    masked_box_mean,
    polygon_edges,
    sample_line,
    table_mask,
)
from cml.classic.folds.result import CandidatePath, FoldDetection

Method = Literal["paper", "improved"]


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


def grayscale_height(frame: Frame, config: FoldConfig) -> np.ndarray:
    """Step 2a: (H, W) uint8 grayscale height map inside the garment (255 = highest), median filtered.

    ``height_source="raw"`` inverts the depth (the paper; a tilted table becomes a ramp), ``"plane"`` uses the
    height above the table plane. Invalid pixels take the mean of their valid neighbours.
    """
    g = frame.garment
    if config.height_source == "raw":
        value = np.where(frame.valid, -frame.depth_m, 0.0).astype(np.float32)
    else:
        value = frame.height_m
    ok = g & frame.valid
    if ok.sum() < 10:
        ok = g
    lo, hi = np.percentile(value[ok], config.gray_percentiles)
    filled = np.where(frame.valid, value, masked_box_mean(value, frame.valid, 9))
    gray = np.clip((filled - lo) / max(float(hi - lo), 1e-9) * 255.0, 0, 255).astype(np.uint8)
    gray[~g] = 0
    if config.median_px > 1:
        gray = cv2.medianBlur(gray, config.median_px)
    return gray


def watershed_regions(gray: np.ndarray, garment: np.ndarray, config: FoldConfig) -> np.ndarray:
    """Step 2b: (H, W) int32 labels 1..R of regions of similar height inside the garment (0 outside).

    Markers are the eroded flat areas of ``watershed_levels`` grey-level bands (connected pieces of at least
    ``min_marker_px`` pixels); OpenCV's watershed floods the rest; boundary pixels join a neighbouring region.
    """
    h, w = gray.shape
    markers = np.zeros((h, w), np.int32)
    outside = cv2.dilate((~garment).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    erode_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * config.marker_erode_px + 1,) * 2)
    inner = cv2.erode(garment.astype(np.uint8), erode_k) > 0
    band = (gray.astype(np.int32) * config.watershed_levels) // 256
    next_label = 2
    for level in range(config.watershed_levels):
        sel = ((band == level) & inner).astype(np.uint8)
        if config.marker_erode_px > 0:
            sel = cv2.erode(sel, erode_k)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(sel, connectivity=8)
        big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= config.min_marker_px) + 1
        if len(big) == 0:
            continue
        lut = np.zeros(n, np.int32)
        lut[big] = np.arange(next_label, next_label + len(big), dtype=np.int32)
        mapped = lut[lab]
        markers = np.where(mapped > 0, mapped, markers)
        next_label += len(big)
    markers[outside] = 1
    if next_label == 2:
        markers[inner] = 2
    flooded = cv2.watershed(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), markers)
    border = flooded == -1
    if border.any():
        grown = cv2.dilate(np.where(border, 0, flooded).astype(np.float32), np.ones((3, 3), np.uint8))
        flooded = np.where(border, grown.astype(np.int32), flooded)
    labels = np.where(garment & (flooded >= 2), flooded - 1, 0).astype(np.int32)
    # Relabel 1..R without gaps.
    present = np.unique(labels[labels > 0])
    lut = np.zeros(int(labels.max()) + 1, np.int32)
    lut[present] = np.arange(1, len(present) + 1, dtype=np.int32)
    labels = lut[labels]
    if len(present) == 0:
        labels[garment] = 1
        return labels
    # Garment pixels the background flood reached join the neighbouring region (grown a pixel at a time).
    missing = garment & (labels == 0)
    for _ in range(64):
        if not missing.any():
            break
        grown = cv2.dilate(labels.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
        labels = np.where(missing, grown, labels)
        missing = garment & (labels == 0)
    return labels


def highest_region(
    labels: np.ndarray, height: np.ndarray, garment: np.ndarray, config: FoldConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Step 2c: ``(region_heights (R,) float32, flap (H, W) bool)``: mean height per region, and the highest
    region among those covering at least ``min_region_frac`` of the garment (tiny noise regions cannot win)."""
    n = int(labels.max())
    if n == 0:
        return np.zeros(0, np.float32), garment.copy()
    flat = labels.ravel()
    area = np.bincount(flat, minlength=n + 1)[1:].astype(np.float64)
    total = np.bincount(flat, weights=height.ravel().astype(np.float64), minlength=n + 1)[1:]
    means = (total / np.maximum(area, 1)).astype(np.float32)
    eligible = area >= config.min_region_frac * max(int(garment.sum()), 1)
    if not eligible.any():
        eligible = area == area.max()
    best = int(np.argmax(np.where(eligible, means, -np.inf))) + 1
    return means, labels == best


def bumpiness_paths(
    start: np.ndarray, polygon: np.ndarray, height: np.ndarray, config: FoldConfig
) -> list[CandidatePath]:
    """Step 3: one path per polygon edge (edges shorter than ``min_edge_px`` skipped unless all are short),
    from ``start`` to the edge midpoint, scored by ``B = sum |h(i) - h(i-1)|`` sampled every ``path_step_px``."""
    a, b = polygon_edges(polygon)
    lengths = np.linalg.norm(b - a, axis=1)
    use = lengths >= config.min_edge_px
    if not use.any():
        use[:] = True
    paths = []
    for i in np.flatnonzero(use):
        mid = (0.5 * (a[i] + b[i])).astype(np.float32)
        profile = sample_line(height, start, mid, config.path_step_px)
        paths.append(CandidatePath(start.astype(np.float32), mid, int(i), float(np.abs(np.diff(profile)).sum())))
    return paths


def _march(mask: np.ndarray, origin: np.ndarray, unit: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Membership of ``mask`` at ``origin + t * unit`` (False outside the image): (M,) bool."""
    h, w = mask.shape
    pts = origin[None, :] + t[:, None] * unit[None, :]
    xi, yi = np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.zeros(len(t), bool)
    out[inside] = mask[yi[inside], xi[inside]]
    return out


def paper_pick_place(
    centre: np.ndarray, target: np.ndarray, flap: np.ndarray, garment: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 4: ``(pick (2,), place (2,), edge_point (2,))`` for the unfold line ``centre -> target``.

    Pick: the crossing of the line with the flap border that lies farthest from the garment border (the flap's
    free edge). Place: the pick reflected through ``edge_point``, where the line leaves the garment towards
    ``target``.
    """
    d = target - centre
    norm = float(np.linalg.norm(d))
    unit = d / norm if norm > 1e-6 else np.array([1.0, 0.0], np.float32)
    reach = float(np.hypot(*garment.shape))
    t = np.arange(-reach, reach, 1.0)
    on_flap = _march(flap, centre, unit, t)
    on_garment = _march(garment, centre, unit, t)
    zero = int(np.searchsorted(t, 0.0))
    # The garment edge towards the target: last garment pixel of the run that contains the centre.
    fwd = np.flatnonzero(~on_garment[zero:])
    edge_t = t[zero + fwd[0] - 1] if len(fwd) and fwd[0] > 0 else 0.0
    edge_point = centre + edge_t * unit
    change = np.flatnonzero(on_flap[1:] != on_flap[:-1])
    border_t = np.concatenate([t[change][on_flap[change]], t[change + 1][on_flap[change + 1]]])
    if len(border_t) == 0:
        pick = centre.copy()
    else:
        dist = cv2.distanceTransform(garment.astype(np.uint8), cv2.DIST_L2, 3)
        pts = centre[None, :] + border_t[:, None] * unit[None, :]
        xi = np.clip(np.round(pts[:, 0]).astype(int), 0, garment.shape[1] - 1)
        yi = np.clip(np.round(pts[:, 1]).astype(int), 0, garment.shape[0] - 1)
        pick = pts[int(np.argmax(dist[yi, xi]))]
    place = 2.0 * edge_point - pick
    return pick.astype(np.float32), place.astype(np.float32), edge_point.astype(np.float32)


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


def detect_folds_paper(
    depth: np.ndarray,
    rgb: np.ndarray | None = None,
    config: FoldConfig | None = None,
    *,
    oracle_garment: np.ndarray | None = None,
    oracle_flap: np.ndarray | None = None,
) -> FoldDetection:
    """The paper's detector on one frame.

    Args:
        depth: (H, W) uint16 millimetres or float metres (0 invalid).
        rgb: optional (H, W, 3) uint8 RGB registered to ``depth`` (HSV background removal).
        config: defaults to :func:`~cml.classic.folds.config.paper_config`.
        oracle_garment: optional (H, W) bool ground-truth garment mask replacing step 1's segmentation.
        oracle_flap: optional (H, W) bool ground-truth flap replacing the watershed's highest region.

    Returns:
        A :class:`~cml.classic.folds.result.FoldDetection` (``method`` is ``"paper"`` or ``"paper+oracle"``).
    """
    config = config or paper_config()
    timer = StageTimer()
    frame = front_end(depth, rgb, config, timer, oracle_garment)
    gray = grayscale_height(frame, config)
    timer.lap("heightmap")
    if oracle_flap is not None:
        flap = oracle_flap.astype(bool) & frame.garment
        regions = np.where(frame.garment, np.where(flap, 1, 2), 0).astype(np.int32)
        region_heights = np.array([gray[flap].mean() if flap.any() else 0.0, gray[frame.garment & ~flap].mean()])
        region_heights = region_heights.astype(np.float32)
    else:
        regions = watershed_regions(gray, frame.garment, config)
        region_heights, flap = highest_region(regions, gray, frame.garment, config)
    timer.lap("watershed")
    ys, xs = np.nonzero(flap if flap.any() else frame.garment)
    centre = np.array([xs.mean(), ys.mean()], np.float32)
    paths = bumpiness_paths(centre, frame.polygon, gray.astype(np.float32), config)
    chosen = int(np.argmin([p.score for p in paths]))
    timer.lap("paths")
    pick, place, edge_point = paper_pick_place(centre, paths[chosen].end, flap, frame.garment)
    unit = paths[chosen].end - centre
    perp = np.array([-unit[1], unit[0]], np.float32)
    fold_line = np.stack([edge_point, edge_point + perp])
    method = "paper+oracle" if oracle_flap is not None else "paper"
    return finish(method, frame, regions, region_heights, flap, paths, chosen, pick, place, fold_line, timer)


def detect_folds(
    depth: np.ndarray,
    rgb: np.ndarray | None = None,
    config: FoldConfig | None = None,
    method: Method = "improved",
    *,
    oracle_garment: np.ndarray | None = None,
    oracle_flap: np.ndarray | None = None,
) -> FoldDetection:
    """Detect the top fold and an unfold move with the chosen method (same arguments as the detectors)."""
    if method == "paper":
        return detect_folds_paper(depth, rgb, config, oracle_garment=oracle_garment, oracle_flap=oracle_flap)
    if method == "improved":
        from cml.classic.folds.improved import detect_folds_improved

        return detect_folds_improved(
            depth, rgb, config or improved_config(), oracle_garment=oracle_garment, oracle_flap=oracle_flap
        )
    raise ValueError(f"detect_folds: method must be 'paper' or 'improved', got {method!r}")
