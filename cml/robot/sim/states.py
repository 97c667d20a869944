"""Named initial states and analytic (physics-free) folds of a flat garment mesh.

A fold along a line reflects every vertex on the moving side of the line into the other side, i.e. rotates
that flap by 180 degrees about the line, and stacks it one layer thickness above everything (``under=False``)
or below everything (``under=True``, the rest is lifted). Folds compose: the second fold flips the already
folded stack.

The named folded states tuck the flap **under** the garment, so the landmarks on the flap are hidden from a
camera above; this is what the stretching policy has to undo. What each state folds, per garment family:

=================  ====================================  ===============================  =================
state              upper body (tee, long-sleeve, tank)   lower body (shorts, trousers,    towel
                                                          skirt)
=================  ====================================  ===============================  =================
folded_hem         bottom 30 % under                     bottom 30 % under (leg ends)     bottom 30 % under
folded_collar      top 25 % under                        top 25 % under (waistband)       top 25 % under
folded_sleeves     both sleeves under, at the torso      both outer quarters under        both outer
                   sides                                                                  quarters under
folded_waist       bottom half under, at mid height      bottom half under                bottom half under
folded_legs        left half under the right (lengthwise) bottom 45 % under (legs up)     left half under
=================  ====================================  ===============================  =================

``crumbled`` and ``hanging`` need physics (see :class:`cml.robot.sim.world.GarmentWorld`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cml.robot.sim.garments import CATEGORY_TYPE_LOWER, CATEGORY_TYPE_UPPER, Garment

GEOMETRIC_STATES: tuple[str, ...] = (
    "flat", "folded_hem", "folded_collar", "folded_sleeves", "folded_waist", "folded_legs",
)  # fmt: skip
PHYSICAL_STATES: tuple[str, ...] = ("crumbled", "hanging")
INITIAL_STATES: tuple[str, ...] = GEOMETRIC_STATES + PHYSICAL_STATES

#: Default separation between stacked layers of a geometric fold, metres (> 2 x the flex collision radius).
LAYER_M = 0.005


@dataclass(frozen=True)
class Fold:
    """A straight fold line in the table plane.

    Attributes:
        point_m: (x, y) of a point on the line, metres.
        normal: (x, y) unit vector pointing to the side that moves.
        under: tuck the flap under the garment (True) or lay it on top (False).
    """

    point_m: tuple[float, float]
    normal: tuple[float, float]
    under: bool = True


def fold_vertices(
    vertices: np.ndarray, fold: Fold, layer_m: float = LAYER_M, local_top_m: float | None = None
) -> np.ndarray:
    """Apply one fold.

    The flap is wrapped around a half cylinder of radius ``layer_m / 2`` at the fold line (arc length is kept,
    so triangles across the line are not crushed) and lies flat, mirrored, one ``layer_m`` above (or below)
    the rest beyond it.

    Args:
        vertices: (N, 3) metres.
        fold: the fold line and direction.
        layer_m: stacking distance between layers (the fold's diameter).
        local_top_m: for a flap laid over (``under=False``): lay it one ``layer_m`` above the highest cloth
            within this distance of where it lands (its mirror image across the line), not above the highest
            point of the whole garment. A second fold over a settled first one then starts one fold diameter
            above the cloth it lands on, instead of above the first fold's round elsewhere (about 10 cm up for a
            long sleeve's folded sleeves: falling that far, part of it went through the body).

    Returns:
        (N, 3) new positions; the lowest point keeps its height.
    """
    v = np.array(vertices, np.float64, copy=True)
    n = np.asarray(fold.normal, np.float64)
    n = n / np.linalg.norm(n)
    s = (v[:, :2] - np.asarray(fold.point_m)) @ n
    moving = s > 0
    if not np.any(moving):
        return v
    r = 0.5 * layer_m
    z_lo, z_hi = float(v[:, 2].min()), float(v[:, 2].max())
    if local_top_m is not None and not fold.under and not np.all(moving):
        landing = v[moving, :2] - 2.0 * s[moving, None] * n
        rest = v[~moving]
        near = np.zeros(len(rest), bool)
        for chunk in np.array_split(np.arange(len(landing)), max(1, len(landing) // 256)):
            d = np.linalg.norm(landing[chunk, None] - rest[None, :, :2], axis=2)
            near |= (d <= local_top_m).any(axis=0)
        if near.any():
            z_hi = float(rest[near, 2].max())
    plane = z_lo - r if fold.under else z_hi + r
    sm = s[moving]
    phi = np.minimum(sm / r, np.pi)
    along = np.where(sm <= np.pi * r, r * np.sin(phi), -(sm - np.pi * r))  # new signed distance from the line
    v[moving, :2] += (along - sm)[:, None] * n
    zm = v[moving, 2]
    v[moving, 2] = zm + (2.0 * plane - 2.0 * zm) * 0.5 * (1.0 - np.cos(phi))
    v[:, 2] += z_lo - v[:, 2].min()
    return v


def state_folds(garment: Garment, state: str) -> list[Fold]:
    """The folds that make a named geometric state from the flat garment (empty for ``flat``).

    Raises:
        ValueError: for an unknown state or one that needs physics.
    """
    if state in PHYSICAL_STATES:
        raise ValueError(f"state {state!r} needs physics: use GarmentWorld.reset({state!r})")
    if state not in GEOMETRIC_STATES:
        raise ValueError(f"unknown state {state!r}; known: {', '.join(INITIAL_STATES)}")
    xy = garment.vertices[:, :2]
    (x_lo, y_lo), (x_hi, y_hi) = xy.min(0), xy.max(0)
    length = y_hi - y_lo
    family = garment.category_type
    if state == "flat":
        return []
    if state == "folded_hem":
        return [Fold((0.0, y_lo + 0.30 * length), (0.0, -1.0))]
    if state == "folded_collar":
        return [Fold((0.0, y_hi - 0.25 * length), (0.0, 1.0))]
    if state == "folded_waist":
        return [Fold((0.0, 0.5 * (y_lo + y_hi)), (0.0, -1.0))]
    if state == "folded_sleeves":
        if family == CATEGORY_TYPE_UPPER:
            half = 0.5 * garment.params.width_m
        else:
            half = 0.25 * (x_hi - x_lo)
        return [Fold((-half, 0.0), (-1.0, 0.0)), Fold((half, 0.0), (1.0, 0.0))]
    # folded_legs
    if family == CATEGORY_TYPE_LOWER:
        return [Fold((0.0, y_lo + 0.45 * length), (0.0, -1.0))]
    return [Fold((0.5 * (x_lo + x_hi), 0.0), (-1.0, 0.0))]


def jitter_fold(fold: Fold, rng: np.random.Generator, offset_m: float = 0.03, angle_rad: float = 0.15) -> Fold:
    """A fold with its line shifted by up to ``offset_m`` and turned by up to ``angle_rad`` (uniform)."""
    n = np.asarray(fold.normal, np.float64)
    a = rng.uniform(-angle_rad, angle_rad)
    c, s = np.cos(a), np.sin(a)
    n2 = np.array([c * n[0] - s * n[1], s * n[0] + c * n[1]])
    p = np.asarray(fold.point_m) + rng.uniform(-offset_m, offset_m) * n
    return Fold((float(p[0]), float(p[1])), (float(n2[0]), float(n2[1])), fold.under)


def random_folds(garment: Garment, rng: np.random.Generator, count: int) -> list[Fold]:
    """``count`` folds along random lines through the garment's inner area, random direction and side."""
    xy = garment.vertices[:, :2]
    lo, hi = xy.min(0), xy.max(0)
    out = []
    for _ in range(count):
        p = lo + (hi - lo) * rng.uniform(0.25, 0.75, size=2)
        a = rng.uniform(0.0, 2.0 * np.pi)
        out.append(Fold((float(p[0]), float(p[1])), (float(np.cos(a)), float(np.sin(a))), bool(rng.random() < 0.5)))
    return out


def apply_folds(vertices: np.ndarray, folds: list[Fold], layer_m: float = LAYER_M) -> np.ndarray:
    """Apply folds in order; (N, 3) in, (N, 3) out."""
    v = np.asarray(vertices, np.float64)
    for f in folds:
        v = fold_vertices(v, f, layer_m)
    return v


def geometric_state(
    garment: Garment, state: str, rng: np.random.Generator | None = None, layer_m: float = LAYER_M
) -> np.ndarray:
    """Vertex positions of a named geometric state, optionally with the fold lines jittered by ``rng``.

    Returns:
        (N, 3) metres, lowest point at ``z = 0``.
    """
    folds = state_folds(garment, state)
    if rng is not None:
        folds = [jitter_fold(f, rng) for f in folds]
    return apply_folds(garment.vertices, folds, layer_m)
