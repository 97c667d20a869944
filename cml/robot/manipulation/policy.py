"""The manipulation step of the stretching framework: landmark placement when landmarks are certain, stochastic
stretching otherwise, and the stop rule "every relevant landmark is at its template position".

:func:`decide` turns one :class:`~cml.robot.manipulation.analysis.Analysis` into a :class:`Decision`;
:func:`check_command` applies the policy's own limits (finite points, minimum and maximum pull) before the robot's
motion check (:meth:`cml.robot.interface.Workspace.check_pick_place`). Plain numpy.

Orderings (which misplaced certain landmark to place):

* ``paper``: the most certain one (smallest ``U_i``), as in the paper.
* ``gain`` (ours): the one whose placement leaves the smallest total error after the template is aligned again to
  the landmarks as they would be, so a placement that drags the alignment (and with it every other target) is
  avoided. Landmarks already within tolerance are never moved by either ordering.

Pair placement (ours, ``pair_placement``): the second gripper takes the certain landmark with the largest error to its
aligned target in the same motion (held in place when it is already there), so one placement does not drag the rest.

Stretching: ``random`` (paper) pulls a random contour vertex ``pull_m`` away from the garment's centre;
``directed`` (ours) pulls the contour vertex nearest to where the aligned template expects the uncertain landmarks.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from cml.data.tables import LANDMARK_NAMES, NUM_LANDMARKS
from cml.robot.interface import carry_path
from cml.robot.manipulation.analysis import Analysis
from cml.robot.manipulation.config import StretchConfig
from cml.robot.manipulation.templates import Template, align_template, fit_template

MODES: tuple[str, ...] = ("place", "stretch", "recentre", "success", "lost", "stuck")


class CommandRefused(ValueError):
    """A command failed the policy's own limits; nothing was sent to the robot."""


@dataclass(frozen=True)
class Decision:
    """What the policy decided from one analysis.

    Attributes:
        mode: ``place``, ``stretch``, ``recentre`` (drag the garment back into the workspace), ``success``
            (stop), ``lost`` (stop: no garment) or ``stuck`` (stop: no pull fits inside the workspace).
        pick_xyz: (3,) metres, or ``None`` when stopping.
        place_xyz: (3,) metres, or ``None``.
        landmark: the landmark placed, -1 otherwise.
        reason: why, in words.
        aligned_m: (8, 2) the template aligned to the certain landmarks (NaN when it could not be).
        errors_m: (8,) believed distance of each certain relevant landmark from its aligned target (NaN others).
        score_m: the policy's progress score: mean over relevant landmarks of the error (capped at ``pull_m``),
            ``pull_m`` for an uncertain one; NaN without a template.
        partner: with ``pair_placement``, the landmark the second gripper takes along (-1: one hand).
        partner_pick_xyz: (3,) where the second gripper grasps, or ``None``.
        partner_place_xyz: (3,) where it lays the partner down, or ``None``.
        partner_lift_m: the partner's carry height (0: held and slid over the table to its target).
        fitted: (8,) bool, the landmarks the template was aligned to (``None`` when it was not aligned); with
            ``sticky_alignment`` the next step prefers the same set on a tie.
    """

    mode: str
    pick_xyz: np.ndarray | None
    place_xyz: np.ndarray | None
    landmark: int
    reason: str
    aligned_m: np.ndarray
    errors_m: np.ndarray
    score_m: float
    partner: int = -1
    partner_pick_xyz: np.ndarray | None = None
    partner_place_xyz: np.ndarray | None = None
    partner_lift_m: float = 0.0
    fitted: np.ndarray | None = None


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    return np.array([float(xy[0]), float(xy[1]), z])


def placement_lift(distance_m: float, config: StretchConfig, max_lift_m: float) -> float:
    """The carry height of a landmark placement ``distance_m`` long: ``max(lift_m, lift_per_m * distance)``, at
    most ``max_lift_m`` (the workspace's)."""
    return min(max(config.lift_m, config.lift_per_m * distance_m), max_lift_m)


def _inner_box(bounds_xy_m: tuple[np.ndarray, np.ndarray], config: StretchConfig) -> tuple[np.ndarray, np.ndarray]:
    """The workspace's (x, y) box less ``edge_margin_m`` on every side: where pulls may start and end."""
    return bounds_xy_m[0] + config.edge_margin_m, bounds_xy_m[1] - config.edge_margin_m


def _inside(points_xy: np.ndarray, bounds_xy_m: tuple[np.ndarray, np.ndarray], config: StretchConfig) -> np.ndarray:
    """(N,) whether each (x, y) point lies in :func:`_inner_box` (False for a NaN point)."""
    lo, hi = _inner_box(bounds_xy_m, config)
    return np.all((points_xy >= lo) & (points_xy <= hi), axis=1)


def _partner(
    xy: np.ndarray,
    aligned: np.ndarray,
    errors: np.ndarray,
    use: np.ndarray,
    i: int,
    pick_xy: np.ndarray,
    place_xy: np.ndarray,
    config: StretchConfig,
    bounds_xy_m: tuple[np.ndarray, np.ndarray] | None,
    max_lift_m: float,
) -> tuple[int, np.ndarray, np.ndarray, float] | None:
    """The second hand of a pair placement: the certain relevant landmark other than ``i`` with the largest
    believed error (with ``pair_hold_nearest``, when none needs placing, the nearest to ``i``) whose point and target
    lie inside the workspace, at least ``pair_min_distance_m`` from ``i``, and whose planned carry keeps that
    distance from ``i``'s at every waypoint; ``(j, pick, place, lift)`` or ``None``."""
    candidates = use.copy()
    candidates[i] = False
    candidates &= np.all(np.isfinite(aligned), axis=1)
    candidates &= np.linalg.norm(xy - xy[i], axis=1) > config.pair_min_distance_m
    if bounds_xy_m is not None:
        candidates &= _inside(xy, bounds_xy_m, config) & _inside(aligned, bounds_xy_m, config)
    if not candidates.any():
        return None
    j = int(np.flatnonzero(candidates)[np.argmax(errors[candidates])])
    if config.pair_hold_nearest and not errors[j] > config.place_tolerance_m:
        # Every other landmark is in place: hold the one the pull would drag most, the nearest.
        j = int(np.flatnonzero(candidates)[np.argmin(np.linalg.norm(xy[candidates] - xy[i], axis=1))])
    place_j = aligned[j]
    dist = float(np.linalg.norm(place_j - xy[j]))
    if dist > config.max_pull_m:
        place_j = xy[j] + (place_j - xy[j]) * (config.max_pull_m / dist)
        dist = config.max_pull_m
    lift_j = placement_lift(dist, config, max_lift_m) if errors[j] > config.place_tolerance_m else 0.0
    pull = place_xy - pick_xy
    if config.pair_anchor_deg > 0 and lift_j > 0 and _angle_deg(pull, place_j - xy[j]) <= config.pair_anchor_deg:
        # Both hands pulling the same way slide the garment as a whole (a short flap's two corners): hold the
        # landmark farthest behind the pull still instead, so the pull stretches the cloth between the hands.
        behind = (xy - pick_xy) @ (pull / np.linalg.norm(pull))
        anchors = np.flatnonzero(candidates & (behind < 0))
        if anchors.size:
            j = int(anchors[np.argmin(behind[anchors])])
            place_j, lift_j = xy[j], 0.0
    z = config.plane_z_m
    arc = config.place_motion == "arc"
    lift_i = placement_lift(float(np.linalg.norm(place_xy - pick_xy)), config, max_lift_m)
    path_i = carry_path(_xyz(pick_xy, z), _xyz(place_xy, z), lift_i, arc)
    path_j = carry_path(_xyz(xy[j], z), _xyz(place_j, z), lift_j, arc)
    if np.linalg.norm(path_i - path_j, axis=1).min() < config.pair_min_distance_m:
        return None
    return j, _xyz(xy[j], z), _xyz(place_j, z), lift_j


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between two 2-D vectors, degrees (180 when one is zero)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0:
        return 180.0
    return float(np.degrees(np.arccos(np.clip(float(a @ b) / (na * nb), -1.0, 1.0))))


def _total_error(template: Template, xy: np.ndarray, use: np.ndarray, robust: bool, inlier_m: float) -> float:
    aligned = align_template(template, xy, use, robust, inlier_m)
    return float(np.linalg.norm(xy[use] - aligned[use], axis=1).sum())


def choose_landmark(
    template: Template,
    analysis: Analysis,
    use: np.ndarray,
    aligned: np.ndarray,
    candidates: np.ndarray,
    ordering: str,
    robust: bool = False,
    inlier_m: float = 0.03,
) -> int:
    """The landmark to place among ``candidates`` (8,) bool (see the module docstring for the orderings)."""
    idx = np.flatnonzero(candidates)
    if ordering == "paper":
        return int(idx[np.argmin(analysis.uncertainty_m2[idx])])
    totals = []
    for i in idx:
        moved = analysis.landmarks_xy_m.copy()
        moved[i] = aligned[i]
        totals.append(_total_error(template, moved, use, robust, inlier_m))
    return int(idx[int(np.argmin(totals))])


class _NoRoom(Exception):
    """No pull fits inside the workspace (the decision becomes ``stuck``)."""


def _clip_pull(
    start: np.ndarray, end: np.ndarray, bounds_xy_m: tuple[np.ndarray, np.ndarray] | None, margin_m: float
) -> tuple[np.ndarray, str]:
    """``end`` moved back along the pull so that it stays ``margin_m`` inside the workspace box (if it can)."""
    if bounds_xy_m is None:
        return end, ""
    lo, hi = bounds_xy_m[0] + margin_m, bounds_xy_m[1] - margin_m
    if np.all(end >= lo) and np.all(end <= hi):
        return end, ""
    d = end - start
    scale = 1.0
    for k in range(2):
        if end[k] > hi[k] and d[k] > 0:
            scale = min(scale, max(0.0, (hi[k] - start[k]) / d[k]))
        if end[k] < lo[k] and d[k] < 0:
            scale = min(scale, max(0.0, (lo[k] - start[k]) / d[k]))
    return start + scale * d, f" (kept inside the workspace: {scale:.2f} of the pull)"


def _stretch(
    analysis: Analysis,
    config: StretchConfig,
    rng: np.random.Generator,
    expected_m: np.ndarray,
    reason: str,
    bounds_xy_m: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray, str]:
    centre = analysis.centre_xy_m
    contour = analysis.contour_xy_m()
    # grasp a little inside the outline (the outline's pixels lie between the cloth's edge vertices) ...
    inward = centre - contour
    contour = contour + config.grasp_inset_m * inward / np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-9)
    if bounds_xy_m is not None:  # ... and only where the gripper may go
        contour = contour[_inside(contour, bounds_xy_m, config)]
    if len(contour) == 0:
        raise _NoRoom(f"no part of the outline lies inside the workspace ({reason})")
    z = config.plane_z_m
    if config.stretch == "directed" and len(expected_m):
        # Uncertain landmarks lie under a fold: drag the garment's far side away from where the template expects
        # them, so that the layer on top slides off a tucked flap held by the table (in the simulator's stiff cloth
        # the stack mostly slides as a whole instead: docs/stretching.md).
        away = centre - np.nanmean(expected_m, axis=0)
        norm = float(np.linalg.norm(away))
        if norm > 1e-6:
            u = away / norm
            along = (contour - centre) @ u
            across = np.abs((contour - centre) @ np.array([-u[1], u[0]]))
            far = along >= np.quantile(along, 0.9)
            i = int(np.flatnonzero(far)[np.argmin(across[far])])
            end, note = _clip_pull(contour[i], contour[i] + config.pull_m * u, bounds_xy_m, config.edge_margin_m)
            if np.linalg.norm(end - contour[i]) >= max(config.min_pull_m, config.directed_min_share * config.pull_m):
                return _xyz(contour[i], z), _xyz(end, z), f"directed stretching{note}: {reason}"
            reason += "; no room for a directed pull"
    for i in rng.permutation(len(contour))[:50]:
        v = contour[i]
        away = v - centre
        norm = float(np.linalg.norm(away))
        direction = away / norm if norm > 1e-9 else np.array([0.0, -1.0])
        end, note = _clip_pull(v, v + config.pull_m * direction, bounds_xy_m, config.edge_margin_m)
        if np.linalg.norm(end - v) >= config.min_pull_m:
            return _xyz(v, z), _xyz(end, z), f"random stretching{note}: {reason}"
    raise _NoRoom(f"no contour vertex can be pulled {config.min_pull_m} m outward inside the workspace ({reason})")


def _blocked(aligned: np.ndarray, misplaced: np.ndarray, bounds_xy_m: tuple[np.ndarray, np.ndarray],
             config: StretchConfig) -> bool:
    """Whether some ``misplaced`` (8,) landmark's aligned target lies outside the workspace less the margin."""
    return not bool(np.all(_inside(aligned[misplaced], bounds_xy_m, config)))


def _recentre(
    analysis: Analysis,
    config: StretchConfig,
    targets_m: np.ndarray,
    bounds_xy_m: tuple[np.ndarray, np.ndarray],
    errors: np.ndarray,
    score: float,
) -> Decision | None:
    """When the aligned template reaches outside the workspace (less the margin), drag the garment by the cloth point
    nearest its centre so that the template's box is centred in the workspace (a garment that drifted to the edge
    cannot be laid out there); ``None`` when it fits."""
    lo, hi = _inner_box(bounds_xy_m, config)
    t_lo, t_hi = targets_m.min(axis=0), targets_m.max(axis=0)
    if np.all(t_lo >= lo) and np.all(t_hi <= hi):
        return None
    shift = 0.5 * (lo + hi) - 0.5 * (t_lo + t_hi)
    dist = float(np.linalg.norm(shift))
    if dist < config.min_pull_m:
        return None
    if dist > config.max_pull_m:
        shift *= config.max_pull_m / dist
    ys, xs = np.nonzero(analysis.mask)
    cloth = analysis.view.to_table_m(np.stack([xs, ys], axis=1).astype(np.float64))[:, :2]
    pick = cloth[int(np.argmin(np.linalg.norm(cloth - analysis.centre_xy_m, axis=1)))]
    place, _ = _clip_pull(pick, pick + shift, bounds_xy_m, config.edge_margin_m)
    if float(np.linalg.norm(place - pick)) < config.min_pull_m:
        return None
    z = config.plane_z_m
    reason = f"recentre: the template reaches outside the workspace; drag {np.linalg.norm(place - pick):.3f} m"
    return Decision("recentre", _xyz(pick, z), _xyz(place, z), -1, reason, np.full((NUM_LANDMARKS, 2), np.nan),
                    errors, score)  # fmt: skip


def _decide(
    analysis: Analysis,
    templates: Mapping[str, Template],
    config: StretchConfig,
    rng: np.random.Generator,
    bounds_xy_m: tuple[np.ndarray, np.ndarray] | None,
    skip: frozenset[int],
    max_lift_m: float,
    prefer_fitted: np.ndarray | None,
) -> Decision:
    nan8 = np.full(NUM_LANDMARKS, np.nan)
    nan82 = np.full((NUM_LANDMARKS, 2), np.nan)
    if analysis.lost or analysis.area_m2 < config.min_area_m2:
        return Decision("lost", None, None, -1, f"garment lost (area {analysis.area_m2:.4f} m²)", nan82, nan8, np.nan)
    template = templates.get(analysis.category) if analysis.category_certain else None
    if template is None:
        why = (f"category {analysis.category} uncertain (p={analysis.category_prob:.2f})"
               if not analysis.category_certain else f"no template for category {analysis.category}")  # fmt: skip
        pick, place, reason = _stretch(analysis, config, rng, np.zeros((0, 2)), why, bounds_xy_m)
        return Decision("stretch", pick, place, -1, reason, nan82, nan8, np.nan)
    rel = template.relevant
    use = rel & analysis.certain
    cap = config.pull_m
    if use.sum() < 2:
        score = float(np.mean(np.full(int(rel.sum()), cap)))
        pick, place, reason = _stretch(analysis, config, rng, np.zeros((0, 2)), f"{int(use.sum())} certain landmarks",
                                       bounds_xy_m)
        return Decision("stretch", pick, place, -1, reason, nan82, nan8, score)
    aligned, fitted = fit_template(template, analysis.landmarks_xy_m, use, config.robust_alignment,
                                   config.tolerance_m, prefer_fitted if config.sticky_alignment else None)
    decision = _act(analysis, template, config, rng, bounds_xy_m, skip, max_lift_m, use, aligned)
    return replace(decision, fitted=fitted)


def _settled(
    analysis: Analysis, template: Template, config: StretchConfig, use: np.ndarray, misplaced: np.ndarray,
    skip: frozenset[int],
) -> bool:  # fmt: skip
    """``settle_within_tolerance``: every relevant landmark certain, the ``misplaced`` ones all in ``skip``, and
    under the plain least-squares fit every relevant landmark within ``tolerance_m`` by its standard deviation."""
    rel = template.relevant
    if (rel & ~use).any() or not misplaced.any() or not set(np.flatnonzero(misplaced).tolist()) <= skip:
        return False
    plain, _ = fit_template(template, analysis.landmarks_xy_m, use)
    err = np.linalg.norm(analysis.landmarks_xy_m[rel] - plain[rel], axis=1)
    sd = np.sqrt(np.nan_to_num(analysis.uncertainty_m2[rel], nan=np.inf))
    return bool(np.all(err + sd <= config.tolerance_m))


def _act(
    analysis: Analysis,
    template: Template,
    config: StretchConfig,
    rng: np.random.Generator,
    bounds_xy_m: tuple[np.ndarray, np.ndarray] | None,
    skip: frozenset[int],
    max_lift_m: float,
    use: np.ndarray,
    aligned: np.ndarray,
) -> Decision:
    """The decision once the template is aligned to the certain landmarks ``use``."""
    nan8 = np.full(NUM_LANDMARKS, np.nan)
    rel = template.relevant
    cap = config.pull_m
    xy = analysis.landmarks_xy_m
    errors = nan8.copy()
    errors[use] = np.linalg.norm(xy[use] - aligned[use], axis=1)
    score = float(np.mean(np.where(use, np.minimum(np.nan_to_num(errors, nan=cap), cap), cap)[rel]))
    misplaced = use & (errors > config.place_tolerance_m)
    if config.settle_within_tolerance and _settled(analysis, template, config, use, misplaced, skip):
        reason = "every landmark within tolerance; the ones beyond the placement tolerance do not move by placement"
        return Decision("success", None, None, -1, reason, aligned, errors, score)
    needed = misplaced | (rel & ~use) if config.recentre_counts_hidden else misplaced
    if config.recentre and bounds_xy_m is not None and (not config.recentre_blocked_only
                                                         or _blocked(aligned, needed, bounds_xy_m, config)):
        recentre = _recentre(analysis, config, aligned[rel], bounds_xy_m, errors, score)
        if recentre is not None:
            return recentre
    placeable = misplaced.copy()
    placeable[list(skip)] = False
    if bounds_xy_m is not None:  # a landmark seen beyond the workspace's edge cannot be picked
        placeable &= _inside(xy, bounds_xy_m, config)
    if not placeable.any():
        unsure = rel & ~use
        if not unsure.any() and not misplaced.any():
            return Decision("success", None, None, -1, "every landmark at its template position", aligned, errors,
                            score)  # fmt: skip
        names = ", ".join(LANDMARK_NAMES[k] for k in np.flatnonzero(unsure | misplaced))
        why = f"uncertain or not movable by placement: {names}"
        pick, place, reason = _stretch(analysis, config, rng, aligned[unsure | misplaced], why, bounds_xy_m)
        return Decision("stretch", pick, place, -1, reason, aligned, errors, score)
    i = choose_landmark(template, analysis, use, aligned, placeable, config.ordering, config.robust_alignment,
                        config.tolerance_m)
    pick_xy, place_xy = xy[i], aligned[i]
    dist = float(np.linalg.norm(place_xy - pick_xy))
    note = ""
    if dist > config.max_pull_m:
        place_xy = pick_xy + (place_xy - pick_xy) * (config.max_pull_m / dist)
        note = f" (shortened from {dist:.3f} m)"
    place_xy, inside = _clip_pull(pick_xy, place_xy, bounds_xy_m, config.edge_margin_m)
    note += inside
    if float(np.linalg.norm(place_xy - pick_xy)) < config.min_pull_m:
        why = f"{LANDMARK_NAMES[i]}'s target lies outside the workspace"
        pick, place, reason = _stretch(analysis, config, rng, aligned[i : i + 1], why, bounds_xy_m)
        return Decision("stretch", pick, place, -1, reason, aligned, errors, score)
    reason = f"place {LANDMARK_NAMES[i]} ({config.ordering}): error {errors[i]:.3f} m{note}"
    z = config.plane_z_m
    pair = (_partner(xy, aligned, errors, use, i, pick_xy, place_xy, config, bounds_xy_m, max_lift_m)
            if config.pair_placement else None)  # fmt: skip
    if pair is None:
        return Decision("place", _xyz(pick_xy, z), _xyz(place_xy, z), i, reason, aligned, errors, score)
    j, pick_j, place_j, lift_j = pair
    held = "takes" if lift_j > 0 else "holds"
    reason += f"; the other hand {held} {LANDMARK_NAMES[j]} (error {errors[j]:.3f} m)"
    return Decision("place", _xyz(pick_xy, z), _xyz(place_xy, z), i, reason, aligned, errors, score, j, pick_j,
                    place_j, lift_j)  # fmt: skip


def decide(
    analysis: Analysis,
    templates: Mapping[str, Template],
    config: StretchConfig,
    rng: np.random.Generator,
    bounds_xy_m: tuple[np.ndarray, np.ndarray] | None = None,
    skip: frozenset[int] = frozenset(),
    max_lift_m: float = 0.5,
    prefer_fitted: np.ndarray | None = None,
) -> Decision:
    """One manipulation decision (see the module docstring).

    Args:
        analysis: this step's analysis.
        templates: category name -> template.
        config: the policy's settings.
        rng: the stochastic stretching's random stream.
        bounds_xy_m: the workspace box ``(lo (2,), hi (2,))`` in table metres: pulls are shortened to end
            ``edge_margin_m`` inside it (the motion check still refuses anything outside).
        skip: landmarks not to place now (with ``skip_failed_placements``: those whose last placement did not
            move them); they are treated like uncertain ones.
        max_lift_m: the highest carry the robot allows (its workspace's ``max_lift_m``).
        prefer_fitted: the last step's :attr:`Decision.fitted`, preferred on an alignment tie with
            ``sticky_alignment``.

    Returns:
        The decision; mode ``stuck`` when no pull fits inside the workspace.
    """
    try:
        return _decide(analysis, templates, config, rng, bounds_xy_m, skip, max_lift_m, prefer_fitted)
    except _NoRoom as e:
        nan8 = np.full(NUM_LANDMARKS, np.nan)
        return Decision("stuck", None, None, -1, str(e), np.full((NUM_LANDMARKS, 2), np.nan), nan8, np.nan)


def _finite_points(what: str, pick_xyz: object, place_xyz: object) -> tuple[np.ndarray, np.ndarray]:
    pick = np.asarray(pick_xyz, np.float64)
    place = np.asarray(place_xyz, np.float64)
    if pick.shape != (3,) or place.shape != (3,) or not (np.all(np.isfinite(pick)) and np.all(np.isfinite(place))):
        raise CommandRefused(f"{what}pick {pick.tolist()} / place {place.tolist()} must be 3 finite numbers each")
    return pick, place


def check_command(decision: Decision, config: StretchConfig) -> tuple[np.ndarray, np.ndarray]:
    """The policy's own limits on a ``place`` or ``stretch`` decision: finite points and a pull in
    ``[min_pull_m, max_pull_m]``; for a pair placement also the partner's finite points, a pull of at most
    ``max_pull_m`` (a held partner moves little or not at all) and a finite lift of at least 0.

    Returns:
        ``(pick (3,), place (3,))``.

    Raises:
        CommandRefused: naming the limit.
    """
    if decision.mode not in ("place", "stretch", "recentre") or decision.pick_xyz is None or decision.place_xyz is None:
        raise CommandRefused(f"decision {decision.mode!r} is not a motion command")
    pick, place = _finite_points("", decision.pick_xyz, decision.place_xyz)
    pull = float(np.linalg.norm(place[:2] - pick[:2]))
    if pull < config.min_pull_m - 1e-12 or pull > config.max_pull_m + 1e-9:
        raise CommandRefused(f"pull {pull:.3f} m outside [{config.min_pull_m}, {config.max_pull_m}] m")
    if decision.partner >= 0:
        if decision.partner_pick_xyz is None or decision.partner_place_xyz is None:
            raise CommandRefused(f"pair placement with {LANDMARK_NAMES[decision.partner]} has no partner points")
        pj, qj = _finite_points("partner ", decision.partner_pick_xyz, decision.partner_place_xyz)
        pull_j = float(np.linalg.norm(qj[:2] - pj[:2]))
        if pull_j > config.max_pull_m + 1e-9:
            raise CommandRefused(f"partner pull {pull_j:.3f} m longer than {config.max_pull_m} m")
        if not np.isfinite(decision.partner_lift_m) or decision.partner_lift_m < 0:
            raise CommandRefused(f"partner lift {decision.partner_lift_m} m must be finite and >= 0")
    return pick, place
