"""The paper's fold detector.

Method ("Towards Robotic Garment Folding: A Vision Approach for Fold Detection"):

1. Background removal (HSV saturation/value on a white table, or the fitted table plane from depth); the garment
   contour approximated by a closed Ramer-Douglas-Peucker polygon; every polygon edge is a candidate fold axis.
   (The front end shared with the improved variant: :mod:`cml.classic.folds.front_end`.)
2. Depth as a grayscale height map; watershed into regions of similar height, seeded (as the authors' code does)
   from the areas where the map's gradient is low; the region with the highest mean is the fold (the flap lying
   on top).
3. Paths from that region's centroid to every edge midpoint; bumpiness ``B = sum_i |path(i) - path(i-1)|`` of
   each path's profile, sampled, as in the authors' code, on the labelled watershed image where every region
   carries its mean height, with the samples on the background dropped and only the paths that cross the
   garment contour once kept; the lowest ``B`` is the unfold direction (ties: the longest edge, see
   :func:`choose_path`).
4. Pick: where that line crosses the highest region's border, the crossing farthest from the garment border.
   Place: the pick reflected through the point where the line meets the garment edge.

Earlier versions of this module departed from the authors' implementation in four places, each now gone or an
option: the profile was the per-pixel grey map with the background at 0 (so a path ending at the crease paid
the flap's height on its last samples), ties went to the lowest edge index (so the answer depended on where
the polygon started), markers were the flat areas of 8 grey-level bands (``watershed_markers="bands"``), and
edges under 12 px were skipped (``min_edge_px``, default 0).

Usage::

    det = detect_folds_paper(depth_uint16_mm, rgb=None)
    det.pick, det.place, det.direction   # pixels (x, y); unit vector
"""

from __future__ import annotations

import cv2
import numpy as np

from cml.classic.folds.config import FoldConfig, paper_config
from cml.classic.folds.front_end import Frame, StageTimer, finish, front_end
from cml.classic.folds.preprocess import lookup_nearest, masked_box_mean, polygon_edges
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


def _marker_areas(gray: np.ndarray, inner: np.ndarray, config: FoldConfig) -> list[np.ndarray]:
    """Candidate marker areas ((H, W) uint8 masks inside ``inner``), before erosion and the size filter."""
    if config.watershed_markers == "bands":
        band = (gray.astype(np.int32) * config.watershed_levels) // 256
        return [((band == level) & inner).astype(np.uint8) for level in range(config.watershed_levels)]
    smooth = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = np.hypot(gx, gy) / 8.0  # a 3x3 Sobel sums 8 weights: grey levels per pixel
    return [((magnitude <= config.marker_max_gradient) & inner).astype(np.uint8)]


def watershed_markers(gray: np.ndarray, garment: np.ndarray, config: FoldConfig) -> np.ndarray:
    """Step 2b, seeds: (H, W) int32, 1 outside the garment (dilated by a pixel), 2.. one label per marker, 0 to flood.

    ``watershed_markers="low_gradient"`` (the authors' seeding): the areas where the grey map is flat, i.e. its
    gradient is at most ``marker_max_gradient``; ``"bands"``: the flat areas of ``watershed_levels`` grey-level
    bands. Either way each area is eroded by ``marker_erode_px`` (so seeds stay off the steps between heights) and
    every connected piece of at least ``min_marker_px`` pixels is one marker; without any, the eroded garment is
    one.
    """
    markers = np.zeros(gray.shape, np.int32)
    outside = cv2.dilate((~garment).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    erode_k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * config.marker_erode_px + 1,) * 2)
    inner = cv2.erode(garment.astype(np.uint8), erode_k) > 0
    next_label = 2
    for sel in _marker_areas(gray, inner, config):
        if config.marker_erode_px > 0:
            sel = cv2.erode(sel, erode_k)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(sel, connectivity=8)
        big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= config.min_marker_px) + 1
        if len(big) == 0:
            continue
        lut = np.zeros(n, np.int32)
        lut[big] = np.arange(next_label, next_label + len(big), dtype=np.int32)
        mapped = lut[np.asarray(lab, np.intp)]
        markers = np.where(mapped > 0, mapped, markers)
        next_label += len(big)
    markers[outside] = 1
    if next_label == 2:
        markers[inner] = 2
    return markers


def watershed_regions(gray: np.ndarray, garment: np.ndarray, config: FoldConfig) -> np.ndarray:
    """Step 2b: (H, W) int32 labels 1..R of regions of similar height inside the garment (0 outside).

    OpenCV's watershed floods the grey map from :func:`watershed_markers`; boundary pixels join a neighbouring
    region, and garment pixels the background flood reached join the region next to them.
    """
    markers = watershed_markers(gray, garment, config)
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


def region_mean_image(regions: np.ndarray, region_heights: np.ndarray) -> np.ndarray:
    """The labelled watershed image with every region carrying its mean height: (H, W) float32 (0 outside).

    Args:
        regions: (H, W) int32 labels, 0 outside the garment, 1..R regions.
        region_heights: (R,) mean height of each region (``region_heights[r - 1]`` for label ``r``).
    """
    lut = np.concatenate([[0.0], np.asarray(region_heights, np.float64)]).astype(np.float32)
    return lut[regions]


def bumpiness_paths(
    start: np.ndarray, polygon: np.ndarray, profile_image: np.ndarray, garment: np.ndarray, config: FoldConfig
) -> list[CandidatePath]:
    """Step 3: one path per polygon edge, from ``start`` to the edge midpoint, scored by its bumpiness.

    The path is sampled every ``path_step_px`` (nearest pixel) on ``profile_image``, the region-mean watershed
    image (:func:`region_mean_image`): samples that fall on the background (off ``garment``) are dropped, and
    ``B = sum |h(i) - h(i-1)|`` runs over the rest. A path that crosses the garment contour more than once (it
    leaves the garment and comes back, e.g. across the gap between two legs) is no candidate; when that leaves
    none, every path is kept. Edges shorter than ``min_edge_px`` are skipped unless all are (0: none is).

    Returns:
        The candidates in polygon-edge order (``edge`` is the polygon edge index).
    """
    a, b = polygon_edges(polygon)
    lengths = np.linalg.norm(b - a, axis=1)
    use = lengths >= config.min_edge_px
    if not use.any():
        use[:] = True
    kept: list[CandidatePath] = []
    crossing: list[CandidatePath] = []
    for i in np.flatnonzero(use):
        mid = (0.5 * (a[i] + b[i])).astype(np.float32)
        n = max(int(np.ceil(float(np.linalg.norm(mid - start)) / config.path_step_px)) + 1, 2)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = start[None, :] + t * (mid - start)[None, :]
        on_garment = lookup_nearest(garment, pts, False)
        profile = lookup_nearest(profile_image, pts, 0.0)[on_garment]
        score = float(np.abs(np.diff(profile.astype(np.float64))).sum()) if len(profile) > 1 else 0.0
        path = CandidatePath(start.astype(np.float32), mid, int(i), score)
        crossings = int(np.count_nonzero(on_garment[1:] != on_garment[:-1]))
        (kept if crossings <= 1 else crossing).append(path)
    return kept or sorted(crossing, key=lambda p: p.edge)


def choose_path(paths: list[CandidatePath], polygon: np.ndarray, tie_tol: float = 1e-3) -> int:
    """Index into ``paths`` of the lowest bumpiness; the tie rule decides between equal scores.

    Tie rule (within ``tie_tol`` grey levels of the lowest ``B``): the path to the longest polygon edge, then the
    edge midpoint with the smallest ``(x, y)``. It depends on the edges, not on where the polygon starts or
    which way it runs. The rule matters: a path to a flap side runs along the crease without leaving the flap
    and ties with the path to the crease (both ``B = 0`` on a clean region-mean image); the crease spans the
    whole width of the fold, a side only its own part of the outline.
    """
    a, b = polygon_edges(polygon)
    scores = np.array([p.score for p in paths])
    tied = [k for k in range(len(paths)) if scores[k] <= scores.min() + tie_tol]

    def key(k: int) -> tuple[float, float, float]:
        edge = paths[k].edge
        mid = 0.5 * (a[edge] + b[edge])
        return (-round(float(np.linalg.norm(b[edge] - a[edge])), 6), round(float(mid[0]), 6), round(float(mid[1]), 6))

    return min(tied, key=key)


def _march(mask: np.ndarray, origin: np.ndarray, unit: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Membership of ``mask`` at ``origin + t * unit`` (False outside the image): (M,) bool."""
    return lookup_nearest(mask, origin[None, :] + t[:, None] * unit[None, :], False)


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
    profile_image = region_mean_image(regions, region_heights)
    paths = bumpiness_paths(centre, frame.polygon, profile_image, frame.garment, config)
    chosen = choose_path(paths, frame.polygon)
    timer.lap("paths")
    pick, place, edge_point = paper_pick_place(centre, paths[chosen].end, flap, frame.garment)
    unit = paths[chosen].end - centre
    perp = np.array([-unit[1], unit[0]], np.float32)
    fold_line = np.stack([edge_point, edge_point + perp])
    method = "paper+oracle" if oracle_flap is not None else "paper"
    return finish(method, frame, regions, region_heights, flap, paths, chosen, pick, place, fold_line, timer)
