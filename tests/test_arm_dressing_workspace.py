"""The interactive workspace: spheres around the planned path; leaving them interrupts the motion."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.arm_dressing.planner import plan_dressing
from cml.classic.arm_dressing.workspace import InteractiveWorkspace, WorkspaceInterrupt
from cml.errors import UserError
from tests.test_arm_dressing_planner import reachable_joints


def follow(ws: InteractiveWorkspace, path: np.ndarray) -> int:
    """Step the end effector along ``path``; the index where the monitor interrupted, -1 when it never did."""
    for i, p in enumerate(path):
        try:
            ws.check(p)
        except WorkspaceInterrupt:
            return i
    return -1


def test_the_planned_path_and_small_deviations_stay_inside() -> None:
    plan = plan_dressing(reachable_joints())
    ws = InteractiveWorkspace.around(plan, radius_m=0.05)
    dense = np.array([plan.point_at(s) for s in np.linspace(0, plan.length_m, 400)])
    assert follow(ws, dense) == -1
    assert follow(ws, dense + np.array([0.0, 0.0, 0.04])) == -1


def test_a_path_that_drifts_off_is_interrupted_where_it_leaves() -> None:
    plan = plan_dressing(reachable_joints())
    ws = InteractiveWorkspace.around(plan, radius_m=0.05)
    s = np.linspace(0, plan.length_m, 400)
    drift = np.clip((s - 0.3) * 0.5, 0.0, None)  # from 0.3 m on, the arm is pushed sideways 0.5 m per metre
    path = np.array([plan.point_at(v) for v in s]) + drift[:, None] * np.array([1.0, 0.0, 0.0])
    i = follow(ws, path)
    assert i > 0
    # Interrupted at the first sample beyond the radius (the path's nearest sphere is about the drift away).
    assert drift[i] > 0.045 and drift[i - 1] <= 0.05 + 1e-3
    with pytest.raises(WorkspaceInterrupt, match="outside the interactive workspace"):
        ws.check(path[i])


def test_non_finite_positions_interrupt() -> None:
    ws = InteractiveWorkspace.around(plan_dressing(reachable_joints()), 0.05)
    with pytest.raises(WorkspaceInterrupt):
        ws.check(np.array([np.nan, 0.0, 1.0]))


def test_spheres_must_overlap() -> None:
    plan = plan_dressing(reachable_joints())
    with pytest.raises(UserError, match="gaps"):
        InteractiveWorkspace.around(plan, radius_m=0.005)
