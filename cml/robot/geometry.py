"""Camera geometry for the robot side, plain numpy: intrinsics, projection, back-projection onto the table plane,
homographies between a camera and a virtual top-down camera over the table.

Frames (the same as :mod:`cml.robot.interface`): world coordinates in metres, ``z`` up, the table top at ``z = 0``;
extrinsics map world to the OpenCV camera frame (``x`` right, ``y`` down, ``z`` forward); pixel coordinates have
integer values at pixel centres (the convention of ``cv2.warpPerspective`` and ``cv2.remap``), so the image spans
``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.

A homography ``H`` (3, 3) maps ``(x, y)`` to ``(x', y')`` with ``(x' w, y' w, w) = H (x, y, 1)``. Table-plane
homographies act on table coordinates ``(x, y)`` in metres of the plane ``z = plane_z_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


# ------------------------------------------------------------------------------------------------- intrinsics
def intrinsics_from_fovy(fovy_rad: float, width_px: int, height_px: int) -> np.ndarray:
    """(3, 3) float64 ``K`` of a pinhole camera with vertical field of view ``fovy_rad`` rendering
    ``width_px x height_px``: ``fx = fy``, principal point at the image centre (integer coordinates at pixel centres).

    Raises:
        ValueError: for a field of view outside (0, pi) or a non-positive size.
    """
    if not 0 < fovy_rad < np.pi:
        raise ValueError(f"fovy_rad must be in (0, pi), got {fovy_rad}")
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"image size must be positive, got {width_px}x{height_px}")
    f = 0.5 * height_px / np.tan(fovy_rad / 2)
    return np.array([[f, 0, (width_px - 1) / 2], [0, f, (height_px - 1) / 2], [0, 0, 1]], np.float64)


def fovy_from_focal(focal_px: float, height_px: int) -> float:
    """The vertical field of view in radians of a camera with focal length ``focal_px`` and ``height_px`` rows.

    Raises:
        ValueError: for a non-positive focal length.
    """
    if not focal_px > 0:
        raise ValueError(f"focal_px must be > 0, got {focal_px}")
    return float(2 * np.arctan(0.5 * height_px / focal_px))


# ------------------------------------------------------------------------------------------------- projection
def project_points(
    points_xyz_m: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection.

    Args:
        points_xyz_m: (N, 3) world metres.
        intrinsics: (3, 3) ``K``.
        extrinsics: (4, 4) world-to-camera (OpenCV frame).

    Returns:
        ``(pixels_px (N, 2) float64, depth_m (N,) float64)``; depth is along the optical axis; pixels of points at
        or behind the camera are NaN.
    """
    pts = np.asarray(points_xyz_m, np.float64).reshape(-1, 3)
    cam = pts @ extrinsics[:3, :3].T + extrinsics[:3, 3]
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (cam @ intrinsics.T)[:, :2] / z[:, None]
    uv[z <= 0] = np.nan
    return uv, z


def in_image(pixels_px: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
    """(N,) bool: the pixel lies inside the ``width_px x height_px`` picture (edges at -0.5 and W - 0.5 included;
    NaN is outside)."""
    uv = np.asarray(pixels_px, np.float64).reshape(-1, 2)
    u, v = uv[:, 0], uv[:, 1]
    return (u >= -0.5) & (u <= width_px - 0.5) & (v >= -0.5) & (v <= height_px - 0.5)


def camera_centre_m(extrinsics: np.ndarray) -> np.ndarray:
    """(3,) the camera's optical centre in world metres."""
    r, t = extrinsics[:3, :3], extrinsics[:3, 3]
    return -r.T @ t


def pixel_rays(pixels_px: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Viewing rays through pixels.

    Args:
        pixels_px: (N, 2) pixel coordinates.
        intrinsics: (3, 3) ``K``.
        extrinsics: (4, 4) world-to-camera (OpenCV frame).

    Returns:
        ``(origin_m (3,), directions (N, 3))``: the camera centre and unit world directions (forward, through
        each pixel).
    """
    uv = np.asarray(pixels_px, np.float64).reshape(-1, 2)
    homog = np.concatenate([uv, np.ones((len(uv), 1))], axis=1)
    cam_dirs = np.linalg.solve(np.asarray(intrinsics, np.float64), homog.T).T  # z = 1 in the camera frame
    world_dirs = cam_dirs @ extrinsics[:3, :3]  # R^T applied to each row
    world_dirs /= np.linalg.norm(world_dirs, axis=1, keepdims=True)
    return camera_centre_m(extrinsics), world_dirs


def intersect_table(origin_m: np.ndarray, directions: np.ndarray, plane_z_m: float = 0.0) -> np.ndarray:
    """(N, 3) where rays from ``origin_m`` (3,) along ``directions`` (N, 3) meet the horizontal plane
    ``z = plane_z_m``; NaN rows for rays parallel to it or meeting it behind the origin."""
    o = np.asarray(origin_m, np.float64).reshape(3)
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (plane_z_m - o[2]) / d[:, 2]
    out = o + t[:, None] * d
    out[~(np.isfinite(t) & (t > 0))] = np.nan
    out[:, 2] = np.where(np.isnan(out[:, 0]), np.nan, plane_z_m)  # exactly on the plane
    return out


def pixels_to_table(
    pixels_px: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray, plane_z_m: float = 0.0
) -> np.ndarray:
    """Back-project pixels onto the table plane: pixel -> viewing ray -> intersection with ``z = plane_z_m``.

    Args:
        pixels_px: (N, 2) pixel coordinates.
        intrinsics: (3, 3) ``K``.
        extrinsics: (4, 4) world-to-camera (OpenCV frame).
        plane_z_m: height of the plane (a garment lying on the table: the table height plus half its thickness).

    Returns:
        (N, 3) world metres; NaN rows for pixels whose ray misses the plane (at or above the horizon).
    """
    origin, dirs = pixel_rays(pixels_px, intrinsics, extrinsics)
    return intersect_table(origin, dirs, plane_z_m)


# ------------------------------------------------------------------------------------------------ homographies
def apply_homography(homography: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 2) float64 images of ``points`` (N, 2) under ``homography`` (3, 3); NaN rows for points sent to infinity."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    h = np.asarray(homography, np.float64)
    q = p @ h[:, :2].T + h[:, 2]
    w = q[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = q[:, :2] / w
    out[~np.all(np.isfinite(out), axis=1)] = np.nan
    return out


def invert_homography(homography: np.ndarray) -> np.ndarray:
    """(3, 3) the inverse homography, scaled so that its ``[2, 2]`` entry is 1 where it is not 0.

    Raises:
        ValueError: for a singular (or not (3, 3) finite) matrix.
    """
    h = np.asarray(homography, np.float64)
    if h.shape != (3, 3) or not np.all(np.isfinite(h)):
        raise ValueError(f"homography must be a finite (3, 3) matrix, got shape {h.shape}")
    if np.linalg.cond(h) > 1e12:
        raise ValueError("homography is singular (condition number > 1e12), it has no inverse")
    return normalize_homography(np.linalg.inv(h))


def normalize_homography(homography: np.ndarray) -> np.ndarray:
    """The same projective map scaled so that ``[2, 2]`` is 1 (left as is when that entry is 0)."""
    h = np.asarray(homography, np.float64)
    return h / h[2, 2] if abs(h[2, 2]) > 1e-12 * np.abs(h).max() else h.copy()


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The homography that maps ``src`` (N, 2) onto ``dst`` (N, 2), N >= 4 (least squares for N > 4): the
    normalised direct linear transform (both point sets centred and scaled to mean distance sqrt(2)).

    Raises:
        ValueError: for fewer than 4 pairs, shapes that differ, non-finite points or a degenerate configuration
            (3 of the 4 points on a line).
    """
    a, b = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape != b.shape or len(a) < 4:
        raise ValueError(f"fit_homography needs two (N, 2) point sets with N >= 4, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("fit_homography: points must be finite")
    ta, tb = _normalizing_transform(a), _normalizing_transform(b)
    pa, pb = apply_homography(ta, a), apply_homography(tb, b)
    rows = []
    for (x, y), (u, v) in zip(pa, pb, strict=True):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, s, vt = np.linalg.svd(np.asarray(rows))
    if s[7] < 1e-9 * s[0]:
        raise ValueError("fit_homography: the points are degenerate (three or more on a line)")
    h = vt[-1].reshape(3, 3)
    return normalize_homography(np.linalg.inv(tb) @ h @ ta)


def _normalizing_transform(points: np.ndarray) -> np.ndarray:
    centre = points.mean(axis=0)
    spread = float(np.mean(np.linalg.norm(points - centre, axis=1)))
    if spread <= 0:
        raise ValueError("fit_homography: the points are degenerate (all the same)")
    s = np.sqrt(2.0) / spread
    return np.array([[s, 0, -s * centre[0]], [0, s, -s * centre[1]], [0, 0, 1]])


def table_to_image_homography(intrinsics: np.ndarray, extrinsics: np.ndarray, plane_z_m: float = 0.0) -> np.ndarray:
    """(3, 3) the homography from table coordinates ``(x, y)`` metres on the plane ``z = plane_z_m`` to this
    camera's pixels: ``K [r1 r2 (z r3 + t)]``."""
    r, t = extrinsics[:3, :3], extrinsics[:3, 3]
    m = np.stack([r[:, 0], r[:, 1], plane_z_m * r[:, 2] + t], axis=1)
    return normalize_homography(np.asarray(intrinsics, np.float64) @ m)


@dataclass(frozen=True)
class TopDownView:
    """A virtual camera straight above the table: an image in which the table plane appears at a fixed scale,
    with its bottom edge parallel to a chosen table axis.

    Looking straight down, a pinhole camera maps the horizontal plane by a similarity, so the view is defined by
    where it looks, its scale and its turn. Table direction ``(cos a, sin a)`` with ``a = bottom_axis_rad`` runs
    along the image rows to the right (parallel to the bottom edge), the direction 90 degrees counter-clockwise from
    it runs up the image (a proper rotation, no mirror). ``bottom_axis_rad = 0`` shows the table as the simulator's
    ``top`` camera does: ``+x`` to the right, ``+y`` up.

    Attributes:
        centre_xy_m: the table point at the image centre.
        width_px: image width.
        height_px: image height.
        px_per_m: scale on the plane.
        bottom_axis_rad: angle from the table's ``+x`` axis of the direction the image's bottom edge follows.
        plane_z_m: height of the plane the view shows.
    """

    centre_xy_m: tuple[float, float] = (0.0, 0.0)
    width_px: int = 640
    height_px: int = 480
    px_per_m: float = 500.0
    bottom_axis_rad: float = 0.0
    plane_z_m: float = 0.0

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"TopDownView size must be positive, got {self.width_px}x{self.height_px}")
        if not (np.isfinite(self.px_per_m) and self.px_per_m > 0):
            raise ValueError(f"TopDownView px_per_m must be > 0, got {self.px_per_m}")

    @property
    def size_px(self) -> tuple[int, int]:
        """``(w, h)``, as ``cv2.warpPerspective`` takes it."""
        return self.width_px, self.height_px

    def table_to_view(self) -> np.ndarray:
        """(3, 3) the homography from table ``(x, y)`` metres to view pixels."""
        c, s = np.cos(self.bottom_axis_rad), np.sin(self.bottom_axis_rad)
        k = self.px_per_m
        cx, cy = (self.width_px - 1) / 2, (self.height_px - 1) / 2
        x0, y0 = self.centre_xy_m
        # u = cx + k e.(p - p0), v = cy - k n.(p - p0) with e = (c, s), n = (-s, c)
        rot = np.array([[k * c, k * s], [k * s, -k * c]])
        shift = np.array([cx, cy]) - rot @ np.array([x0, y0])
        return np.array([[rot[0, 0], rot[0, 1], shift[0]], [rot[1, 0], rot[1, 1], shift[1]], [0.0, 0.0, 1.0]])

    def view_to_table(self) -> np.ndarray:
        """(3, 3) the homography from view pixels to table ``(x, y)`` metres."""
        return invert_homography(self.table_to_view())

    def from_camera(self, intrinsics: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
        """(3, 3) the homography from a real camera's pixels to this view's pixels (warp the camera image with
        ``cv2.warpPerspective(image, H, view.size_px)``); map view pixels back with :func:`invert_homography`."""
        to_image = table_to_image_homography(intrinsics, extrinsics, self.plane_z_m)
        return normalize_homography(self.table_to_view() @ invert_homography(to_image))

    def to_view_px(self, points_xy_m: np.ndarray) -> np.ndarray:
        """(N, 2) view pixels of table points ``points_xy_m`` (N, 2) (or (N, 3); ``z`` is ignored)."""
        p = np.asarray(points_xy_m, np.float64)
        return apply_homography(self.table_to_view(), p.reshape(-1, p.shape[-1])[:, :2])

    def to_table_m(self, pixels_px: np.ndarray) -> np.ndarray:
        """(N, 3) world metres on the plane of view pixels ``pixels_px`` (N, 2)."""
        xy = apply_homography(self.view_to_table(), pixels_px)
        return np.concatenate([xy, np.full((len(xy), 1), self.plane_z_m)], axis=1)
