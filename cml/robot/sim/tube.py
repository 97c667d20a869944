"""Tubes of cloth (trouser legs, sleeves) as MuJoCo flex, the grippers that hold their rims, and trousers.

A :class:`Tube` is a triangulated cylinder or cone, open at both ends, with its vertices indexed by ring and by
angle: vertex ``ring * n_around + k`` lies on ring ``ring`` (0 = the top rim, ``n_rings - 1`` = the bottom rim) at
angle ``2 pi k / n_around`` around the axis. :func:`tube_flexcomp` writes it as a ``flexcomp`` (``type="direct"``,
``dim="2"``, one body with three slide joints per vertex, named ``{flex}_{vertex}``) with a :class:`TubeMaterial`.

A gripper holding a rim is a mocap body plus one ``connect`` equality per rim vertex, anchored where the vertex
is relative to the gripper (:func:`rim_welds`): the held rim moves and turns with the gripper as a rigid ring,
which keeps the opening open. The summed constraint force of those equalities (:func:`equality_force`) is the
gripper's wrist force sensor.

Trousers (:func:`make_trousers`, :func:`trousers_mjcf`) are two leg tubes side by side whose top rims form the
waistband: each rim is held open by its own gripper (``{name}_gripper_left`` / ``_right``), and a crotch seam joins
the two tubes: ``connect`` equalities between the innermost vertices of each tube's second and third rings (a soft
constraint, so the seam gives a little when one side is pulled up alone). The mesh between the tubes (the seat of
the trousers) is not simulated: at the waistband the two rims are the garment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

SIDES: tuple[str, ...] = ("left", "right")


@dataclass(frozen=True)
class TubeMaterial:
    """Cloth of a tube (MuJoCo flex shell elasticity).

    Attributes:
        name: the preset's name.
        density_kg_m2: mass per area.
        young_pa: Young's modulus; stretch stiffness grows with ``young_pa * thickness_m``, bending stiffness with
            ``young_pa * thickness_m ** 3``.
        poisson: Poisson ratio.
        thickness_m: shell thickness for the elasticity model.
        damping: elastic damping.
        friction: sliding friction against the body and the floor.
        radius_m: collision radius of the sheet (half its collision thickness).
        rgba: colour.
    """

    name: str
    density_kg_m2: float
    young_pa: float
    poisson: float
    thickness_m: float
    damping: float
    friction: float
    radius_m: float = 0.004
    rgba: tuple[float, float, float, float] = (0.2, 0.3, 0.6, 1.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("name", "rgba", "poisson"):
                continue
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TubeMaterial.{f.name} must be positive and finite, got {v!r}")
        if not 0.0 <= self.poisson < 0.5:
            raise ValueError(f"TubeMaterial.poisson must lie in [0, 0.5), got {self.poisson!r}")


#: Named materials: thin and slippery (``light``), cotton-like (``medium``), denim-like (``stiff``). At the coarse
#: resolutions the dressing scenes use (12 vertices around), a closed tube resists bending like a thin-walled beam
#: through its membrane stiffness; the moduli are low (stretch under its own weight stays under about 5 %) so a
#: horizontally held tube still droops.
MATERIALS: dict[str, TubeMaterial] = {
    "light": TubeMaterial("light", 0.12, 2e6, 0.2, 1.5e-4, 2e-3, 0.4, rgba=(0.75, 0.25, 0.25, 1.0)),
    "medium": TubeMaterial("medium", 0.25, 5e6, 0.2, 3e-4, 2e-3, 0.6, rgba=(0.25, 0.55, 0.3, 1.0)),
    "stiff": TubeMaterial("stiff", 0.45, 6e6, 0.2, 5e-4, 3e-3, 0.8, rgba=(0.2, 0.3, 0.6, 1.0)),
}


def material(name: str) -> TubeMaterial:
    """The preset ``name`` of :data:`MATERIALS`."""
    if name not in MATERIALS:
        raise ValueError(f"unknown tube material {name!r}; known: {', '.join(MATERIALS)}")
    return MATERIALS[name]


@dataclass(frozen=True)
class TubeSpec:
    """Shape and resolution of a tube, metres.

    Attributes:
        radius_top_m: radius of the top rim (ring 0).
        radius_bottom_m: radius of the bottom rim.
        length_m: top rim to bottom rim along the axis.
        n_around: vertices per ring (>= 6).
        ring_spacing_m: target distance between rings (the rings are spread evenly, at least 2).
    """

    radius_top_m: float = 0.085
    radius_bottom_m: float = 0.07
    length_m: float = 0.6
    n_around: int = 12
    ring_spacing_m: float = 0.05

    def __post_init__(self) -> None:
        for name in ("radius_top_m", "radius_bottom_m", "length_m", "ring_spacing_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"TubeSpec.{name} must be a positive finite length in metres, got {v!r}")
        if self.n_around < 6:
            raise ValueError(f"TubeSpec.n_around must be >= 6, got {self.n_around}")

    @property
    def n_rings(self) -> int:
        return max(2, int(round(self.length_m / self.ring_spacing_m)) + 1)


@dataclass
class Tube:
    """A triangulated open tube.

    Attributes:
        spec: its shape.
        vertices: (N, 3) float64 rest positions, world metres (``N = n_rings * n_around``).
        triangles: (T, 3) int32 vertex indices.
        origin_m: (3,) centre of the top rim.
        axis: (3,) unit vector from the top rim's centre towards the bottom rim's.
        frame: (2, 3) the unit vectors ``u, v`` across the axis; vertex ``k`` of a ring lies at angle
            ``2 pi k / n_around`` from ``u`` towards ``v``.
    """

    spec: TubeSpec
    vertices: np.ndarray
    triangles: np.ndarray
    origin_m: np.ndarray
    axis: np.ndarray
    frame: np.ndarray = field(repr=False)

    @property
    def n_rings(self) -> int:
        return self.spec.n_rings

    @property
    def n_around(self) -> int:
        return self.spec.n_around

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    def ring(self, i: int) -> np.ndarray:
        """(n_around,) int64 vertex indices of ring ``i`` (negative counts from the bottom)."""
        i = range(self.n_rings)[i]
        return np.arange(i * self.n_around, (i + 1) * self.n_around, dtype=np.int64)

    @property
    def top_rim(self) -> np.ndarray:
        return self.ring(0)

    @property
    def bottom_rim(self) -> np.ndarray:
        return self.ring(-1)

    def vertex(self, ring: int, k: int) -> int:
        """Index of vertex ``k`` (mod ``n_around``) on ring ``ring``."""
        return range(self.n_rings)[ring] * self.n_around + k % self.n_around


def _frame(axis: np.ndarray, ref: np.ndarray | None) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    r = np.array([1.0, 0.0, 0.0]) if ref is None else np.asarray(ref, np.float64)
    u = r - (r @ a) * a
    if np.linalg.norm(u) < 1e-6:
        u = np.array([0.0, 1.0, 0.0]) - a[1] * a
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(a, u)])


def make_tube(spec: TubeSpec, origin_m: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
              axis: np.ndarray | tuple[float, float, float] = (0.0, 0.0, -1.0),
              ref: np.ndarray | tuple[float, float, float] | None = None) -> Tube:
    """A tube whose top rim is centred on ``origin_m`` and whose axis points along ``axis`` (towards the bottom).

    ``ref`` picks the angle-0 direction (projected across the axis; default ``+x``).

    Raises:
        ValueError: for a zero or non-finite axis.
    """
    a = np.asarray(axis, np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise ValueError(f"axis must be a finite non-zero 3-vector, got {axis!r}")
    a = a / np.linalg.norm(a)
    o = np.asarray(origin_m, np.float64)
    uv = _frame(a, None if ref is None else np.asarray(ref, np.float64))
    n, m = spec.n_around, spec.n_rings
    s = np.linspace(0.0, spec.length_m, m)
    r = np.linspace(spec.radius_top_m, spec.radius_bottom_m, m)
    theta = 2 * np.pi * np.arange(n) / n
    across = np.cos(theta)[:, None] * uv[0] + np.sin(theta)[:, None] * uv[1]  # (n, 3)
    verts = o + s[:, None, None] * a + r[:, None, None] * across[None]
    tris = []
    for i in range(m - 1):
        for k in range(n):
            p, q = i * n + k, i * n + (k + 1) % n
            tris += [(p, q, p + n), (q, q + n, p + n)]
    return Tube(spec, verts.reshape(-1, 3), np.array(tris, np.int32), o, a, uv)


def tube_area_m2(tube: Tube) -> float:
    v = tube.vertices
    t = tube.triangles
    return float(0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1).sum())


def _f(v: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.ravel(v))


def tube_flexcomp(tube: Tube, mat: TubeMaterial, name: str, selfcollide: str = "none") -> str:
    """The ``<flexcomp>`` (for ``<worldbody>``) of ``tube`` in material ``mat``; vertex bodies are ``{name}_{i}``.

    ``selfcollide`` is MuJoCo's flex self-collision mode (``none`` by default: a tube's wall never meets itself in
    the dressing scenes, and it is the slowest part of a cloth step)."""
    mass = mat.density_kg_m2 * tube_area_m2(tube)
    return (
        f'<flexcomp name="{name}" type="direct" dim="2" radius="{mat.radius_m:.6g}" mass="{mass:.6g}" '
        f'rgba="{_f(mat.rgba)}" point="{_f(tube.vertices)}" element="{_f(tube.triangles)}">\n'
        f'  <elasticity young="{mat.young_pa:.6g}" poisson="{mat.poisson:.6g}" thickness="{mat.thickness_m:.6g}" '
        f'damping="{mat.damping:.6g}" elastic2d="both"/>\n'
        f'  <contact selfcollide="{selfcollide}" friction="{mat.friction:.6g} 0.005 0.0001" condim="3" '
        f'solref="0.01 1"/>\n'
        '  <edge equality="false"/>\n'
        "</flexcomp>"
    )


def gripper_mjcf(name: str, pos_m: np.ndarray | tuple[float, float, float], group: int = 3) -> str:
    """A mocap gripper body (for ``<worldbody>``) with a small non-colliding sphere in an undrawn geom group."""
    return (f'<body name="{name}" mocap="true" pos="{_f(pos_m)}"><geom type="sphere" size="0.012" contype="0" '
            f'conaffinity="0" group="{group}" rgba="0.2 0.2 0.2 1"/></body>')


def rim_welds(gripper: str, gripper_pos_m: np.ndarray, flex: str, tube: Tube, vertex_ids: np.ndarray,
              solref: str = "0.02 1") -> tuple[str, list[str]]:
    """``connect`` equalities (for ``<equality>``) holding tube vertices ``vertex_ids`` rigidly to ``gripper``,
    which must sit at ``gripper_pos_m`` with its initial orientation when the model is compiled.

    Returns:
        ``(xml, equality names)``; the names are ``{gripper}_{flex}_{vertex}``.
    """
    lines, names = [], []
    for vid in np.asarray(vertex_ids).tolist():
        eq = f"{gripper}_{flex}_{vid}"
        anchor = tube.vertices[vid] - np.asarray(gripper_pos_m, np.float64)
        lines.append(f'<connect name="{eq}" body1="{gripper}" body2="{flex}_{vid}" anchor="{_f(anchor)}" '
                     f'solref="{solref}" solimp="0.99 0.999 0.001"/>')
        names.append(eq)
    return "\n".join(lines), names


def equality_force(model: object, data: object, equality_ids: np.ndarray | list[int]) -> np.ndarray:
    """(3,) the summed constraint force of ``connect`` equalities ``equality_ids`` at the current step, newtons in
    world axes: what a force sensor in the gripper's wrist reads (after ``mj_step`` or ``mj_forward``).

    Each active ``connect`` contributes three rows of ``efc_force`` (its world x, y, z components)."""
    import mujoco

    ids = set(int(i) for i in equality_ids)
    n = int(data.nefc)  # type: ignore[attr-defined]
    kind = np.asarray(data.efc_type[:n])  # type: ignore[attr-defined]
    owner = np.asarray(data.efc_id[:n])  # type: ignore[attr-defined]
    force = np.asarray(data.efc_force[:n])  # type: ignore[attr-defined]
    rows = np.flatnonzero((kind == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)) & np.isin(owner, list(ids)))
    out = np.zeros(3)
    for start in range(0, len(rows) - len(rows) % 3, 3):
        out += force[rows[start:start + 3]]
    return out


# ------------------------------------------------------------------------------------------------- trousers
@dataclass(frozen=True)
class TrousersSpec:
    """Trousers: two leg tubes whose top rims, side by side, form the waistband.

    Attributes:
        leg: each leg tube's shape (top rim = waistband half, bottom rim = hem).
        rim_gap_m: distance between the two top rims at their closest.
        seam_solref: ``solref`` of the crotch seam's ``connect`` equalities (soft).
    """

    leg: TubeSpec = field(default_factory=TubeSpec)
    rim_gap_m: float = 0.03
    seam_solref: str = "0.05 1"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rim_gap_m) and self.rim_gap_m >= 0):
            raise ValueError(f"TrousersSpec.rim_gap_m must be >= 0, got {self.rim_gap_m!r}")

    @property
    def rim_offset_m(self) -> float:
        """How far each top rim's centre lies from the waistband's centre (along ``x``)."""
        return self.leg.radius_top_m + 0.5 * self.rim_gap_m


@dataclass
class Trousers:
    """Two leg tubes and their grippers.

    Attributes:
        spec: the trousers' shape.
        legs: ``{"left": Tube, "right": Tube}`` (left = ``+x``, the wearer's left when worn by the mannequin).
        flex_names: ``{side: flexcomp name}``.
        gripper_names: ``{side: mocap body name}``.
        gripper_pos_m: ``{side: (3,)}`` where each gripper starts (the centre of its top rim).
        weld_names: ``{side: [equality name per top-rim vertex]}``.
        seam_names: the crotch seam's equality names.
    """

    spec: TrousersSpec
    legs: dict[str, Tube]
    flex_names: dict[str, str]
    gripper_names: dict[str, str]
    gripper_pos_m: dict[str, np.ndarray]
    weld_names: dict[str, list[str]] = field(default_factory=dict)
    seam_names: list[str] = field(default_factory=list)


def make_trousers(spec: TrousersSpec, waist_centre_m: np.ndarray | tuple[float, float, float],
                  name: str = "trousers") -> Trousers:
    """Trousers hanging straight down (axis ``-z``) from a horizontal waistband centred at ``waist_centre_m``."""
    c = np.asarray(waist_centre_m, np.float64)
    legs, flex, grip, pos = {}, {}, {}, {}
    for side in SIDES:
        sx = 1.0 if side == "left" else -1.0
        origin = c + np.array([sx * spec.rim_offset_m, 0.0, 0.0])
        # Angle 0 points to the trousers' outside (away from the other leg), so vertex n/2 is the innermost.
        legs[side] = make_tube(spec.leg, origin, (0.0, 0.0, -1.0), ref=(sx, 0.0, 0.0))
        flex[side] = f"{name}_{side}"
        grip[side] = f"{name}_gripper_{side}"
        pos[side] = origin
    return Trousers(spec, legs, flex, grip, pos)


def trousers_mjcf(trousers: Trousers, mat: TubeMaterial) -> tuple[str, str]:
    """``(worldbody xml, equality xml)`` of the trousers: the two flexcomps and grippers, then the rim welds and
    the crotch seam (fills ``trousers.weld_names`` and ``trousers.seam_names``)."""
    body, eq = [], []
    for side in SIDES:
        tube = trousers.legs[side]
        body.append(tube_flexcomp(tube, mat, trousers.flex_names[side]))
        body.append(gripper_mjcf(trousers.gripper_names[side], trousers.gripper_pos_m[side]))
        xml, names = rim_welds(trousers.gripper_names[side], trousers.gripper_pos_m[side],
                               trousers.flex_names[side], tube, tube.top_rim)
        eq.append(xml)
        trousers.weld_names[side] = names
    left, right = trousers.legs["left"], trousers.legs["right"]
    inner = left.n_around // 2
    trousers.seam_names = []
    for ring in (1, 2):
        if ring >= left.n_rings:
            break
        a, b = left.vertex(ring, inner), right.vertex(ring, inner)
        seam = f"{trousers.flex_names['left']}_seam_{ring}"
        # connect's anchor is in body1's frame (the vertex body sits at its vertex): the seam holds the two inner
        # vertices at their rest distance (the rim gap) apart.
        gap = right.vertices[b] - left.vertices[a]
        eq.append(f'<connect name="{seam}" body1="{trousers.flex_names["left"]}_{a}" '
                  f'body2="{trousers.flex_names["right"]}_{b}" anchor="{_f(gap)}" '
                  f'solref="{trousers.spec.seam_solref}" solimp="0.9 0.95 0.001"/>')
        trousers.seam_names.append(seam)
    return "\n".join(body), "\n".join(eq)
