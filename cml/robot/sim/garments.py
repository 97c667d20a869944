"""Procedural flat garment meshes with landmark-tagged vertices.

Every garment is a **single-layer sheet**: the flat silhouette of the garment lying front-up on the table,
triangulated at a chosen spacing. The world frame puts the garment in the ``z = 0`` plane with ``+y`` towards
the collar/waist (the top of the canonical top view) and ``+x`` towards the image's right.

Left/right follow DeepFashion: ``left_*`` is the landmark on the image's LEFT (``x < 0``) for the garment
lying front-up in the canonical top view, which is the wearer's right.

Landmark placement (all at outline corners, so each is exactly one mesh vertex):

* upper body (tee, long-sleeve, tank): collar = where the neckline meets the shoulder seam; sleeve = the
  middle of the cuff (tank: the bottom of the armhole); hem = the bottom corners. No waistline (as in
  DeepFashion's upper-body annotation).
* lower body (shorts, trousers): waistline = the waistband corners; hem = the middle of each leg opening.
  Skirt: waistline = waistband corners, hem = the bottom corners.
* towel (no DeepFashion category, ``category = NO_CATEGORY``, category type 2 "other"): the top-left corner is
  ``left_collar``, top-right ``right_collar``, bottom-left ``left_hem``, bottom-right ``right_hem``; the sleeve
  and waistline slots stay empty.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import Delaunay

from cml.data.tables import (
    DEEPFASHION_CATEGORIES,
    LANDMARK_NAMES,
    NO_CATEGORY,
    NUM_LANDMARKS,
    category_index,
)

#: Garment type -> DeepFashion category name (``None``: no DeepFashion category).
GARMENT_CATEGORIES: dict[str, str | None] = {
    "tee": "Tee",
    "long_sleeve": "Sweater",
    "tank": "Tank",
    "shorts": "Shorts",
    "trousers": "Jeans",
    "skirt": "Skirt",
    "towel": None,
}
GARMENT_TYPES: tuple[str, ...] = tuple(GARMENT_CATEGORIES)

#: In-Lab / DeepFashion CSV ``category_type``: 0 upper, 1 lower, 2 full body or other.
CATEGORY_TYPE_UPPER, CATEGORY_TYPE_LOWER, CATEGORY_TYPE_OTHER = 0, 1, 2

_SLOT = {name: i for i, name in enumerate(LANDMARK_NAMES)}


@dataclass(frozen=True)
class GarmentParams:
    """Size and proportions of one garment, metres and radians.

    Attributes:
        width_m: torso / waist / towel width.
        length_m: torso length (collar to hem), trouser/skirt length, towel height.
        sleeve_length_m: sleeve length along its axis (upper body); leg-opening width (lower body).
        sleeve_width_m: sleeve cuff opening (upper body); hip flare (lower body: hips minus waist, each side).
        neck_width_m: neckline width (upper body); crotch depth below the waist (trousers, shorts).
        sleeve_angle_rad: sleeve axis below horizontal.
    """

    width_m: float
    length_m: float
    sleeve_length_m: float = 0.0
    sleeve_width_m: float = 0.0
    neck_width_m: float = 0.0
    sleeve_angle_rad: float = 0.0

    def scaled(self, scale: float, aspect: float = 1.0) -> GarmentParams:
        """A copy with every length times ``scale`` and the length additionally times ``aspect``."""
        return replace(
            self,
            width_m=self.width_m * scale,
            length_m=self.length_m * scale * aspect,
            sleeve_length_m=self.sleeve_length_m * scale,
            sleeve_width_m=self.sleeve_width_m * scale,
            neck_width_m=self.neck_width_m * scale,
        )


DEFAULT_PARAMS: dict[str, GarmentParams] = {
    "tee": GarmentParams(0.48, 0.66, 0.20, 0.16, 0.17, np.deg2rad(30.0)),
    "long_sleeve": GarmentParams(0.50, 0.66, 0.56, 0.11, 0.17, np.deg2rad(55.0)),
    "tank": GarmentParams(0.42, 0.62, 0.0, 0.0, 0.18, 0.0),
    "shorts": GarmentParams(0.40, 0.48, 0.22, 0.03, 0.26),
    "trousers": GarmentParams(0.38, 0.98, 0.18, 0.03, 0.28),
    "skirt": GarmentParams(0.36, 0.55, 0.0, 0.10, 0.0),
    "towel": GarmentParams(0.50, 0.34),
}


@dataclass
class Garment:
    """A triangulated flat garment.

    Attributes:
        kind: one of :data:`GARMENT_TYPES`.
        params: the size it was made with.
        vertices: (N, 3) float64 flat rest positions, metres (``z = 0``).
        triangles: (T, 3) int32 vertex indices, counter-clockwise seen from ``+z`` (the front).
        uv: (N, 2) float64 texture coordinates in [0, 1].
        landmark_vertex: (8,) int64 vertex index per landmark slot, -1 where the garment has none.
        points: extra named vertices (``shoulder_left``, ``armpit_right``, ``crotch``, ``corner_*`` ...) plus
            every landmark name.
        spacing_m: the triangulation spacing.
        back_vertex: two-layer garments (:func:`two_layer`): (N,) the back-panel twin of each vertex (itself on a
            seam, where front and back are one vertex); ``None`` for a single sheet.
    """

    kind: str
    params: GarmentParams
    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    landmark_vertex: np.ndarray
    points: dict[str, int] = field(default_factory=dict)
    spacing_m: float = 0.04
    back_vertex: np.ndarray | None = None

    @property
    def layers(self) -> int:
        """1 for a single sheet, 2 for front and back panels joined at the seams."""
        return 1 if self.back_vertex is None else 2

    @property
    def category(self) -> int:
        """0-based DeepFashion-50 index, or :data:`~cml.data.tables.NO_CATEGORY` for the towel."""
        name = GARMENT_CATEGORIES[self.kind]
        return NO_CATEGORY if name is None else category_index(name)

    @property
    def category_type(self) -> int:
        """CSV ``category_type``: 0 upper, 1 lower, 2 other (towel)."""
        if self.category == NO_CATEGORY:
            return CATEGORY_TYPE_OTHER
        return DEEPFASHION_CATEGORIES[self.category][1] - 1

    @property
    def has_landmark(self) -> np.ndarray:
        """(8,) bool: which slots this garment type fills."""
        return self.landmark_vertex >= 0

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])


def make_garment(
    kind: str, params: GarmentParams | None = None, spacing_m: float = 0.04
) -> Garment:
    """Build a flat garment mesh.

    Args:
        kind: one of :data:`GARMENT_TYPES`.
        params: sizes; :data:`DEFAULT_PARAMS` for the type when ``None``.
        spacing_m: target edge length of the triangulation (smaller = denser, slower physics).

    Returns:
        The garment, centred on the origin in ``z = 0``.

    Raises:
        ValueError: for an unknown type or a spacing that is not positive or too coarse for the garment.
    """
    if kind not in GARMENT_CATEGORIES:
        raise ValueError(f"unknown garment type {kind!r}; known: {', '.join(GARMENT_TYPES)}")
    if not spacing_m > 0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
    p = params or DEFAULT_PARAMS[kind]
    outline, named = _OUTLINES[kind](p)
    if spacing_m > 0.5 * min(p.width_m, p.length_m):
        raise ValueError(f"spacing_m={spacing_m} too coarse for a {kind} of {p.width_m} x {p.length_m} m")
    verts2d, tris, corner_ids = _triangulate(outline, spacing_m)
    points = {name: corner_ids[i] for name, i in named.items()}
    lm = np.full(NUM_LANDMARKS, -1, np.int64)
    for name, vid in points.items():
        if name in _SLOT:
            lm[_SLOT[name]] = vid
    lo, hi = verts2d.min(0), verts2d.max(0)
    uv = (verts2d - lo) / np.maximum(hi - lo, 1e-9)
    vertices = np.concatenate([verts2d, np.zeros((len(verts2d), 1))], axis=1)
    return Garment(kind, p, vertices, tris.astype(np.int32), uv, lm, points, spacing_m)


#: The openings of each garment type, as pairs of named outline corners: the outline between the two (the shorter
#: way round) is open, so front and back panels are separate there; everywhere else the outline is a seam.
OPENINGS: dict[str, tuple[tuple[str, str], ...]] = {
    "tee": (("left_collar", "right_collar"), ("cuff_top_left", "cuff_bottom_left"),
            ("cuff_top_right", "cuff_bottom_right"), ("left_hem", "right_hem")),
    "long_sleeve": (("left_collar", "right_collar"), ("cuff_top_left", "cuff_bottom_left"),
                    ("cuff_top_right", "cuff_bottom_right"), ("left_hem", "right_hem")),
    "tank": (("left_collar", "right_collar"), ("shoulder_left", "left_sleeve"), ("shoulder_right", "right_sleeve"),
             ("left_hem", "right_hem")),
    "shorts": (("left_waistline", "right_waistline"), ("leg_outer_left", "leg_inner_left"),
               ("leg_outer_right", "leg_inner_right")),
    "trousers": (("left_waistline", "right_waistline"), ("leg_outer_left", "leg_inner_left"),
                 ("leg_outer_right", "leg_inner_right")),
    "skirt": (("left_waistline", "right_waistline"), ("left_hem", "right_hem")),
}  # fmt: skip


def boundary_loop(triangles: np.ndarray) -> np.ndarray:
    """The outline of a sheet as one loop of vertex ids, counter-clockwise seen from ``+z``.

    Args:
        triangles: (T, 3) counter-clockwise triangles of a sheet whose outline is one closed curve.

    Raises:
        ValueError: when the boundary is not one simple loop.
    """
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    outer = edges[counts[inverse.ravel()] == 1]
    following = {int(a): int(b) for a, b in outer}
    if len(following) != len(outer):
        raise ValueError("the outline touches itself (a vertex starts two boundary edges)")
    start = int(outer[0, 0])
    loop = [start]
    while (nxt := following[loop[-1]]) != start:
        loop.append(nxt)
        if len(loop) > len(outer):
            raise ValueError("the outline is not one closed loop")
    if len(loop) != len(outer):
        raise ValueError(f"the outline has {len(outer)} boundary edges but one loop holds {len(loop)}: holes?")
    return np.array(loop, np.int64)


def _arc_inside(loop: np.ndarray, a: int, b: int) -> np.ndarray:
    """The vertices strictly between ``a`` and ``b`` along ``loop``, the shorter way round."""
    i, j = int(np.flatnonzero(loop == a)[0]), int(np.flatnonzero(loop == b)[0])
    n = len(loop)
    forward = loop[(i + 1 + np.arange((j - i - 1) % n)) % n]
    backward = loop[(j + 1 + np.arange((i - j - 1) % n)) % n]
    return forward if len(forward) <= len(backward) else backward


def two_layer(garment: Garment, gap_m: float = 0.006, back_neck_depth: float = 1.0) -> Garment:
    """Front and back panels joined at the seams: the garment as it is sewn, for physics that drapes like cloth.

    The back panel is a copy of the front sheet below it (``z = -gap_m / 2``, the front at ``+gap_m / 2``); outline
    vertices on a seam are shared by both panels (at ``z = 0``), those strictly inside an opening of
    :data:`OPENINGS` (neckline, cuffs, hem, waist, leg openings) and all inner vertices have a twin on the back.
    Landmarks stay on their front-panel vertices (on a seam corner they belong to both panels). A towel has no back
    and is returned unchanged.

    A sewn top's back neckline is cut much higher than its front one, so through the front neckline one sees the
    inside of the back panel, not what lies behind the garment. ``back_neck_depth`` is the back neckline's depth as
    a share of the front's (upper-body garments only; 1 cuts both alike): the back panel's neckline and the band of
    back vertices below it, down to twice the front neckline's depth, are stretched up to it, the collar corners
    (on the seam) staying where they are.

    Args:
        garment: a single sheet from :func:`make_garment`.
        gap_m: initial distance between the panels (more than twice the cloth's collision radius).
        back_neck_depth: the back neckline's depth over the front's, in ``(0, 1]``.

    Returns:
        A garment whose first ``garment.num_vertices`` vertices are the front panel; ``back_vertex`` maps each to
        its back twin. Back triangles are counter-clockwise seen from ``-z`` (the outside of the back panel).
    """
    if garment.back_vertex is not None or garment.kind not in OPENINGS:
        return garment
    if not gap_m > 0:
        raise ValueError(f"gap_m must be > 0, got {gap_m}")
    if not 0 < back_neck_depth <= 1:
        raise ValueError(f"back_neck_depth must be in (0, 1], got {back_neck_depth}")
    n = garment.num_vertices
    loop = boundary_loop(garment.triangles)
    open_inside = np.concatenate([_arc_inside(loop, garment.points[a], garment.points[b])
                                  for a, b in OPENINGS[garment.kind]])  # fmt: skip
    seam = np.zeros(n, bool)
    seam[loop] = True
    seam[open_inside] = False
    twin = np.arange(n, dtype=np.int64)
    doubled = np.flatnonzero(~seam)
    twin[doubled] = n + np.arange(len(doubled))
    front = garment.vertices.copy()
    front[:, 2] = np.where(seam, 0.0, 0.5 * gap_m)
    back = garment.vertices[doubled].copy()
    back[:, 2] = -0.5 * gap_m
    if back_neck_depth < 1 and garment.category_type == CATEGORY_TYPE_UPPER:
        back[:, 1] = _raised_neckline(garment, loop, back[:, :2], back_neck_depth)
    back_triangles = twin[garment.triangles][:, ::-1]
    return replace(
        garment,
        vertices=np.concatenate([front, back]),
        triangles=np.concatenate([garment.triangles, back_triangles]).astype(np.int32),
        uv=np.concatenate([garment.uv, garment.uv[doubled]]),
        back_vertex=twin,
    )


def _raised_neckline(garment: Garment, loop: np.ndarray, xy: np.ndarray, ratio: float) -> np.ndarray:
    """The y of back-panel points ``xy`` with the neckline ``ratio`` as deep as the front's (see :func:`two_layer`).

    Between the collar corners the front neckline is the curve ``y_f(x)`` (below the corners' height ``top``); the
    back one is ``top - ratio * (top - y_f(x))``. Each point between the corners and above ``y_lo`` (the deepest
    point of the neckline less its depth again) moves up in proportion, so ``y_lo`` stays and ``y_f`` goes to the
    back curve: the stretch spreads over a band of triangles instead of one row."""
    left, right = garment.points["left_collar"], garment.points["right_collar"]
    arc = np.concatenate([[left], _arc_inside(loop, left, right), [right]])
    curve = garment.vertices[arc, :2]
    curve = curve[np.argsort(curve[:, 0])]
    top = float(curve[[0, -1], 1].mean())
    depth = top - float(curve[:, 1].min())
    y_lo = top - 2.0 * depth
    x, y = xy[:, 0], xy[:, 1]
    between = (x > curve[0, 0]) & (x < curve[-1, 0]) & (y > y_lo)
    y_front = np.interp(x, curve[:, 0], curve[:, 1])
    y_back = top - ratio * (top - y_front)
    scale = (y_back - y_lo) / np.maximum(y_front - y_lo, 1e-9)
    return np.where(between, y_lo + (y - y_lo) * scale, y)


# ---------------------------------------------------------------------------------------------- outlines
# Each outline function returns the polygon (counter-clockwise, (M, 2) metres) and a map from point name to
# polygon corner index. Left side = x < 0.

Outline = tuple[np.ndarray, dict[str, int]]


def _mirror(left: list[tuple[str, tuple[float, float]]], top_arc: list[tuple[float, float]]) -> Outline:
    """Polygon from the left half (listed from the top centre going down the left side to the bottom centre).

    ``left`` holds ``(name, (x, y))`` with ``x <= 0`` (names ending in ``_left`` are mirrored to ``_right``);
    ``top_arc`` are unnamed points between the right and left top corners (e.g. the neckline), left to right.
    """
    pts: list[tuple[float, float]] = []
    names: dict[str, int] = {}
    for name, xy in left:
        if name:
            names[name] = len(pts)
        pts.append(xy)
    for name, (x, y) in reversed(left):
        if abs(x) < 1e-12:
            continue  # centre points appear once
        if name:
            names[name.replace("left", "right")] = len(pts)
        pts.append((-x, y))
    for xy in reversed(top_arc):
        pts.append(xy)
    poly = np.array(pts, np.float64)
    # Make it counter-clockwise.
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if area < 0:
        poly = poly[::-1].copy()
        names = {k: len(poly) - 1 - v for k, v in names.items()}
    return poly, names


def _neckline(nw: float, top: float, depth: float, n: int = 5) -> list[tuple[float, float]]:
    """Points strictly between the two collar corners, left to right (a half ellipse below ``top``)."""
    t = np.linspace(np.pi, 2 * np.pi, n + 2)[1:-1]
    return [(float(nw * np.cos(a)), float(top + depth * np.sin(a))) for a in t]


def _upper(p: GarmentParams, sleeves: bool) -> Outline:
    top, bot = p.length_m / 2, -p.length_m / 2
    hw, nw = p.width_m / 2, p.neck_width_m / 2
    armhole = 0.24 * p.length_m
    left: list[tuple[str, tuple[float, float]]] = []
    if sleeves:
        shoulder = (-hw, top - 0.05 * p.length_m)
        d = np.array([-np.cos(p.sleeve_angle_rad), -np.sin(p.sleeve_angle_rad)])
        n = np.array([d[1], -d[0]])  # perpendicular, pointing below the sleeve
        if n[1] > 0:
            n = -n
        cuff_top = np.array(shoulder) + p.sleeve_length_m * d
        cuff_mid = cuff_top + 0.5 * p.sleeve_width_m * n
        cuff_bot = cuff_top + p.sleeve_width_m * n
        armpit_y = min(top - armhole, cuff_bot[1] + (-hw - cuff_bot[0]) * np.tan(p.sleeve_angle_rad))
        left += [
            ("left_collar", (-nw, top)),
            ("shoulder_left", shoulder),
            ("cuff_top_left", tuple(cuff_top)),
            ("left_sleeve", tuple(cuff_mid)),
            ("cuff_bottom_left", tuple(cuff_bot)),
            ("armpit_left", (-hw, float(armpit_y))),
        ]
    else:
        strap = 0.06
        left += [
            ("left_collar", (-nw, top)),
            ("shoulder_left", (-nw - strap, top)),
            ("", (-nw - strap - 0.25 * (hw - nw - strap), top - 0.45 * armhole)),
            ("left_sleeve", (-hw, top - armhole)),  # the armhole bottom: sleeve landmark and armpit at once
        ]
    left += [("waist_side_left", (-hw, bot + 0.45 * p.length_m)), ("left_hem", (-hw, bot)), ("hem_centre", (0.0, bot))]
    poly, names = _mirror(left, _neckline(nw, top, 0.09 * p.length_m if sleeves else 0.16 * p.length_m))
    if not sleeves:
        names["armpit_left"], names["armpit_right"] = names["left_sleeve"], names["right_sleeve"]
    return poly, names


def _legs(p: GarmentParams) -> Outline:
    top, bot = p.length_m / 2, -p.length_m / 2
    hw = p.width_m / 2
    hip = hw + p.sleeve_width_m
    leg_w = p.sleeve_length_m
    outer_bot = -(hip + 0.02)
    inner_bot = outer_bot + leg_w
    if inner_bot > -0.015:
        raise ValueError(f"leg opening {leg_w} m too wide for hips {2 * hip} m: the legs would overlap")
    crotch_y = top - p.neck_width_m
    left = [
        ("waist_centre", (0.0, top)),
        ("left_waistline", (-hw, top)),
        ("hip_left", (-hip, top - 0.12 * p.length_m)),
        ("leg_outer_left", (outer_bot, bot)),
        ("left_hem", (0.5 * (outer_bot + inner_bot), bot)),
        ("leg_inner_left", (inner_bot, bot)),
        ("crotch", (0.0, crotch_y)),
    ]
    return _mirror(left, [])


def _skirt(p: GarmentParams) -> Outline:
    top, bot = p.length_m / 2, -p.length_m / 2
    hw = p.width_m / 2
    left = [
        ("waist_centre", (0.0, top)),
        ("left_waistline", (-hw, top)),
        ("hip_left", (-hw - 0.5 * p.sleeve_width_m, top - 0.2 * p.length_m)),
        ("left_hem", (-hw - p.sleeve_width_m, bot)),
        ("hem_centre", (0.0, bot)),
    ]
    return _mirror(left, [])


def _towel(p: GarmentParams) -> Outline:
    hw, hh = p.width_m / 2, p.length_m / 2
    left = [
        ("top_centre", (0.0, hh)),
        ("left_collar", (-hw, hh)),
        ("left_hem", (-hw, -hh)),
        ("bottom_centre", (0.0, -hh)),
    ]
    poly, names = _mirror(left, [])
    for side in ("left", "right"):
        names[f"corner_top_{side}"] = names[f"{side}_collar"]
        names[f"corner_bottom_{side}"] = names[f"{side}_hem"]
    return poly, names


_OUTLINES: Mapping[str, Callable[[GarmentParams], Outline]] = {
    "tee": lambda p: _upper(p, sleeves=True),
    "long_sleeve": lambda p: _upper(p, sleeves=True),
    "tank": lambda p: _upper(p, sleeves=False),
    "shorts": _legs,
    "trousers": _legs,
    "skirt": _skirt,
    "towel": _towel,
}


# ----------------------------------------------------------------------------------------- triangulation


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) bool even-odd point-in-polygon test for (N, 2) points and a (M, 2) polygon."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(crosses & (x < xint), axis=1) % 2 == 1


def _segment_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(N,) distance from each (N, 2) point to the polygon outline."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip(np.sum(ap * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.min(np.linalg.norm(points[:, None, :] - closest, axis=-1), axis=1)


def _triangulate(poly: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate a simple polygon at spacing ``h``.

    Returns:
        ``(vertices (N, 2), triangles (T, 3) counter-clockwise, corner_ids (M,))`` where ``corner_ids[i]`` is
        the vertex of polygon corner ``i``.
    """
    boundary: list[np.ndarray] = []
    corner_rows: list[int] = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / h)))
        corner_rows.append(sum(len(s) for s in boundary))
        boundary.append(a + (b - a) * (np.arange(n)[:, None] / n))
    bpts = np.concatenate(boundary)
    lo, hi = poly.min(0), poly.max(0)
    dy = h * np.sqrt(3) / 2
    rows = np.arange(lo[1], hi[1] + dy, dy)
    grid = []
    for r, y in enumerate(rows):
        xs = np.arange(lo[0] + (0.5 * h if r % 2 else 0.0), hi[0] + h, h)
        grid.append(np.stack([xs, np.full_like(xs, y)], 1))
    gpts = np.concatenate(grid)
    keep = _inside(gpts, poly) & (_segment_distance(gpts, poly) > 0.55 * h)
    pts = np.concatenate([bpts, gpts[keep]])
    tri = Delaunay(pts).simplices
    centroid = pts[tri].mean(1)
    ok = _inside(centroid, poly)
    edges = np.linalg.norm(pts[tri] - pts[np.roll(tri, -1, axis=1)], axis=-1)
    ok &= edges.max(1) < 2.0 * h
    tri = tri[ok]
    # Orient counter-clockwise.
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tri[cross < 0] = tri[cross < 0][:, ::-1]
    tri = tri[np.abs(cross) > 1e-3 * h * h]
    used = np.unique(tri)
    remap = np.full(len(pts), -1, np.int64)
    remap[used] = np.arange(len(used))
    corner_ids = remap[np.array(corner_rows)]
    if np.any(corner_ids < 0):
        raise ValueError(f"triangulation at spacing {h} m lost an outline corner; use a finer spacing")
    return pts[used], remap[tri], corner_ids
