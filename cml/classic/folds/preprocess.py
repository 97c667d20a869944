"""Stages both fold detectors share: depth units, table plane, garment mask, contour polygon, smoothing.

All functions are pure numpy/OpenCV on one frame; images are ``(H, W)`` and points ``(x, y)`` pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from cml.classic.folds.config import FoldConfig


def depth_to_metres(depth: np.ndarray, name: str = "depth") -> tuple[np.ndarray, np.ndarray]:
    """Depth in metres and its validity mask.

    Args:
        depth: (H, W) ``uint16`` millimetres or floating metres; 0 (or NaN/inf) is invalid.
        name: how errors name the argument (e.g. the file it came from).

    Returns:
        ``(depth_m (H, W) float32 with 0 where invalid, valid (H, W) bool)``.
    """
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise ValueError(f"{name}: depth must be a 2-D (H, W) array, got {getattr(depth, 'shape', type(depth))}")
    if depth.dtype == np.uint16:
        depth_m = depth.astype(np.float32) * np.float32(0.001)
    elif np.issubdtype(depth.dtype, np.floating):
        depth_m = np.nan_to_num(depth.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        if np.nanmax(depth_m, initial=0.0) > 50.0:
            raise ValueError(f"{name}: float depth must be metres, but its maximum is {float(depth_m.max()):.1f}")
    else:
        raise TypeError(f"{name}: depth must be uint16 millimetres or float metres, got dtype {depth.dtype}")
    valid = depth_m > 0
    if valid.sum() < 100:
        raise ValueError(f"{name}: fewer than 100 valid depth pixels ({int(valid.sum())})")
    depth_m[~valid] = 0.0
    return depth_m, valid


def fit_table_plane(depth_m: np.ndarray, valid: np.ndarray, config: FoldConfig) -> np.ndarray:
    """Robust table plane in inverse depth: ``1 / z = a u + b v + c`` (a plane is linear in ``1/z``).

    Each re-fit keeps the points within a band around the current plane that shrinks geometrically from
    ``10 * plane_inlier_m`` to ``plane_inlier_m`` (never below 3 robust sigmas of the kept heights), then one
    final fit; cloth above the band drops out. No camera intrinsics are needed.

    Args:
        depth_m: (H, W) float32 metres, 0 where invalid.
        valid: (H, W) bool.
        config: uses ``plane_subsample_px``, ``plane_iterations``, ``plane_inlier_m``.

    Returns:
        (3,) float64 ``(a, b, c)``.
    """
    s = config.plane_subsample_px
    vs, us = np.mgrid[0 : depth_m.shape[0] : s, 0 : depth_m.shape[1] : s]
    z = depth_m[::s, ::s]
    ok = valid[::s, ::s]
    u, v, z = us[ok].astype(np.float64), vs[ok].astype(np.float64), z[ok].astype(np.float64)
    design = np.stack([u, v, np.ones_like(u)], axis=1)
    target = 1.0 / z
    keep = np.ones(len(z), bool)
    n_iter = max(config.plane_iterations, 1)
    for it in range(n_iter):
        if keep.sum() < 3:
            keep[:] = True
        coef = np.linalg.lstsq(design[keep], target[keep], rcond=None)[0]
        height = 1.0 / np.maximum(design @ coef, 1e-6) - z
        band = config.plane_inlier_m * 10.0 ** (1.0 - it / max(n_iter - 1, 1))
        near = np.abs(height) < band
        if near.sum() > 10:
            mad = 1.4826 * float(np.median(np.abs(height[near] - np.median(height[near]))))
            band = max(band, 3.0 * mad)
        keep = np.abs(height) < band
    if keep.sum() >= 3:
        coef = np.linalg.lstsq(design[keep], target[keep], rcond=None)[0]
    return coef


def height_above_plane(depth_m: np.ndarray, valid: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """(H, W) float32 metres above the table plane along the viewing ray (0 where invalid)."""
    h, w = depth_m.shape
    inv = coef[0] * np.arange(w, dtype=np.float32)[None, :] + coef[1] * np.arange(h, dtype=np.float32)[:, None]
    inv = inv + np.float32(coef[2])
    plane = 1.0 / np.maximum(inv, np.float32(1e-6))
    out = (plane - depth_m).astype(np.float32)
    out[~valid] = 0.0
    return out


def masked_box_mean(values: np.ndarray, mask: np.ndarray, size: int) -> np.ndarray:
    """Mean of ``values`` over the ``mask`` pixels of each ``size`` x ``size`` window (normalised convolution).

    Args:
        values: (H, W) float32.
        mask: (H, W) bool; only these pixels contribute.
        size: odd window side (pixels).

    Returns:
        (H, W) float32; 0 where the window holds no mask pixel.
    """
    m = mask.astype(np.float32)
    num = cv2.boxFilter(values * m, cv2.CV_32F, (size, size), normalize=True, borderType=cv2.BORDER_CONSTANT)
    den = cv2.boxFilter(m, cv2.CV_32F, (size, size), normalize=True, borderType=cv2.BORDER_CONSTANT)
    return np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0).astype(np.float32)


def _kernel(size: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (max(size, 1), max(size, 1)))


def largest_component(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the largest 8-connected component of ``mask`` with its holes filled (empty stays empty)."""
    m8 = mask.astype(np.uint8)
    contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(m8)
    if contours:
        biggest = max(contours, key=cv2.contourArea)
        cv2.drawContours(out, [biggest], -1, 1, thickness=cv2.FILLED)
    return out.astype(bool)


def clean_mask(mask: np.ndarray, config: FoldConfig, weight: np.ndarray | None = None) -> np.ndarray:
    """Opening, closing, then one component with holes filled: (H, W) bool.

    The component kept is the largest, or with ``weight`` (H, W) the one of the largest summed weight (e.g. the
    cloth volume above the table, so a large but barely raised sensor artefact loses to the garment).
    """
    m8: np.ndarray = mask.astype(np.uint8)
    if config.open_px > 1:
        m8 = np.asarray(cv2.morphologyEx(m8, cv2.MORPH_OPEN, _kernel(config.open_px)))
    if config.close_px > 1:
        m8 = np.asarray(cv2.morphologyEx(m8, cv2.MORPH_CLOSE, _kernel(config.close_px)))
    if weight is None:
        return largest_component(m8 > 0)
    n, lab = cv2.connectedComponents(m8, connectivity=8)
    if n <= 1:
        return np.zeros(mask.shape, bool)
    mass = np.bincount(lab.ravel(), weights=np.maximum(weight, 0).ravel().astype(np.float64), minlength=n)
    mass[0] = -1.0
    return largest_component(lab == int(np.argmax(mass)))


def garment_mask_hsv(rgb: np.ndarray, config: FoldConfig, allowed: np.ndarray | None = None) -> np.ndarray:
    """Cloth on a white table from an RGB view: saturated or dark pixels, cleaned. Returns (H, W) bool.

    Args:
        rgb: (H, W, 3) uint8 RGB.
        config: uses ``hsv_min_saturation``, ``hsv_max_value``, ``open_px``, ``close_px``.
        allowed: optional (H, W) bool where cloth may be (e.g. not far off the table plane: a dark floor or
            wall beyond the table edge is not cloth).
    """
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    cloth = (hsv[..., 1] >= config.hsv_min_saturation) | (hsv[..., 2] <= config.hsv_max_value)
    if allowed is not None:
        cloth &= allowed
    return clean_mask(cloth, config)


def garment_mask_depth(height_smooth: np.ndarray, valid: np.ndarray, config: FoldConfig) -> np.ndarray:
    """Cloth from a smoothed height map, by hysteresis: connected pixels at least
    ``depth_hysteresis_frac * depth_min_height_m`` above the table that reach ``depth_min_height_m`` somewhere.
    Returns (H, W) bool.

    When fewer than ``min_garment_frac`` of the pixels qualify (very thin cloth, noisy sensor), the threshold
    halves (down to a quarter), and finally the highest ``layer_fallback_frac`` of the valid pixels is used, so
    the detector always returns a garment.
    """
    need = config.min_garment_frac * valid.size
    thr = config.depth_min_height_m
    for _ in range(3):
        strong = (height_smooth > thr) & valid
        weak = (height_smooth > thr * config.depth_hysteresis_frac) & valid
        n, lab = cv2.connectedComponents(weak.astype(np.uint8), connectivity=8)
        seeded = np.zeros(n, bool)
        seeded[np.unique(lab[strong])] = True
        seeded[0] = False
        mask = clean_mask(seeded[lab], config, weight=height_smooth)
        if mask.sum() >= need:
            return mask
        thr *= 0.5
    cut = np.quantile(height_smooth[valid], 1.0 - config.layer_fallback_frac)
    return clean_mask((height_smooth >= cut) & valid, config)


def contour_polygon(mask: np.ndarray, config: FoldConfig) -> np.ndarray:
    """Closed Ramer-Douglas-Peucker polygon of the mask's outer contour.

    Args:
        mask: (H, W) bool, one component.
        config: ``rdp_epsilon_frac`` (tolerance as a fraction of the perimeter).

    Returns:
        (N, 2) float32 vertices ``(x, y)``, N >= 3; edge ``i`` joins vertex ``i`` and ``(i + 1) % N`` (the last
        edge closes the polygon).
    """
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ValueError("contour_polygon: empty garment mask")
    contour = max(contours, key=cv2.contourArea)
    eps = config.rdp_epsilon_frac * cv2.arcLength(contour, closed=True)
    poly = cv2.approxPolyDP(contour, eps, closed=True).reshape(-1, 2).astype(np.float32)
    if len(poly) < 3:
        x, y, w, h = cv2.boundingRect(contour)
        poly = np.array([[x, y], [x + w - 1, y], [x + w - 1, y + h - 1], [x, y + h - 1]], np.float32)
    return poly


def polygon_edges(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge end points of a closed polygon: ``(starts (N, 2), ends (N, 2))``, the last edge wrapping around."""
    return poly, np.roll(poly, -1, axis=0)


def table_mask(height_m: np.ndarray, valid: np.ndarray, garment: np.ndarray, config: FoldConfig) -> np.ndarray:
    """(H, W) bool: the table surface (valid pixels within ``table_band_m`` of the plane) plus the garment."""
    table = (valid & (np.abs(height_m) < config.table_band_m)) | garment
    table = cv2.morphologyEx(table.astype(np.uint8), cv2.MORPH_CLOSE, _kernel(9))
    return largest_component(table > 0) | garment


def clip_to_mask(start: np.ndarray, end: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, bool]:
    """Last point of the segment ``start -> end`` that stays inside ``mask`` (and the image).

    Args:
        start: (2,) ``(x, y)``, assumed inside.
        end: (2,) ``(x, y)``.
        mask: (H, W) bool.

    Returns:
        ``(point (2,) float32, clipped)``; ``clipped`` is True when ``end`` itself was outside.
    """
    h, w = mask.shape
    n = int(np.ceil(np.linalg.norm(end - start))) + 2
    t = np.linspace(0.0, 1.0, n)
    pts = start[None, :] + t[:, None] * (end - start)[None, :]
    xi, yi = np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    inside[inside] = mask[yi[inside], xi[inside]]
    if inside.all():
        return end.astype(np.float32), False
    bad = int(np.argmin(inside))
    return pts[max(bad - 1, 0)].astype(np.float32), True


def lookup_nearest(image: np.ndarray, pts: np.ndarray, fill: float | bool) -> np.ndarray:
    """``image`` (H, W) at the nearest pixel of every point ``pts (..., 2)`` ``(x, y)``; ``fill`` outside the image.

    Returns:
        ``pts.shape[:-1]`` array of ``image``'s dtype.
    """
    h, w = image.shape
    xi, yi = np.round(pts[..., 0]).astype(int), np.round(pts[..., 1]).astype(int)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.full(pts.shape[:-1], fill, dtype=image.dtype)
    out[inside] = image[yi[inside], xi[inside]]
    return out


def sample_line(image: np.ndarray, start: np.ndarray, end: np.ndarray, step_px: float) -> np.ndarray:
    """Bilinear samples of ``image`` every ``step_px`` from ``start`` to ``end`` (both included): (M,) float32.

    Works for any direction (vertical paths included: the path is parametric, never a slope).
    """
    length = float(np.linalg.norm(end - start))
    n = max(int(np.ceil(length / step_px)) + 1, 2)
    t = np.linspace(0.0, 1.0, n, dtype=np.float32)
    xs = (start[0] + t * (end[0] - start[0])).astype(np.float32).reshape(1, -1)
    ys = (start[1] + t * (end[1] - start[1])).astype(np.float32).reshape(1, -1)
    return cv2.remap(image.astype(np.float32), xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]


def plane_points(uv: np.ndarray, coef: np.ndarray, focal_px: float, shape: tuple[int, int]) -> np.ndarray:
    """Back-project pixels onto the fitted table plane.

    Args:
        uv: (N, 2) pixels ``(x, y)``.
        coef: (3,) inverse-depth plane of :func:`fit_table_plane`.
        focal_px: focal length (pixels); the principal point is the image centre.
        shape: image ``(H, W)``.

    Returns:
        (N, 3) camera-frame points (metres).
    """
    uv = np.atleast_2d(np.asarray(uv, np.float64))
    z = 1.0 / np.maximum(coef[0] * uv[:, 0] + coef[1] * uv[:, 1] + coef[2], 1e-6)
    cx, cy = (shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0
    return np.stack([(uv[:, 0] - cx) / focal_px * z, (uv[:, 1] - cy) / focal_px * z, z], axis=1)


def project(points: np.ndarray, focal_px: float, shape: tuple[int, int]) -> np.ndarray:
    """(N, 3) camera-frame points to (N, 2) pixels (principal point at the image centre)."""
    cx, cy = (shape[1] - 1) / 2.0, (shape[0] - 1) / 2.0
    z = np.maximum(points[:, 2], 1e-6)
    return np.stack([points[:, 0] / z * focal_px + cx, points[:, 1] / z * focal_px + cy], axis=1)


def reflect_across_line_on_plane(
    point_px: np.ndarray,
    line_a_px: np.ndarray,
    line_b_px: np.ndarray,
    coef: np.ndarray,
    focal_px: float,
    shape: tuple[int, int],
) -> np.ndarray:
    """Mirror a pixel across an image line, the mirror taken on the table plane (exact under perspective).

    Returns:
        (2,) float32 pixel of the mirrored point.
    """
    p, a, b = plane_points(np.stack([point_px, line_a_px, line_b_px]), coef, focal_px, shape)
    u = (b - a) / max(float(np.linalg.norm(b - a)), 1e-12)
    foot = a + float((p - a) @ u) * u
    return project((2.0 * foot - p)[None, :], focal_px, shape)[0].astype(np.float32)
