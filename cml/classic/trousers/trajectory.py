"""The waistband's trajectory, fitted to the fitted legs.

The basic trajectory of a standard leg moves each rim's centre (the rim's normal along the leg) from under the foot
up the foot and the shin, round the knee and along the thigh. It is fitted to the subject through
:attr:`~cml.classic.trousers.config.TrajectoryConfig.anchors` anchor points spaced regularly along the leg's point
cloud from the kneecap to the toe: at each anchor the rim is centred on the leg's cross-section, which below the
ankle spans from behind the heel to in front of the visible foot, keeping ``heel_clearance_m`` of room at both ends
where the rim is wide enough. Round the knee the rim first stays under the thigh, then tilts half-way
(``knee_clearance_m`` in front of the joint, room for the kneecap), then follows the thigh.

Four segments, one per success phase: (1) both rims from under the feet to below the knees, (2) both round the
knees onto the thighs, (3) the left rim further up its thigh, (4) the right rim. The two rims never come closer than
the waistband allows (their centres at least ``2 r + gap`` apart across).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cml.classic.trousers.config import TrajectoryConfig
from cml.classic.trousers.legs import LegModel

SIDES = ("left", "right")
#: Phase 2 ends this far along the (estimated) thigh (share of its length); phases 3 and 4 end at the second
#: value, a margin past 0.6 of the thigh, where the simulator counts a side as pulled up: the thigh is estimated
#: from the shin by a fixed proportion (it points at the camera) and the first run's plan, stopping at 0.6 of the
#: estimate, fell short of the true 0.6 on 15 of 90 trials.
THIGH_STOPS = (0.35, 0.7)


@dataclass
class Waypoint:
    """Where a rim goes: its centre (3,) and its normal (3,) (the direction up the leg)."""

    centre: np.ndarray
    normal: np.ndarray


@dataclass
class Segment:
    """One phase's motion: for each step, the waypoints of the rims that move (``{side: Waypoint}``)."""

    phase: int
    steps: list[dict[str, Waypoint]] = field(default_factory=list)


@dataclass
class Plan:
    """The four segments and the anchor points they were fitted through (``{side: (anchors, 3)}``)."""

    segments: list[Segment]
    anchors: dict[str, np.ndarray]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(1e-12, float(np.linalg.norm(v)))


def _leg_path(leg: LegModel, rim_radius_m: float, cfg: TrajectoryConfig) -> tuple[list[Waypoint], np.ndarray]:
    """The phase-1 waypoints of one leg (from under the foot to under the knee) and its anchors."""
    down = leg.shin_dir
    fwd = _unit(leg.toe - leg.ankle - ((leg.toe - leg.ankle) @ down) * down)  # across the shin, towards the toes
    side = _unit(np.cross(down, fwd))
    rel = leg.points - leg.knee
    t_pts = rel @ down
    t_toe = float((leg.toe - leg.knee) @ down)
    t_ankle = float((leg.ankle - leg.knee) @ down)
    heel_f = float((leg.heel - leg.knee) @ fwd)
    anchors, path = [], []
    ts = np.linspace(0.0, t_toe, cfg.anchors)
    half = 0.5 * (ts[1] - ts[0]) if cfg.anchors > 1 else 0.05
    for t in ts[::-1]:  # from the toe up to the kneecap
        near = np.abs(t_pts - t) <= half
        lateral = float(np.median(rel[near] @ side)) if near.sum() >= 3 else 0.0
        if t <= t_ankle or near.sum() < 3:
            f = 0.0  # on the shin's axis
        else:
            front = float(np.max(rel[near] @ fwd))
            back = min(heel_f, 0.0)
            f = 0.5 * (front + back)
            # Keep the clearance at the heel and at the front where the rim is wide enough for both.
            lo, hi = front + cfg.heel_clearance_m - rim_radius_m, back - cfg.heel_clearance_m + rim_radius_m
            if lo <= hi:
                f = float(np.clip(f, lo, hi))
        centre = leg.knee + t * down + f * fwd + lateral * side
        anchors.append(centre)
        path.append(Waypoint(centre, -down))
    start = path[0].centre + (cfg.below_foot_m + float(leg.toe @ -down - path[0].centre @ -down)) * down
    path.insert(0, Waypoint(start, -down))
    return path, np.array(anchors)


def plan_trajectory(legs: dict[str, LegModel], rim_radius_m: float, rim_gap_m: float,
                    config: TrajectoryConfig | None = None) -> Plan:
    """The four segments for both legs (see the module docstring).

    Args:
        legs: ``{"left": LegModel, "right": LegModel}`` from :func:`~cml.classic.trousers.legs.fit_legs`.
        rim_radius_m: the waistband rims' radius.
        rim_gap_m: the closest the two rims may come.
        config: anchors, clearances.
    """
    cfg = config or TrajectoryConfig()
    paths, anchors = {}, {}
    for s in SIDES:
        paths[s], anchors[s] = _leg_path(legs[s], rim_radius_m, cfg)
    # Push the rims apart across where the legs are closer than the waistband allows.
    n = min(len(paths["left"]), len(paths["right"]))
    need = 2 * rim_radius_m + rim_gap_m
    for i in range(n):
        a, b = paths["left"][i].centre, paths["right"][i].centre
        dx = float(a[0] - b[0])
        if dx < need:
            push = 0.5 * (need - dx)
            a[0] += push
            b[0] -= push
    seg1 = Segment(1, [{s: paths[s][i] for s in SIDES} for i in range(n)])
    seg2 = Segment(2)
    knee_wps: dict[str, list[Waypoint]] = {}
    for s in SIDES:
        leg = legs[s]
        up = -leg.shin_dir
        thigh_len = cfg.thigh_per_shin * leg.shin_length_m
        shift = paths[s][-1].centre - (leg.knee + ((paths[s][-1].centre - leg.knee) @ leg.shin_dir) * leg.shin_dir)
        below = leg.knee + (1.35 * leg.radius_m + 0.02) * leg.shin_dir + shift
        tilt = _unit(up + leg.thigh_dir)
        front = _unit(-leg.thigh_dir + leg.shin_dir)  # towards the kneecap's front-bottom, in the tilted plane
        turn = leg.knee + cfg.knee_clearance_m * front + shift
        on = leg.knee + 0.15 * thigh_len * leg.thigh_dir + shift
        stop2 = leg.knee + THIGH_STOPS[0] * thigh_len * leg.thigh_dir + shift
        knee_wps[s] = [Waypoint(below, up), Waypoint(turn, tilt), Waypoint(on, leg.thigh_dir),
                       Waypoint(stop2, leg.thigh_dir)]
    seg2.steps = [{s: knee_wps[s][i] for s in SIDES} for i in range(4)]
    segs = [seg1, seg2]
    for phase, s in ((3, "left"), (4, "right")):
        leg = legs[s]
        thigh_len = cfg.thigh_per_shin * leg.shin_length_m
        last = knee_wps[s][-1]
        segs.append(Segment(phase, [{s: Waypoint(last.centre + (THIGH_STOPS[1] - THIGH_STOPS[0]) * thigh_len
                                                 * leg.thigh_dir, leg.thigh_dir)}]))
    return Plan(segs, anchors)


def offset_plan(plan: Plan, offset_m: np.ndarray) -> Plan:
    """A copy of ``plan`` with every waypoint moved by ``offset_m`` (3,): a robot's calibration error."""
    o = np.asarray(offset_m, np.float64)
    segs = [Segment(seg.phase, [{s: Waypoint(w.centre + o, w.normal.copy()) for s, w in step.items()}
                                for step in seg.steps]) for seg in plan.segments]
    return Plan(segs, {s: a + o for s, a in plan.anchors.items()})
