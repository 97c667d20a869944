"""Improved fold detector: table-plane heights, a two-layer split, and a crease test along the contour.

Same interface and output as :func:`cml.classic.folds.paper.detect_folds_paper`. What changes and why:

- Heights are measured above the fitted table plane (a tilted table no longer looks like a ramp) and averaged
  over ``smooth_px`` windows of valid garment pixels only. With 1-3 mm cloth and a ~3 mm quantised sensor a
  single pixel cannot tell one layer from two, but the mean of a few hundred can; the table never leaks in.
- The watershed (which splits 3 mm quantisation steps into many regions) is replaced by one two-class split
  of those heights (Otsu); the upper class, cleaned, is the flap.
- The unfold axis is not the smoothest path but the crease: a polygon edge of the garment along which the flap
  touches the contour, and from which a walk perpendicular into the flap leaves it onto the lower layer (the
  flap's free edge) rather than onto the table (the flap's sides, which also lie on the contour). The crease is
  refitted to the contour points along the edge; the unfold direction is its normal and the place point is the
  pick reflected across it, which is what unfolding does.
"""

from __future__ import annotations

import cv2
import numpy as np

from cml.classic.folds.config import FoldConfig, improved_config
from cml.classic.folds.front_end import StageTimer, finish, front_end
from cml.classic.folds.preprocess import (
    lookup_nearest,
    masked_box_mean,
    polygon_edges,
    reflect_across_line_on_plane,
)
from cml.classic.folds.result import CandidatePath, FoldDetection


def otsu_threshold(values: np.ndarray, bins: int = 128) -> tuple[float, float, float]:
    """Two-class Otsu split of 1-D values: ``(threshold, mean_low, mean_high)``."""
    lo, hi = np.percentile(values, [0.5, 99.5])
    if hi <= lo:
        return float(lo), float(lo), float(lo)
    hist, edges = np.histogram(np.clip(values, lo, hi), bins=bins, range=(lo, hi))
    centres = 0.5 * (edges[:-1] + edges[1:])
    p = hist.astype(np.float64) / max(hist.sum(), 1)
    w0 = np.cumsum(p)
    mu = np.cumsum(p * centres)
    w1 = 1.0 - w0
    between = (mu[-1] * w0 - mu) ** 2 / np.maximum(w0 * w1, 1e-12)
    k = int(np.argmax(between[:-1]))
    m0 = mu[k] / max(w0[k], 1e-12)
    m1 = (mu[-1] - mu[k]) / max(w1[k], 1e-12)
    return float(edges[k + 1]), float(m0), float(m1)


def two_layer_flap(
    height_smooth: np.ndarray, garment: np.ndarray, config: FoldConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The upper layer of the garment: ``(regions (H, W) int32 {0, 1 lower, 2 upper}, heights (2,), flap)``.

    Args:
        height_smooth: (H, W) float32 metres, smoothed inside the garment.
        garment: (H, W) bool.
        config: ``layer_min_step_m``, ``layer_fallback_frac``, ``open_px``, ``min_region_frac``.
    """
    vals = height_smooth[garment]
    thr, m0, m1 = otsu_threshold(vals)
    if m1 - m0 < config.layer_min_step_m:
        thr = float(np.quantile(vals, 1.0 - config.layer_fallback_frac))
    upper = (height_smooth > thr) & garment
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (config.open_px, config.open_px))
    upper8 = cv2.morphologyEx(upper.astype(np.uint8), cv2.MORPH_OPEN, k)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(upper8, connectivity=8)
    if n > 1:
        flap = lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    else:
        flap = upper
    if not flap.any():
        flap = garment.copy()
    regions = np.where(garment, np.where(flap, 2, 1), 0).astype(np.int32)
    heights = np.array(
        [height_smooth[garment & ~flap].mean() if (garment & ~flap).any() else 0.0, height_smooth[flap].mean()],
        np.float32,
    )
    return regions, heights, flap


def crease_scores(
    polygon: np.ndarray, flap: np.ndarray, garment: np.ndarray, config: FoldConfig, samples: int = 24
) -> tuple[list[CandidatePath], np.ndarray, np.ndarray, np.ndarray]:
    """Score every polygon edge as the crease.

    For each edge, ``samples`` points just inside it (``crease_inset_px``) test whether the flap touches the edge
    there; from each touching point a walk along the inward normal (``crease_march_px``) finds where the flap
    ends, and whether the next pixels are garment (the flap's free edge lies on the lower layer) or table.
    ``score = touching length (px) * fraction of walks that end on the garment``.

    Returns:
        ``(paths, inward_normals (N, 2), exit_dist (N, samples) px or NaN, exits_on_garment (N, samples) bool)``
        for the N polygon edges (``paths[i].edge == i``).
    """
    a, b = polygon_edges(polygon)
    area2 = float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))
    d = b - a
    length = np.maximum(np.linalg.norm(d, axis=1), 1e-6)
    tang = d / length[:, None]
    left = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    inward = left if area2 > 0 else -left
    s = np.linspace(0.08, 0.92, samples)
    base = a[:, None, :] + s[None, :, None] * d[:, None, :] + config.crease_inset_px * inward[:, None, :]
    step = 2.0
    t = np.arange(0.0, config.crease_march_px, step)
    walk = base[:, :, None, :] + t[None, None, :, None] * inward[:, None, None, :]
    on_flap = lookup_nearest(flap, walk, False)
    # The flap touches the edge when it starts within crease_touch_px of it (smoothing rounds its border).
    n_touch = max(int(config.crease_touch_px // step) + 1, 1)
    touching: np.ndarray = np.asarray(on_flap[..., :n_touch].any(axis=2))
    entry = np.argmax(on_flap[..., :n_touch], axis=2)
    left_flap = ~on_flap & (np.arange(len(t))[None, None, :] > entry[..., None])
    left_flap[..., -1] = True
    exit_idx = np.argmax(left_flap, axis=2)
    exit_t = t[exit_idx]
    beyond = base + (exit_t[..., None] + 2.0 * step) * inward[:, None, :]
    on_garment = lookup_nearest(garment, beyond, False) & (exit_idx < len(t) - 1)
    exit_dist = np.where(touching, exit_t, np.nan)
    exits_on_garment = touching & on_garment
    touch_frac = touching.mean(axis=1)
    good_frac = exits_on_garment.sum(axis=1) / np.maximum(touching.sum(axis=1), 1)
    scores = touch_frac * length * good_frac
    paths = []
    for i in range(len(a)):
        mid = (0.5 * (a[i] + b[i])).astype(np.float32)
        reach = float(np.nanmedian(exit_dist[i])) if touching[i].any() else 0.0
        start = (mid + inward[i] * max(reach, 10.0)).astype(np.float32)
        paths.append(CandidatePath(start, mid, i, float(scores[i])))
    return paths, inward.astype(np.float32), exit_dist, exits_on_garment


def refit_crease(
    edge_a: np.ndarray, edge_b: np.ndarray, inward: np.ndarray, garment: np.ndarray, config: FoldConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Fold line refitted to the garment contour points along one polygon edge.

    Returns:
        ``(point (2,), normal (2,))``: a point on the line and its unit normal pointing into the garment.
    """
    contours, _ = cv2.findContours(garment.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float32)
    d = edge_b - edge_a
    length = max(float(np.linalg.norm(d)), 1e-6)
    tang = d / length
    rel = pts - edge_a
    along = rel @ tang
    across = rel @ inward
    near = (np.abs(across) <= config.crease_fit_band_px) & (along >= 0.1 * length) & (along <= 0.9 * length)
    if near.sum() < 8:
        return (0.5 * (edge_a + edge_b)).astype(np.float32), inward.astype(np.float32)
    vx, vy, x0, y0 = cv2.fitLine(pts[near], cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
    normal = np.array([-vy, vx], np.float32)
    if float(normal @ inward) < 0:
        normal = -normal
    return np.array([x0, y0], np.float32), normal / max(float(np.linalg.norm(normal)), 1e-6)


def detect_folds_improved(
    depth: np.ndarray,
    rgb: np.ndarray | None = None,
    config: FoldConfig | None = None,
    *,
    oracle_garment: np.ndarray | None = None,
    oracle_flap: np.ndarray | None = None,
) -> FoldDetection:
    """The improved detector on one frame (arguments as :func:`~cml.classic.folds.paper.detect_folds_paper`).

    Returns:
        A :class:`~cml.classic.folds.result.FoldDetection`; ``paths[i].score`` is the crease score of polygon
        edge ``i`` (higher is better) and ``fold_line`` the refitted crease.
    """
    config = config or improved_config()
    timer = StageTimer()
    frame = front_end(depth, rgb, config, timer, oracle_garment)
    support = frame.garment & frame.valid
    height_smooth = masked_box_mean(frame.height_m, support if support.any() else frame.garment, config.smooth_px)
    timer.lap("heightmap")
    if oracle_flap is not None:
        flap = oracle_flap.astype(bool) & frame.garment
        regions = np.where(frame.garment, np.where(flap, 2, 1), 0).astype(np.int32)
        heights = np.array([height_smooth[frame.garment & ~flap].mean(), height_smooth[flap].mean()], np.float32)
    else:
        regions, heights, flap = two_layer_flap(height_smooth, frame.garment, config)
    timer.lap("layers")
    paths, inward, exit_dist, good = crease_scores(frame.polygon, flap, frame.garment, config)
    scores = np.array([p.score for p in paths])
    a, b = polygon_edges(frame.polygon)
    if scores.max() > 0:
        chosen = int(np.argmax(scores))
    else:
        # No edge passes the crease test: the edge nearest the flap centroid (flap spans the garment, or no flap).
        ys, xs = np.nonzero(flap)
        c = np.array([xs.mean(), ys.mean()])
        chosen = int(np.argmin(np.linalg.norm(0.5 * (a + b) - c, axis=1)))
    point, normal = refit_crease(a[chosen], b[chosen], inward[chosen], frame.garment, config)
    timer.lap("crease")
    # Pick: on the walk of median length across the flap, pick_depth_frac of the way to its free edge.
    rays = np.where(good[chosen], exit_dist[chosen], np.nan)
    if np.all(np.isnan(rays)):
        rays = exit_dist[chosen]
    s = np.linspace(0.08, 0.92, len(rays))
    if np.all(np.isnan(rays)):
        k, reach = len(rays) // 2, 20.0
    else:
        finite = np.flatnonzero(np.isfinite(rays))
        k = int(finite[np.argsort(rays[finite])[len(finite) // 2]])
        reach = float(rays[k]) + config.crease_inset_px
    on_edge = a[chosen] + s[k] * (b[chosen] - a[chosen])
    foot = on_edge - float((on_edge - point) @ normal) * normal
    pick = foot + normal * max(min(reach - config.pick_margin_px, config.pick_depth_frac * reach), 1.0)
    tangent = np.array([-normal[1], normal[0]], np.float32)
    if config.focal_px is not None:
        place = reflect_across_line_on_plane(
            pick, point - 50.0 * tangent, point + 50.0 * tangent, frame.plane, config.focal_px, frame.garment.shape
        )
    else:
        place = pick - 2.0 * float((pick - point) @ normal) * normal
    fold_line = np.stack([point, point + tangent])
    method = "improved+oracle" if oracle_flap is not None else "improved"
    return finish(method, frame, regions, heights, flap, paths, chosen, pick, place, fold_line, timer)
