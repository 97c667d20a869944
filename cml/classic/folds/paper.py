"""The paper's fold detector.

Method ("Towards Robotic Garment Folding: A Vision Approach for Fold Detection"):

1. Background removal (HSV saturation/value on a white table, or the fitted table plane from depth); the garment
   contour approximated by a closed Ramer-Douglas-Peucker polygon; every polygon edge is a candidate fold axis.
   (The front end shared with the improved variant: :mod:`cml.classic.folds.front_end`.)
2. Depth as a grayscale height map; watershed into regions of similar height; the region with the highest mean
   is the fold (the flap lying on top).
3. Paths from that region's centroid to every edge midpoint; bumpiness ``B = sum_i |path(i) - path(i-1)|`` of
   each path's height profile; the lowest ``B`` is the unfold direction.
4. Pick: where that line crosses the highest region's border, the crossing farthest from the garment border.
   Place: the pick reflected through the point where the line meets the garment edge.

Usage::

    det = detect_folds_paper(depth_uint16_mm, rgb=None)
    det.pick, det.place, det.direction   # pixels (x, y); unit vector
"""

from __future__ import annotations

import cv2
import numpy as np

from cml.classic.folds.config import FoldConfig, paper_config
from cml.classic.folds.front_end import Frame, StageTimer, finish, front_end
from cml.classic.folds.preprocess import masked_box_mean, polygon_edges, sample_line
from cml.classic.folds.result import CandidatePath, FoldDetection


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
