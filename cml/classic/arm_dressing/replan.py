"""Re-planning after a failure (Chance et al.).

- **The arm moved**: the waypoints are recomputed from the new joint positions (:func:`replan_arm_moved`), keeping
  the user's corrections; bad new joints are refused like any plan's.
- **The garment snagged**: the end effector backs off :data:`BACK_OFF_M` (0.05 m) along the path it came, then
  the rest of the path is tried again shifted by an offset, first :data:`OFFSET_M` (0.05 m) up in ``z``, then
  the same towards the thumb, then both (:data:`SNAG_OFFSETS`, :func:`snag_offsets`), until an attempt runs
  without a failure (:func:`replan_after_snag`).

"Towards the thumb": for the right arm held out with the palm down, the thumb lies on the forearm's inner side,
horizontal and perpendicular to the forearm, towards the user's midline; :func:`thumb_direction` computes it
from the joints.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from cml.classic.arm_dressing.planner import (
    ArmJoints,
    Plan,
    PlanError,
    PlannerConfig,
    path_from_axis,
    plan_dressing,
)

__all__ = [
    "BACK_OFF_M",
    "OFFSET_M",
    "SNAG_OFFSETS",
    "replan_after_snag",
    "replan_arm_moved",
    "snag_offsets",
    "thumb_direction",
]

BACK_OFF_M = 0.05
OFFSET_M = 0.05
#: The order offsets are tried in after a snag.
SNAG_OFFSETS: tuple[str, ...] = ("up", "thumb", "up+thumb")


def replan_arm_moved(
    joints: ArmJoints | Mapping[str, object] | None, config: PlannerConfig | None = None,
    correction_m: np.ndarray | None = None, current: Plan | None = None, s_now_m: float = 0.0,
) -> Plan:  # fmt: skip
    """A fresh plan from the arm's new joint positions, with the corrections the user already gave.

    With ``current`` (the plan being executed, stopped at its arc length ``s_now_m``) the new plan starts where the
    opening is now and joins the fresh path at its nearest point on the same segment or a later one (the sleeve
    does not go back over the hand), keeping the gripper's orientation while it joins, then follows it to the
    shoulder.

    Raises:
        PlanError: as :func:`plan_dressing` does.
    """
    cfg = config or PlannerConfig()
    fresh = plan_dressing(joints, cfg, correction_m)
    if current is None:
        return fresh
    here = current.axis_at(s_now_m)
    seg_now = int(current.segment[min(current.index_at(s_now_m), len(current.segment) - 1)])
    ahead = np.flatnonzero(fresh.segment >= max(seg_now, 0))
    j = int(ahead[np.argmin(np.linalg.norm(fresh.axis_m[ahead] - here, axis=1))])
    gap = fresh.axis_m[j] - here
    n = max(1, int(np.ceil(float(np.linalg.norm(gap)) / cfg.spacing_m)))
    bridge = [here + gap * (i / n) for i in range(n)]
    t_now = np.array([np.interp(s_now_m, current.arc_m, current.tangents[:, k]) for k in range(3)])
    t_now /= max(float(np.linalg.norm(t_now)), 1e-12)
    pts = np.concatenate([np.asarray(bridge), fresh.axis_m[j:]])
    tans = np.concatenate([np.tile(t_now, (n, 1)), fresh.tangents[j:]])  # keep the orientation while joining
    seg = np.concatenate([np.full(n, -1, np.int64), fresh.segment[j:]])
    return path_from_axis(pts, seg, cfg, fresh.joints, fresh.key_points, fresh.offset_m, tans)


def thumb_direction(joints: ArmJoints, midline_m: np.ndarray) -> np.ndarray:
    """(3,) unit vector towards the thumb of the right hand: horizontal, perpendicular to the forearm, on the side
    of the user's midline point ``midline_m`` (e.g. the chest centre)."""
    fore = joints.elbow - joints.wrist
    side = np.cross(fore, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-9:  # vertical forearm: towards the midline, horizontally
        side = np.asarray(midline_m, np.float64) - joints.wrist
        side[2] = 0.0
    side /= max(float(np.linalg.norm(side)), 1e-12)
    return side if float(side @ (np.asarray(midline_m) - joints.wrist)) >= 0 else -side


def snag_offsets(thumb: np.ndarray, step_m: float = OFFSET_M) -> dict[str, np.ndarray]:
    """The offsets tried after a snag, in :data:`SNAG_OFFSETS` order: ``up`` (+z), ``thumb``, ``up+thumb``."""
    up = np.array([0.0, 0.0, step_m])
    t = step_m * np.asarray(thumb, np.float64) / max(float(np.linalg.norm(thumb)), 1e-12)
    return {"up": up, "thumb": t, "up+thumb": up + t}


def replan_after_snag(
    plan: Plan, s_fail_m: float, offset_m: np.ndarray, config: PlannerConfig | None = None,
    back_off_m: float = BACK_OFF_M,
) -> Plan:  # fmt: skip
    """The path after a snag at the gripper's arc length ``s_fail_m``: from where the plan had got to, back
    ``back_off_m`` along the path it came, across by ``offset_m``, then the rest of the plan shifted by ``offset_m``.
    The gripper keeps the orientation it had at each point while it backs off and steps across.

    The new plan's ``segment`` is -1 on the back-off and the sidestep and the original segment after that; its
    ``offset_m`` is the original's plus ``offset_m``.

    Raises:
        PlanError: for a non-finite arc length or offset, or a point out of the robot's reach.
    """
    cfg = config or PlannerConfig()
    off = np.asarray(offset_m, np.float64)
    if off.shape != (3,) or not np.all(np.isfinite(off)) or not np.isfinite(s_fail_m):
        raise PlanError(f"re-planning needs a finite arc length and offset, got {s_fail_m} and {off}")
    s_fail = float(np.clip(s_fail_m, 0.0, plan.length_m))
    s_back = max(0.0, s_fail - back_off_m)

    def tangent_at(s: float) -> np.ndarray:
        t = np.array([np.interp(s, plan.arc_m, plan.tangents[:, k]) for k in range(3)])
        return t / max(float(np.linalg.norm(t)), 1e-12)

    between = np.flatnonzero((plan.arc_m > s_back + 1e-9) & (plan.arc_m < s_fail - 1e-9))[::-1]
    pts = [plan.axis_at(s_fail), *plan.axis_m[between], plan.axis_at(s_back)]
    tans = [tangent_at(s_fail), *plan.tangents[between], tangent_at(s_back)]
    back, t_back = pts[-1], tans[-1]
    n = max(1, int(np.ceil(float(np.linalg.norm(off)) / cfg.spacing_m)))
    pts += [back + off * (j / n) for j in range(1, n + 1)]
    tans += [t_back] * n
    rest = np.flatnonzero(plan.arc_m > s_back + 1e-9)
    pts += list(plan.axis_m[rest] + off)
    tans += list(plan.tangents[rest])
    seg = [-1] * (len(pts) - len(rest)) + [int(v) for v in plan.segment[rest]]
    p, t, sg = np.asarray(pts), np.asarray(tans), np.asarray(seg, np.int64)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])  # drop repeated points
    return path_from_axis(p[keep], sg[keep], cfg, plan.joints, plan.key_points, plan.offset_m + off, t[keep])
