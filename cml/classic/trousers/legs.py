"""The legs from one depth image: normals, two region growings, and a three-parameter leg model per leg.

1. Back-project the depth image to world points (the camera's intrinsics and extrinsics are known).
2. A normal per pixel from the PCA of its ``normal_window_px`` neighbourhood (box-filtered moments).
3. Region growing: neighbouring pixels join when their depths and normals agree; of the long, steep regions (the
   principal axis closer to vertical than 70 degrees: the shins of a seated person) the two reaching lowest are
   the legs (left = ``+x``); a small region touching a leg's lower end (the foot, cut off by the crease
   at the ankle) joins it.
4. A second region growing inside each leg with a tighter normal threshold splits it at the kneecap: the longest
   upright sub-region is the front of the shin. Its principal axis is the shin's direction, its upper end the kneecap
   (the knee joint lies one leg radius behind it and :data:`KNEE_ABOVE_SHIN_FRONT` radii above it); the radius is
   half the leg's visible width. The toe is the leg's lowest point along the shin; the ankle
   (:data:`ANKLE_PER_KNEE_TO_TOE` of the way from the knee to the toe) and the heel follow from fixed proportions
   (the heel lies
   :data:`~cml.robot.sim.mannequin.HEEL_BACK_PER_FOOT` of the foot behind and
   :data:`~cml.robot.sim.mannequin.ANKLE_HEIGHT_PER_FOOT` below the ankle).

The model's three parameters are the shin length, the leg radius and the foot length; with the knee and the two
directions (shin, thigh) it gives every point the trajectory needs. The thigh points at the camera and is barely
seen, so its direction comes from the leg's pixels above the kneecap (horizontal towards the seat when too few).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from cml.classic.trousers.config import LegConfig
from cml.classic.trousers.flow import UnknownState
from cml.robot.sim.mannequin import ANKLE_HEIGHT_PER_FOOT, HEEL_BACK_PER_FOOT

SIDES = ("left", "right")
#: The knee joint lies this many leg radii above the upper end of the shin's straight front (the kneecap bulges
#: out in front of the shin there).
KNEE_ABOVE_SHIN_FRONT = 0.9
#: The ankle lies this share of the way from the knee to the toe tip, measured along the shin (a seated person's
#: dangling foot: shin length over shin length plus the foot's drop below the ankle).
ANKLE_PER_KNEE_TO_TOE = 0.69


@dataclass
class LegModel:
    """One fitted leg, world metres.

    Attributes:
        side: ``left`` or ``right``.
        knee: (3,) knee joint centre.
        ankle: (3,) ankle joint centre.
        heel: (3,) heel.
        toe: (3,) toe tip.
        kneecap: (3,) front of the knee.
        shin_dir: (3,) unit vector knee -> ankle.
        thigh_dir: (3,) unit vector knee -> hip.
        radius_m: leg (shin) radius.
        shin_length_m: knee to ankle.
        foot_length_m: heel to toe.
        points: (N, 3) the leg's visible points between the kneecap and the toe.
    """

    side: str
    knee: np.ndarray
    ankle: np.ndarray
    heel: np.ndarray
    toe: np.ndarray
    kneecap: np.ndarray
    shin_dir: np.ndarray
    thigh_dir: np.ndarray
    radius_m: float
    shin_length_m: float
    foot_length_m: float
    points: np.ndarray

    @property
    def params(self) -> tuple[float, float, float]:
        """The three model parameters: ``(shin_length_m, radius_m, foot_length_m)``."""
        return self.shin_length_m, self.radius_m, self.foot_length_m


def depth_to_world(depth_m: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """``depth (H, W)`` metres along the optical axis (0 = invalid) -> ``(H, W, 3)`` world points (NaN where
    invalid); ``extrinsics`` maps world to the OpenCV camera frame."""
    h, w = depth_m.shape
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    z = depth_m.astype(np.float64)
    cam = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], -1)
    r, t = extrinsics[:3, :3], extrinsics[:3, 3]
    world = (cam - t) @ r  # r^T (p - t), row vectors
    world[z <= 0] = np.nan
    return world


def pixel_normals(points: np.ndarray, window_px: int, camera_xyz: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` unit normals from the PCA of each ``window_px`` neighbourhood of ``points (H, W, 3)``
    (NaN-free pixels only; NaN elsewhere), turned towards the camera."""
    valid = np.isfinite(points[..., 0])
    p = np.where(valid[..., None], points, 0.0)
    k = (window_px, window_px)
    n = cv2.boxFilter(valid.astype(np.float64), -1, k, normalize=False)
    sums = np.stack([cv2.boxFilter(p[..., i], -1, k, normalize=False) for i in range(3)], -1)
    mean = sums / np.maximum(n, 1)[..., None]
    cov = np.empty(points.shape[:2] + (3, 3))
    for i in range(3):
        for j in range(i, 3):
            m = cv2.boxFilter(p[..., i] * p[..., j], -1, k, normalize=False) / np.maximum(n, 1)
            cov[..., i, j] = cov[..., j, i] = m - mean[..., i] * mean[..., j]
    ok = valid & (n >= max(4, window_px * window_px // 2))
    out = np.full(points.shape, np.nan)
    _, vecs = np.linalg.eigh(cov[ok])
    normals = vecs[:, :, 0]
    to_cam = camera_xyz - points[ok]
    normals[np.sum(normals * to_cam, axis=1) < 0] *= -1
    out[ok] = normals
    return out


def grow_regions(depth_m: np.ndarray, normals: np.ndarray, depth_step_m: float, angle_rad: float,
                 allowed: np.ndarray | None = None) -> np.ndarray:
    """``(H, W) int`` region labels (-1 = none): 4-neighbours join when both have normals, their depths differ less
    than ``depth_step_m`` and their normals less than ``angle_rad`` (inside ``allowed`` when given)."""
    h, w = depth_m.shape
    ok = np.isfinite(normals[..., 0])
    if allowed is not None:
        ok &= allowed
    idx = np.arange(h * w).reshape(h, w)
    cos_min = math.cos(angle_rad)
    rows, cols = [], []
    for dy, dx in ((0, 1), (1, 0)):
        a = (slice(0, h - dy), slice(0, w - dx))
        b = (slice(dy, h), slice(dx, w))
        join = ok[a] & ok[b] & (np.abs(depth_m[a] - depth_m[b]) < depth_step_m) & \
            (np.sum(normals[a] * normals[b], axis=-1) > cos_min)
        rows.append(idx[a][join])
        cols.append(idx[b][join])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = sparse.coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(h * w, h * w))
    _, labels = connected_components(graph, directed=False)
    labels = labels.reshape(h, w)
    labels[~ok] = -1
    return labels


def _principal(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(centroid, unit axes (3, 3) rows by decreasing spread, spreads (3,))``."""
    c = points.mean(0)
    _, s, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt, s / math.sqrt(max(1, len(points)))


def fit_legs(depth_m: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray,
             config: LegConfig | None = None) -> dict[str, LegModel]:
    """Both legs from a depth image of the seated person (see the module docstring).

    Args:
        depth_m: ``(H, W)`` float metres, 0 where nothing was measured.
        intrinsics: ``(3, 3)`` ``K``.
        extrinsics: ``(4, 4)`` world -> OpenCV camera.
        config: thresholds.

    Returns:
        ``{"left": LegModel, "right": LegModel}``.

    Raises:
        UnknownState: when the image holds no valid depth or fewer than two leg-shaped regions.
        ValueError: for a depth image that is not 2-D or intrinsics/extrinsics of the wrong shape.
    """
    cfg = config or LegConfig()
    d = np.asarray(depth_m, np.float64)
    if d.ndim != 2 or intrinsics.shape != (3, 3) or extrinsics.shape != (4, 4):
        raise ValueError(f"fit_legs needs depth (H, W), K (3, 3), extrinsics (4, 4); got {d.shape}, "
                         f"{intrinsics.shape}, {extrinsics.shape}")
    d = np.where(np.isfinite(d), d, 0.0)
    if not np.any(d > 0):
        raise UnknownState("no legs in view: the depth image holds no valid depth")
    cam = -extrinsics[:3, :3].T @ extrinsics[:3, 3]
    pts = depth_to_world(d, intrinsics, extrinsics)
    normals = pixel_normals(pts, cfg.normal_window_px, cam)
    labels = grow_regions(d, normals, cfg.depth_step_m, cfg.normal_angle_rad)
    ids, counts = np.unique(labels[labels >= 0], return_counts=True)
    candidates = []
    for rid, cnt in zip(ids, counts, strict=True):
        if cnt < cfg.min_region_px:
            continue
        p = pts[labels == rid]
        nz = float(np.nanmean(normals[labels == rid][:, 2]))
        _, axes, spread = _principal(p)
        length = float(np.ptp(p @ axes[0]))
        if nz > 0.85 or abs(axes[0][2]) < 0.35 or length < cfg.min_leg_length_m or spread[0] < 1.3 * spread[1]:
            continue  # a horizontal surface or strip (floor, seat), a compact blob (torso, head)
        candidates.append((float(p[:, 2].min()), int(rid), length))
    if len(candidates) < 2:
        raise UnknownState(f"no legs in view: {len(candidates)} leg-shaped regions in the depth image")
    candidates.sort()
    legs = [c[1] for c in candidates[:2]]
    centres = {rid: float(np.nanmean(pts[labels == rid][:, 0])) for rid in legs}
    out: dict[str, LegModel] = {}
    for side, rid in zip(SIDES, sorted(legs, key=lambda r: -centres[r]), strict=True):
        out[side] = _fit_one(side, labels == rid, labels, pts, normals, d, cam, cfg)
    return out


def _fit_one(side: str, region: np.ndarray, labels: np.ndarray, pts: np.ndarray, normals: np.ndarray,
             depth: np.ndarray, cam: np.ndarray, cfg: LegConfig) -> LegModel:
    leg = region.copy()
    # The foot: small regions within 3 cm of the leg's lowest points (the ankle crease cuts it off).
    low = pts[leg]
    low = low[low[:, 2] < np.quantile(low[:, 2], 0.1)]
    grown = cv2.dilate(leg.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    for rid in np.unique(labels[grown & ~leg]):
        if rid < 0:
            continue
        other = labels == rid
        if other.sum() > 0.6 * leg.sum():
            continue
        q = pts[other]
        if np.min(np.linalg.norm(q[:, None, :] - low[None, :: max(1, len(low) // 50), :], axis=2)) < 0.03:
            leg |= other
    # Second region growing: the shin's front.
    sub = grow_regions(depth, normals, cfg.depth_step_m, cfg.knee_normal_angle_rad, allowed=leg)
    ids, counts = np.unique(sub[sub >= 0], return_counts=True)
    best_id, best_len = -1, 0.0
    low_z = float(pts[leg][:, 2].min())
    for rid, cnt in zip(ids, counts, strict=True):
        if cnt < 10:
            continue
        q = pts[sub == rid]
        if float(q[:, 2].min()) > low_z + 0.25:
            continue  # the shin reaches down to the foot (a region merged with the body has strips up there too)
        _, ax, _ = _principal(q)
        steep = float(np.ptp(q @ ax[0])) * abs(float(ax[0][2]))  # the longest, most upright smooth strip
        if steep > best_len:
            best_id, best_len = int(rid), steep
    if best_id < 0:
        raise UnknownState(f"no legs in view: the {side} leg region has no smooth part")
    shin_px = sub == best_id
    shin_pts = pts[shin_px]
    c, axes, _ = _principal(shin_pts)
    down = axes[0] if axes[0][2] < 0 else -axes[0]
    t = (shin_pts - c) @ down
    kneecap = c + float(t.min()) * down
    all_pts = pts[leg]
    # Radius: half the visible width across the shin, measured across the axis and the view direction.
    view = c - cam
    view /= np.linalg.norm(view)
    across = np.cross(down, view)
    across /= np.linalg.norm(across)
    ta = (all_pts - c) @ down
    in_shin = (ta > t.min()) & (ta < t.max())
    width = np.ptp((all_pts[in_shin] - c) @ across) if in_shin.sum() > 5 else 0.09
    radius = float(np.clip(0.5 * width, 0.02, 0.1))
    back = view - (view @ down) * down
    back /= np.linalg.norm(back)
    lateral = float(np.median((all_pts[in_shin] - c) @ across)) if in_shin.sum() > 5 else 0.0
    axis_offset = lateral * across + radius * back
    knee = kneecap + axis_offset - KNEE_ABOVE_SHIN_FRONT * radius * down
    toe = all_pts[np.argmax(ta)]
    # The foot often continues the shin's front (toes pointing down), so the smooth strip's lower end is no ankle:
    # the ankle sits a fixed share of the way from the knee to the toe along the shin.
    shin_len = ANKLE_PER_KNEE_TO_TOE * float((toe - knee) @ down)
    ankle = knee + shin_len * down
    # Foot from proportions: toe - ankle = L (ANKLE_HEIGHT * down + (1 - HEEL_BACK) * foot_dir).
    rel = toe - ankle - 0.0 * down
    along = float(rel @ down)
    fwd = rel - along * down
    foot_len = float(np.clip(np.hypot(along, np.linalg.norm(fwd)) / math.hypot(ANKLE_HEIGHT_PER_FOOT,
                                                                             1 - HEEL_BACK_PER_FOOT), 0.08, 0.4))
    foot_dir = (rel - ANKLE_HEIGHT_PER_FOOT * foot_len * down) / max(1e-9, foot_len * (1 - HEEL_BACK_PER_FOOT))
    foot_dir /= max(1e-9, np.linalg.norm(foot_dir))
    heel = ankle + foot_len * (ANKLE_HEIGHT_PER_FOOT * down - HEEL_BACK_PER_FOOT * foot_dir)
    above = all_pts[ta < t.min() - 0.02]
    thigh = np.array([0.0, 1.0, 0.0])
    if len(above) > 20:
        v = above.mean(0) - knee
        v[2] = 0.0  # seated: the thigh runs horizontally from the knee to the seat
        if np.linalg.norm(v) > 0.02 and v[1] > 0:
            thigh = v / np.linalg.norm(v)
    cloud = all_pts[ta >= t.min()]
    return LegModel(side, knee, ankle, heel, toe, kneecap, down, thigh, radius, shin_len, foot_len, cloud)


def project_legs(legs: dict[str, LegModel], intrinsics: np.ndarray, extrinsics: np.ndarray, width_px: int,
                 height_px: int, thigh_length_m: float | None = None) -> np.ndarray:
    """``(H, W) bool`` the fitted legs drawn into an image (thick segments thigh - knee - ankle - toe)."""
    out = np.zeros((height_px, width_px), np.uint8)
    r, t = extrinsics[:3, :3], extrinsics[:3, 3]
    f = float(intrinsics[0, 0])
    for leg in legs.values():
        thigh = thigh_length_m or 1.05 * leg.shin_length_m
        chain = [leg.knee + thigh * leg.thigh_dir, leg.knee, leg.ankle, leg.toe]
        for a, b in zip(chain[:-1], chain[1:], strict=True):
            for s in np.linspace(0, 1, 12):
                p = a + s * (b - a)
                pc = r @ p + t
                if pc[2] <= 0:
                    continue
                u = intrinsics @ (pc / pc[2])
                rad = max(1, int(round(leg.radius_m * f / pc[2])))
                cv2.circle(out, (int(round(u[0])), int(round(u[1]))), rad, 1, -1)
    return out.astype(bool)
