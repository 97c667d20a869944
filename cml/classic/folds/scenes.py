"""Analytic ground-truth scenes of folded garments, rendered as a noisy depth map and an RGB view.

A garment silhouette (towel rectangle, tee, long-sleeved shirt or trousers polygon, in metres on the table) is
rasterised into a layer-count map on the table plane (``raster_res_m`` per cell). A fold reflects every layer
beyond a straight fold line onto the rest, stacked on top; a double fold folds the folded state again. The fold
line is a random-angle line moving 15-40 % of the silhouette, or, for the ``*_axis`` scene types, one of the
garment's :data:`AXIS_FOLDS` (sleeve, side, hem, cuff and leg folds, as people fold). Heights
are ``thickness * layers`` plus a small cloth undulation. A pinhole camera (``fx = fy = 525`` px, 640x480) at
0.7-1.0 m looks at the table from straight above (tilt <= 3 deg) or obliquely (tilt 15-30 deg, so the table
plane is tilted in the depth map and perspective shears the garment); each ray is intersected with the table
and then with the cloth surface. The depth gets correlated and white noise, structured-light-like quantisation
(``quant_step_m``, default 3 mm), random and blob dropouts (0 = invalid), and is returned as uint16 millimetres.

Ground truth: the flap (material moved by the last fold), the folded and the unfolded (last fold undone)
silhouettes, the fold line, and the unfold direction, in the image and on the table plane (metres), where the
evaluation reflects a flap about any line to simulate an unfold. Every scene is a pure function of
``(scene_type, index, seed)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

#: Unit garment outlines (x, y), scaled by the ``scale`` of :data:`GARMENT_SCALE_M` (metres).
GARMENT_OUTLINES: dict[str, np.ndarray] = {
    "towel": np.array([[-1.0, -0.7], [1.0, -0.7], [1.0, 0.7], [-1.0, 0.7]]),
    "tee": np.array(
        [[-0.5, -1.0], [0.5, -1.0], [0.5, 0.25], [0.85, 0.05], [1.0, 0.35], [0.55, 0.75], [0.2, 0.8], [0.0, 0.7],
         [-0.2, 0.8], [-0.55, 0.75], [-1.0, 0.35], [-0.85, 0.05], [-0.5, 0.25]]
    ),  # fmt: skip
    "shirt": np.array(
        [[-0.5, -1.0], [0.5, -1.0], [0.5, 0.3], [1.3, -0.45], [1.45, -0.3], [0.6, 0.75], [0.2, 0.82], [0.0, 0.72],
         [-0.2, 0.82], [-0.6, 0.75], [-1.45, -0.3], [-1.3, -0.45], [-0.5, 0.3]]
    ),  # fmt: skip
    "trousers": np.array(
        [[-0.5, 1.0], [0.5, 1.0], [0.6, -1.6], [0.12, -1.6], [0.0, -0.15], [-0.12, -1.6], [-0.6, -1.6]]
    ),
}
GARMENT_SCALE_M: dict[str, float] = {"towel": 0.24, "tee": 0.25, "shirt": 0.21, "trousers": 0.2}


@dataclass(frozen=True)
class AxisFold:
    """A fold along a garment axis, as people fold, in the unit outline's frame (before scaling and rotation).

    The fold line is ``{p : p @ normal = offset}`` with ``offset`` drawn uniformly from the range; the part with
    ``p @ normal > offset`` folds over onto the rest. ``normal`` is an axis direction (the outline's x or y).
    """

    name: str
    normal: tuple[float, float]
    offset: tuple[float, float]


#: The axis folds of each garment: towel ends and sides; tee and shirt sides (sleeve and a strip of the body,
#: the first fold of the usual tee fold) and hems; shirt sleeves (along the body side); trouser cuffs, knees (legs
#: folded up) and legs (one leg onto the other along the centre line, which moves half the garment). A tee's short
#: sleeve alone is left out: it moves about 8 % of the area, so doing nothing already scores IoU >= 0.9.
AXIS_FOLDS: dict[str, tuple[AxisFold, ...]] = {
    "towel": (
        AxisFold("end", (1.0, 0.0), (0.25, 0.6)),
        AxisFold("end", (-1.0, 0.0), (0.25, 0.6)),
        AxisFold("side", (0.0, 1.0), (0.1, 0.35)),
        AxisFold("side", (0.0, -1.0), (0.1, 0.35)),
    ),
    "tee": (
        AxisFold("side", (1.0, 0.0), (0.15, 0.3)),
        AxisFold("side", (-1.0, 0.0), (0.15, 0.3)),
        AxisFold("hem", (0.0, -1.0), (0.35, 0.6)),
    ),
    "shirt": (
        AxisFold("sleeve", (1.0, 0.0), (0.45, 0.55)),
        AxisFold("sleeve", (-1.0, 0.0), (0.45, 0.55)),
        AxisFold("side", (1.0, 0.0), (0.15, 0.3)),
        AxisFold("side", (-1.0, 0.0), (0.15, 0.3)),
        AxisFold("hem", (0.0, -1.0), (0.35, 0.6)),
    ),
    "trousers": (
        AxisFold("cuff", (0.0, -1.0), (0.8, 1.1)),
        AxisFold("knee", (0.0, -1.0), (0.2, 0.5)),
        AxisFold("leg", (1.0, 0.0), (-0.02, 0.02)),
        AxisFold("leg", (-1.0, 0.0), (-0.02, 0.02)),
    ),
}


@dataclass(frozen=True)
class SceneType:
    """A family of scenes: which garments, how many folds, which view, which fold geometry.

    Attributes:
        garments: drawn uniformly per scene.
        folds: folds applied one after the other (the last is the one to undo).
        stream: the scene type's random stream id (fixed, so that adding a type never changes another's scenes).
        oblique: tilted camera (``oblique_tilt_deg``) instead of straight down.
        axis: the fold is one of the garment's :data:`AXIS_FOLDS`; otherwise a random-angle line moving
            ``flap_fraction`` of the silhouette.
    """

    garments: tuple[str, ...]
    folds: int
    stream: int
    oblique: bool = False
    axis: bool = False

    @property
    def geometry(self) -> str:
        """``"axis"`` or ``"random"``: how the fold lines are drawn (a row of the evaluation)."""
        return "axis" if self.axis else "random"


SCENE_TYPES: dict[str, SceneType] = {
    "towel_single": SceneType(("towel",), 1, stream=5),
    "towel_double": SceneType(("towel",), 2, stream=4),
    "tee_single": SceneType(("tee",), 1, stream=3),
    "shirt_single": SceneType(("shirt",), 1, stream=2),
    "trousers_single": SceneType(("trousers",), 1, stream=6),
    "garment_double": SceneType(("tee", "shirt", "trousers"), 2, stream=0),
    "oblique_single": SceneType(("towel", "tee", "shirt", "trousers"), 1, stream=1, oblique=True),
    "towel_axis": SceneType(("towel",), 1, stream=7, axis=True),
    "tee_axis": SceneType(("tee",), 1, stream=8, axis=True),
    "shirt_axis": SceneType(("shirt",), 1, stream=9, axis=True),
    "trousers_axis": SceneType(("trousers",), 1, stream=10, axis=True),
}
#: Cloth thickness per layer, cycled by scene index (index % 3).
THICKNESSES_M: tuple[float, ...] = (0.001, 0.002, 0.003)


@dataclass(frozen=True)
class RenderConfig:
    """Camera, table and sensor model.

    Attributes:
        width: image width (pixels).
        height: image height (pixels).
        focal_px: focal length (pixels, both axes; principal point at the image centre).
        camera_height_m: range of the camera height above the table (metres).
        straight_tilt_deg: maximum tilt of a straight-down view (degrees from vertical).
        oblique_tilt_deg: tilt range of an oblique view (degrees from vertical).
        table_size_m: table extent ``(x, y)`` centred on the origin (metres); beyond it is the floor.
        floor_below_m: the floor lies this far below the table top (metres).
        raster_res_m: cell size of the table-plane layer raster (metres).
        flap_fraction: range of the area fraction moved by a fold.
        noise_sigma_m: white depth noise at 1 m (metres; scales with depth squared).
        correlated_sigma_m: low-frequency depth noise (metres).
        undulation_m: amplitude of the cloth surface undulation per layer (metres).
        quant_step_m: depth quantisation step (metres; 0 disables).
        dropout_frac: fraction of pixels made invalid at random.
        dropout_blobs: number of small invalid blobs.
    """

    width: int = 640
    height: int = 480
    focal_px: float = 525.0
    camera_height_m: tuple[float, float] = (0.7, 1.0)
    straight_tilt_deg: float = 3.0
    oblique_tilt_deg: tuple[float, float] = (15.0, 30.0)
    table_size_m: tuple[float, float] = (1.8, 1.3)
    floor_below_m: float = 0.75
    raster_res_m: float = 0.0015
    flap_fraction: tuple[float, float] = (0.15, 0.4)
    noise_sigma_m: float = 0.0012
    correlated_sigma_m: float = 0.0007
    undulation_m: float = 0.0004
    quant_step_m: float = 0.003
    dropout_frac: float = 0.01
    dropout_blobs: int = 6


@dataclass
class FoldScene:
    """One rendered scene with its ground truth.

    Attributes:
        depth_mm: (H, W) uint16 millimetres, 0 invalid.
        rgb: (H, W, 3) uint8 RGB, registered to the depth (white table, coloured cloth).
        garment: (H, W) bool folded silhouette in the image.
        flap: (H, W) bool material moved by the last fold (visible top flap) in the image.
        unfolded: (H, W) bool silhouette with the last fold undone, in the image.
        fold_line_px: (2, 2) float32 two image points of the fold line.
        unfold_dir_px: (2,) float32 unit image direction of the unfold (from the flap across the fold line).
        fold_point_m: (2,) table-plane point of the fold line (metres).
        unfold_dir_m: (2,) unit table-plane normal of the fold line, pointing where the flap goes when unfolded.
        count_folded: (Hr, Wr) int16 layer count on the table raster after the last fold.
        count_flap: (Hr, Wr) int16 layers moved by the last fold (after it).
        count_unfolded: (Hr, Wr) int16 layer count before the last fold.
        camera_k: (3, 3) intrinsics; camera_r: (3, 3) world-to-camera rotation; camera_c: (3,) centre (metres).
        garment_kind: towel / tee / shirt / trousers.
        scene_type: key of :data:`SCENE_TYPES`.
        thickness_m: cloth thickness per layer.
        tilt_deg: camera tilt from vertical.
        raster_origin_m: (2,) table coordinates of raster cell (0, 0); raster_res_m: cell size.
        extras: ``"fold"``, the last fold's :class:`AxisFold` name (``"random"`` for a random-angle fold), and
            ``"garment_angle_rad"``, the rotation of the garment's outline on the table.
    """

    depth_mm: np.ndarray
    rgb: np.ndarray
    garment: np.ndarray
    flap: np.ndarray
    unfolded: np.ndarray
    fold_line_px: np.ndarray
    unfold_dir_px: np.ndarray
    fold_point_m: np.ndarray
    unfold_dir_m: np.ndarray
    count_folded: np.ndarray
    count_flap: np.ndarray
    count_unfolded: np.ndarray
    camera_k: np.ndarray
    camera_r: np.ndarray
    camera_c: np.ndarray
    garment_kind: str
    scene_type: str
    thickness_m: float
    tilt_deg: float
    raster_origin_m: np.ndarray
    raster_res_m: float
    extras: dict[str, object] = field(default_factory=dict)

    def pixel_to_table(self, uv: np.ndarray) -> np.ndarray:
        """Image pixels ``(N, 2)`` ``(x, y)`` to table-plane metres ``(N, 2)`` (ray meets the table top)."""
        uv = np.atleast_2d(np.asarray(uv, np.float64))
        rays = np.linalg.inv(self.camera_k) @ np.vstack([uv.T, np.ones(len(uv))])
        dirs = self.camera_r.T @ rays
        lam = -self.camera_c[2] / dirs[2]
        return (self.camera_c[:2, None] + lam * dirs[:2]).T

    def table_to_raster(self, xy: np.ndarray) -> np.ndarray:
        """Table metres ``(N, 2)`` to raster cell coordinates ``(N, 2)`` ``(col, row)`` (float)."""
        return (np.atleast_2d(xy) - self.raster_origin_m) / self.raster_res_m


def reflect_raster(count: np.ndarray, point_px: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Mirror a raster across the line through ``point_px`` (col, row) with unit ``normal``: same shape/dtype."""
    n = np.asarray(normal, np.float64)
    d = float(n @ point_px)
    m = np.eye(2) - 2.0 * np.outer(n, n)
    affine = np.hstack([m, (2.0 * d * n)[:, None]]).astype(np.float64)
    h, w = count.shape
    out = cv2.warpAffine(count.astype(np.float32), affine, (w, h), flags=cv2.INTER_NEAREST, borderValue=0)
    return out.astype(count.dtype)


def fold_raster(
    count: np.ndarray, point_px: np.ndarray, normal: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Fold every layer on the ``normal`` side of the line onto the other side: ``(folded, moved)`` rasters."""
    h, w = count.shape
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    side = (cols - point_px[0]) * normal[0] + (rows - point_px[1]) * normal[1] > 0
    moved = reflect_raster(np.where(side, count, 0).astype(count.dtype), point_px, normal)
    return np.where(side, 0, count).astype(count.dtype) + moved, moved


def _choose_fold(count: np.ndarray, rng: np.random.Generator, fraction: tuple[float, float]) -> tuple[
    np.ndarray, np.ndarray
]:
    """A random fold line moving a ``fraction`` of the silhouette: ``(point (col, row), unit normal)``."""
    rows, cols = np.nonzero(count > 0)
    theta = rng.uniform(0.0, 2.0 * np.pi)
    normal = np.array([np.cos(theta), np.sin(theta)])
    proj = cols * normal[0] + rows * normal[1]
    f = rng.uniform(*fraction)
    d = float(np.quantile(proj, 1.0 - f))
    centre = np.array([cols.mean(), rows.mean()])
    point = centre + (d - float(centre @ normal)) * normal
    return point, normal


def _camera(rng: np.random.Generator, cfg: RenderConfig, oblique: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """``(R world->camera, C centre, tilt_deg)`` for a camera looking at a point near the table centre."""
    tilt = rng.uniform(*cfg.oblique_tilt_deg) if oblique else rng.uniform(0.0, cfg.straight_tilt_deg)
    height = rng.uniform(*cfg.camera_height_m)
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    target = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.0])
    t = np.deg2rad(tilt)
    centre = target + height * np.array([np.tan(t) * np.cos(azimuth), np.tan(t) * np.sin(azimuth), 1.0])
    z = target - centre
    z /= np.linalg.norm(z)
    yaw = rng.uniform(0.0, 2.0 * np.pi)
    a = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    x = a - (a @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z]), centre, tilt


def _project(points_m: np.ndarray, k: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Table points ``(N, 2)`` (z = 0) to image pixels ``(N, 2)``."""
    pts = np.hstack([points_m, np.zeros((len(points_m), 1))])
    cam = (r @ (pts - c).T).T
    uv = (k @ cam.T).T
    return uv[:, :2] / uv[:, 2:3]


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], cells: int, sigma: float) -> np.ndarray:
    """Low-frequency Gaussian field with standard deviation ``sigma`` (bicubic upsampled white noise)."""
    h, w = shape
    small = rng.normal(0.0, 1.0, (max(cells * h // w, 2), cells)).astype(np.float32)
    field_ = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return field_ / max(float(field_.std()), 1e-6) * sigma


@dataclass(frozen=True)
class _Folded:
    """A garment laid out on the table raster and folded (the output of :func:`_lay_out_and_fold`).

    ``count``/``moved``/``prev``: (Hr, Wr) int16 layer counts after the last fold, moved by it, before it;
    ``point`` (col, row) and unit ``normal`` of the last fold line on the raster; ``origin`` (2,) table metres of
    cell (0, 0); ``fold``: the last fold's :class:`AxisFold` name or ``"random"``; ``angle_rad``: the garment's
    rotation on the table.
    """

    count: np.ndarray
    moved: np.ndarray
    prev: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    origin: np.ndarray
    fold: str
    angle_rad: float


def _lay_out_and_fold(
    rng: np.random.Generator, cfg: RenderConfig, spec: SceneType, kind: str, camera: tuple[np.ndarray, ...]
) -> _Folded:
    """A random garment pose, folded ``spec.folds`` times, whose folded and unfolded states stay in view.

    Up to 30 attempts; after each one that leaves the image (12 px margin) the garment shrinks by 5 %.
    """
    k, r, c = camera
    res = cfg.raster_res_m
    span = np.array([1.2, 1.0])
    origin = -span / 2
    hr, wr = int(round(span[1] / res)), int(round(span[0] / res))
    shrink = 1.0
    for _attempt in range(30):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        scale = GARMENT_SCALE_M[kind] * rng.uniform(0.85, 1.15) * shrink
        stretch = np.array([scale, scale])  # per-axis scale of the unit outline (a towel's aspect varies)
        if kind == "towel":
            stretch[1] *= rng.uniform(0.6, 1.2)
        outline = GARMENT_OUTLINES[kind] * stretch
        centre = outline.mean(axis=0)
        outline = outline - centre
        shift = rng.uniform(-0.04, 0.04, 2)
        poly_m = outline @ rot.T + shift
        count = np.zeros((hr, wr), np.int16)
        cv2.fillPoly(count, [np.round((poly_m - origin) / res * 16).astype(np.int32)], 1, cv2.LINE_8, shift=4)
        moved = np.zeros_like(count)
        prev = count
        point = normal = np.zeros(2)
        fold_name = "random"
        for _ in range(spec.folds):
            prev = count
            if spec.axis:
                fold = AXIS_FOLDS[kind][int(rng.integers(len(AXIS_FOLDS[kind])))]
                fold_name = fold.name
                n_unit = np.array(fold.normal)
                on_line_m = (n_unit * rng.uniform(*fold.offset) * stretch - centre) @ rot.T + shift
                point, normal = (on_line_m - origin) / res, rot @ n_unit  # axis normals survive the stretch
            else:
                point, normal = _choose_fold(count, rng, cfg.flap_fraction)
            count, moved = fold_raster(count, point, normal)
        rows, cols = np.nonzero((count > 0) | (prev > 0))
        uv = _project(origin + np.stack([cols[::50], rows[::50]], axis=1) * res, k, r, c)
        margin = 12
        if np.all((uv[:, 0] >= margin) & (uv[:, 0] < cfg.width - margin)) and np.all(
            (uv[:, 1] >= margin) & (uv[:, 1] < cfg.height - margin)
        ):
            break
        shrink *= 0.95
    return _Folded(count, moved, prev, point, normal, origin, fold_name, float(angle))


def _cloth_surface(rng: np.random.Generator, count: np.ndarray, thickness_m: float, cfg: RenderConfig) -> np.ndarray:
    """(Hr, Wr) float32 cloth height on the raster: ``thickness * layers`` plus an undulation, lightly blurred."""
    undulation = _smooth_field(rng, count.shape, 12, cfg.undulation_m) * np.maximum(count, 1)
    surface = (count.astype(np.float32) * thickness_m + (count > 0) * undulation).astype(np.float32)
    return cv2.GaussianBlur(surface, (0, 0), 1.0)


@dataclass(frozen=True)
class _Rays:
    """Every pixel's viewing ray met with the table top (z = 0).

    ``dirs`` (H, W, 3) world directions; ``map_x``/``map_y`` (H, W) float32 raster coordinates of the hit;
    ``on_table`` (H, W) bool, the hit lies on the table (else the ray goes on to the floor).
    """

    dirs: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray
    on_table: np.ndarray

    def sample_mask(self, raster: np.ndarray) -> np.ndarray:
        """(H, W) bool image of a raster mask (nearest cell)."""
        img = cv2.remap(raster.astype(np.uint8), self.map_x, self.map_y, cv2.INTER_NEAREST, borderValue=0)
        return img > 0


def _cast_rays(cfg: RenderConfig, camera: tuple[np.ndarray, ...], origin: np.ndarray) -> _Rays:
    k, r, c = camera
    res = cfg.raster_res_m
    us, vs = np.meshgrid(np.arange(cfg.width, dtype=np.float64), np.arange(cfg.height, dtype=np.float64))
    rays = np.stack([(us - k[0, 2]) / k[0, 0], (vs - k[1, 2]) / k[1, 1], np.ones_like(us)], axis=-1)
    dirs = rays @ r  # (H, W, 3) world directions (rows of r are camera axes)
    lam0 = -c[2] / dirs[..., 2]
    xy = c[:2] + lam0[..., None] * dirs[..., :2]
    map_x = ((xy[..., 0] - origin[0]) / res).astype(np.float32)
    map_y = ((xy[..., 1] - origin[1]) / res).astype(np.float32)
    on_table = (np.abs(xy[..., 0]) <= cfg.table_size_m[0] / 2) & (np.abs(xy[..., 1]) <= cfg.table_size_m[1] / 2)
    return _Rays(dirs, map_x, map_y, on_table)


def _true_depth(surface: np.ndarray, rays: _Rays, camera_c: np.ndarray, cfg: RenderConfig) -> np.ndarray:
    """(H, W) float64 metres along the optical axis to the cloth surface, the table, or the floor beyond it."""
    height_img = cv2.remap(surface, rays.map_x, rays.map_y, cv2.INTER_LINEAR, borderValue=0.0)
    depth = (height_img - camera_c[2]) / rays.dirs[..., 2]
    return np.where(rays.on_table, depth, (-cfg.floor_below_m - camera_c[2]) / rays.dirs[..., 2])


def _sensor(rng: np.random.Generator, depth: np.ndarray, cfg: RenderConfig) -> np.ndarray:
    """What the sensor reports: correlated + white noise, quantisation, random and blob dropouts; uint16 mm."""
    shape = (cfg.height, cfg.width)
    depth = depth + _smooth_field(rng, shape, 8, cfg.correlated_sigma_m)
    depth = depth + rng.normal(0.0, 1.0, shape) * cfg.noise_sigma_m * depth**2
    if cfg.quant_step_m > 0:
        depth = np.round(depth / cfg.quant_step_m) * cfg.quant_step_m
    depth_mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)
    invalid = rng.random(shape) < cfg.dropout_frac
    blobs = np.zeros(shape, np.uint8)
    for _ in range(cfg.dropout_blobs):
        centre = (int(rng.integers(cfg.width)), int(rng.integers(cfg.height)))
        cv2.circle(blobs, centre, int(rng.integers(3, 12)), 1, -1)
    depth_mm[invalid | (blobs > 0)] = 0
    return depth_mm


def _colour_view(
    rng: np.random.Generator, count: np.ndarray, garment: np.ndarray, rays: _Rays, cfg: RenderConfig
) -> np.ndarray:
    """(H, W, 3) uint8 RGB: white table with a light gradient, coloured cloth, upper layers a little brighter,
    dark layer edges, grey floor."""
    shape = (cfg.height, cfg.width)
    hue = rng.uniform(0, 180)
    sat = rng.uniform(110, 230)
    val = rng.uniform(80, 220)
    cloth = cv2.cvtColor(np.array([[[hue, sat, val]]], np.uint8), cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)
    layers = cv2.remap(count.astype(np.float32), rays.map_x, rays.map_y, cv2.INTER_NEAREST, borderValue=0.0)
    shade = 1.0 + 0.04 * np.clip(layers - 1, 0, 3)
    edge = cv2.morphologyEx(layers, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    shade = np.where(edge & garment, 0.75, shade)
    table_rgb = 238.0 + _smooth_field(rng, shape, 4, 6.0)
    rgb = np.where(garment[..., None], cloth[None, None, :] * shade[..., None], table_rgb[..., None])
    rgb = np.where(rays.on_table[..., None], rgb, 90.0)
    return np.clip(rgb + rng.normal(0.0, 3.0, rgb.shape), 0, 255).astype(np.uint8)


def _fold_line_in_image(
    fold_point_m: np.ndarray, unfold_dir_m: np.ndarray, camera: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """``(two image points of the fold line (2, 2), unit image direction of the unfold (2,))``."""
    k, r, c = camera
    tangent = np.array([-unfold_dir_m[1], unfold_dir_m[0]])
    line_px = _project(np.stack([fold_point_m - 0.05 * tangent, fold_point_m + 0.05 * tangent]), k, r, c)
    dir_px = _project(np.stack([fold_point_m, fold_point_m + 0.02 * unfold_dir_m]), k, r, c)
    unfold_dir_px = dir_px[1] - dir_px[0]
    return line_px, unfold_dir_px / np.linalg.norm(unfold_dir_px)


def generate_scene(
    scene_type: str, index: int, seed: int = 0, config: RenderConfig | None = None
) -> FoldScene:
    """Render scene ``index`` of ``scene_type`` (deterministic in ``(scene_type, index, seed)``).

    Args:
        scene_type: a key of :data:`SCENE_TYPES`.
        index: scene number; also picks the cloth thickness ``THICKNESSES_M[index % 3]``.
        seed: benchmark seed.
        config: camera/sensor model (defaults to :class:`RenderConfig`).

    Returns:
        A :class:`FoldScene`.
    """
    if scene_type not in SCENE_TYPES:
        raise ValueError(f"generate_scene: unknown scene_type {scene_type!r}; known: {sorted(SCENE_TYPES)}")
    cfg = config or RenderConfig()
    spec = SCENE_TYPES[scene_type]
    rng = np.random.default_rng([seed, spec.stream, index])
    kind = spec.garments[int(rng.integers(len(spec.garments)))]
    thickness = THICKNESSES_M[index % len(THICKNESSES_M)]

    # Camera first, then a garment pose whose folded and unfolded states both stay inside the image. The order
    # of the random draws (camera, pose and folds, undulation, sensor, colours) fixes every scene.
    k = np.array([[cfg.focal_px, 0, (cfg.width - 1) / 2], [0, cfg.focal_px, (cfg.height - 1) / 2], [0, 0, 1]])
    r, c, tilt = _camera(rng, cfg, spec.oblique)
    camera = (k, r, c)
    folded = _lay_out_and_fold(rng, cfg, spec, kind, camera)
    fold_point_m = folded.origin + folded.point * cfg.raster_res_m
    unfold_dir_m = folded.normal.copy()  # the flap came from the normal side, so unfolding moves it along +normal
    surface = _cloth_surface(rng, folded.count, thickness, cfg)
    rays = _cast_rays(cfg, camera, folded.origin)
    garment = rays.sample_mask(folded.count > 0)
    depth_mm = _sensor(rng, _true_depth(surface, rays, c, cfg), cfg)
    rgb = _colour_view(rng, folded.count, garment, rays, cfg)
    line_px, unfold_dir_px = _fold_line_in_image(fold_point_m, unfold_dir_m, camera)
    return FoldScene(
        depth_mm=depth_mm,
        rgb=rgb,
        garment=garment,
        flap=rays.sample_mask(folded.moved > 0),
        unfolded=rays.sample_mask(folded.prev > 0),
        fold_line_px=line_px.astype(np.float32),
        unfold_dir_px=unfold_dir_px.astype(np.float32),
        fold_point_m=fold_point_m,
        unfold_dir_m=unfold_dir_m,
        count_folded=folded.count,
        count_flap=folded.moved,
        count_unfolded=folded.prev,
        camera_k=k,
        camera_r=r,
        camera_c=c,
        garment_kind=kind,
        scene_type=scene_type,
        thickness_m=thickness,
        tilt_deg=float(tilt),
        raster_origin_m=folded.origin,
        raster_res_m=cfg.raster_res_m,
        extras={"fold": folded.fold, "garment_angle_rad": folded.angle_rad},
    )
