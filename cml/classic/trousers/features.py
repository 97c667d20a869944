"""The paper's three clothing-state features from the flow inside the clothing region.

Flow vectors are sampled on a grid inside the clothing mask; too-short flows (no motion) and the largest ones
(outliers, above a quantile) are dropped. Then

- **Fm** (:func:`feature_fm`): the density histogram of the flow magnitudes divided by their mean, so the same
  motion at another speed gives the same histogram;
- **Fr** (:func:`feature_fr`): for random pairs of flows, (1) their distance (over the square root of the clothing
  area), (2) the angle between the first flow and the vector joining the pair, (3) the angle between the two flows,
  voted into a 3-D voxel histogram;
- **Fl** (:func:`feature_fl`): dense local flow regions found by RANSAC (a hypothesis = one sampled flow; inliers =
  flows within an angle and a relative magnitude of it; the region = the largest connected patch of inliers), each
  described by the direction from the region to the clothing centre and its area over the clothing area, voted into
  a direction histogram weighted by that area ratio.

:func:`extract_features` returns all three, or raises :class:`~cml.classic.trousers.flow.UnknownState` for an
empty mask or a region without motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from cml.classic.trousers.config import FeatureConfig, FlowConfig
from cml.classic.trousers.flow import UnknownState


@dataclass(frozen=True)
class FlowFeatures:
    """The three features of one frame pair.

    Attributes:
        fm: ``(fm_bins,)`` float64, sums to 1.
        fr: ``(prod(fr_bins),)`` float64, sums to 1.
        fl: ``(fl_direction_bins,)`` float64, area ratios (sum <= 1).
        n_vectors: valid flow vectors used.
    """

    fm: np.ndarray
    fr: np.ndarray
    fl: np.ndarray
    n_vectors: int


@dataclass(frozen=True)
class FlowSamples:
    """Valid flow vectors inside the clothing region, on the sampling grid.

    Attributes:
        points: ``(N, 2)`` pixel positions ``(x, y)``.
        flows: ``(N, 2)`` flow vectors, pixels.
        grid_index: ``(N, 2)`` their ``(row, col)`` on the grid.
        grid_shape: ``(rows, cols)`` of the grid.
        area_px: the clothing region's area.
        centre: ``(2,)`` the clothing region's centroid ``(x, y)``.
        step_px: the grid step.
    """

    points: np.ndarray
    flows: np.ndarray
    grid_index: np.ndarray
    grid_shape: tuple[int, int]
    area_px: float
    centre: np.ndarray
    step_px: int


def sample_flow(flow: np.ndarray, mask: np.ndarray, flow_config: FlowConfig | None = None,
                min_vectors: int = 12) -> FlowSamples:
    """Grid samples of ``flow (H, W, 2)`` inside ``mask (H, W) bool`` without the too-small and too-large flows.

    Raises:
        UnknownState: for an empty mask or fewer than ``min_vectors`` moving vectors.
    """
    cfg = flow_config or FlowConfig()
    h, w = mask.shape
    if flow.shape != (h, w, 2):
        raise ValueError(f"flow must be (H, W, 2) matching the mask {mask.shape}, got {flow.shape}")
    area = float(mask.sum())
    if area == 0:
        raise UnknownState("empty clothing mask")
    step = max(1, int(round(cfg.grid_px * w / 640)))
    ys, xs = np.mgrid[step // 2: h: step, step // 2: w: step]
    inside = mask[ys, xs]
    f = flow[ys, xs]
    mag = np.linalg.norm(f, axis=-1)
    moving = inside & np.isfinite(mag) & (mag >= cfg.min_flow_px * w / 640)
    if int(moving.sum()) < min_vectors:
        raise UnknownState(f"no flow in the clothing region ({int(moving.sum())} moving vectors)")
    cap = float(np.quantile(mag[moving], cfg.max_flow_quantile))
    valid = moving & (mag <= cap)
    rows, cols = np.nonzero(valid)
    yy, xx = np.nonzero(mask)
    return FlowSamples(
        points=np.stack([xs[valid], ys[valid]], 1).astype(np.float64),
        flows=f[valid].astype(np.float64),
        grid_index=np.stack([rows, cols], 1),
        grid_shape=(int(ys.shape[0]), int(ys.shape[1])),
        area_px=area,
        centre=np.array([xx.mean(), yy.mean()]),
        step_px=step,
    )


def feature_fm(samples: FlowSamples, config: FeatureConfig | None = None) -> np.ndarray:
    """``(fm_bins,)`` density histogram of the flow magnitudes over their mean (sums to 1)."""
    cfg = config or FeatureConfig()
    mag = np.linalg.norm(samples.flows, axis=1)
    rel = np.clip(mag / max(float(mag.mean()), 1e-9), 0.0, cfg.fm_max - 1e-9)
    hist, _ = np.histogram(rel, bins=cfg.fm_bins, range=(0.0, cfg.fm_max))
    return hist / max(1, hist.sum())


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned angles in ``[0, pi]`` between rows of ``a`` and ``b`` (N, 2)."""
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = np.sum(a * b, axis=1)
    return np.abs(np.arctan2(cross, dot))


def feature_fr(samples: FlowSamples, config: FeatureConfig | None = None) -> np.ndarray:
    """``(prod(fr_bins),)`` 3-D histogram of (pair distance, angle flow-to-joining-vector, angle between the flows)
    over random pairs (sums to 1; bins flattened C-order)."""
    cfg = config or FeatureConfig()
    rng = np.random.default_rng(cfg.seed)
    n = len(samples.points)
    i = rng.integers(n, size=cfg.fr_pairs)
    j = rng.integers(n, size=cfg.fr_pairs)
    keep = i != j
    i, j = i[keep], j[keep]
    join = samples.points[j] - samples.points[i]
    dist = np.linalg.norm(join, axis=1) / math.sqrt(samples.area_px)
    a1 = _angle(samples.flows[i], join)
    a2 = _angle(samples.flows[i], samples.flows[j])
    nb = cfg.fr_bins
    hist, _ = np.histogramdd(
        np.stack([np.clip(dist, 0, cfg.fr_max_distance - 1e-9), np.minimum(a1, math.pi - 1e-9),
                  np.minimum(a2, math.pi - 1e-9)], 1),
        bins=nb, range=((0, cfg.fr_max_distance), (0, math.pi), (0, math.pi)))
    flat = hist.ravel()
    return flat / max(1.0, flat.sum())


def feature_fl(samples: FlowSamples, config: FeatureConfig | None = None) -> tuple[np.ndarray, list[dict[str, float]]]:
    """``((fl_direction_bins,), regions)``: the direction-to-centre histogram of dense local flow regions weighted
    by their area ratio, and the regions (``x, y`` centroid, ``area_ratio``, ``direction_rad``)."""
    cfg = config or FeatureConfig()
    rng = np.random.default_rng(cfg.seed + 1)
    flows, idx = samples.flows, samples.grid_index
    mag = np.linalg.norm(flows, axis=1)
    remaining = np.ones(len(flows), bool)
    cell_area = float(samples.step_px**2)
    out = np.zeros(cfg.fl_direction_bins)
    regions: list[dict[str, float]] = []
    for _ in range(cfg.fl_regions):
        cand = np.flatnonzero(remaining)
        if len(cand) < 3:
            break
        best: np.ndarray | None = None
        for h in rng.choice(cand, size=min(cfg.fl_iterations, len(cand)), replace=False):
            ang = _angle(flows[cand], np.broadcast_to(flows[h], (len(cand), 2)))
            ok = (ang < cfg.fl_inlier_angle_rad) & (np.abs(mag[cand] - mag[h]) < cfg.fl_inlier_ratio * mag[h])
            if best is None or ok.sum() > best.sum():
                best = ok
                best_cand = cand
        assert best is not None
        inl = best_cand[best]
        grid = np.zeros(samples.grid_shape, bool)
        grid[idx[inl, 0], idx[inl, 1]] = True
        labels, count = ndimage.label(grid)
        if count == 0:
            break
        sizes = ndimage.sum(grid, labels, index=np.arange(1, count + 1))
        biggest = int(np.argmax(sizes)) + 1
        member = inl[labels[idx[inl, 0], idx[inl, 1]] == biggest]
        ratio = len(member) * cell_area / samples.area_px
        if ratio < cfg.fl_min_area:
            break
        c = samples.points[member].mean(0)
        to_centre = samples.centre - c
        direction = math.atan2(to_centre[1], to_centre[0]) % (2 * math.pi)
        # Bins centred on the compass directions (bin 0: the centre lies straight to the right).
        out[int(round(direction / (2 * math.pi) * cfg.fl_direction_bins)) % cfg.fl_direction_bins] += ratio
        regions.append({"x": float(c[0]), "y": float(c[1]), "area_ratio": float(ratio),
                        "direction_rad": float(direction)})
        remaining[member] = False
    return np.minimum(out, 1.0), regions


def extract_features(flow: np.ndarray, mask: np.ndarray, flow_config: FlowConfig | None = None,
                     config: FeatureConfig | None = None) -> FlowFeatures:
    """All three features of a frame pair's ``flow (H, W, 2)`` inside the clothing ``mask (H, W) bool``.

    Raises:
        UnknownState: for an empty mask or no flow inside it.
    """
    cfg = config or FeatureConfig()
    samples = sample_flow(flow, mask, flow_config, cfg.min_vectors)
    fl, _ = feature_fl(samples, cfg)
    return FlowFeatures(feature_fm(samples, cfg), feature_fr(samples, cfg), fl, len(samples.points))
