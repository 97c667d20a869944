"""Re-planning: the arm moved (new waypoints from new joints) and the garment snagged (back off, then offsets)."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.arm_dressing.planner import PlanError, plan_dressing
from cml.classic.arm_dressing.replan import (
    SNAG_OFFSETS,
    replan_after_snag,
    replan_arm_moved,
    snag_offsets,
    thumb_direction,
)
from tests.test_arm_dressing_planner import reachable_joints


def test_arm_moved_recomputes_from_the_new_joints_and_keeps_corrections() -> None:
    old = reachable_joints()
    new = {k: v + np.array([0.0, 0.0, 0.05]) for k, v in old.items()}
    corr = np.array([0.03, 0.0, 0.0])
    a, b = plan_dressing(old, correction_m=corr), replan_arm_moved(new, correction_m=corr)
    np.testing.assert_allclose(b.waypoints_m - a.waypoints_m, np.tile([0, 0, 0.05], (len(a.arc_m), 1)), atol=1e-12)
    np.testing.assert_allclose(b.offset_m, corr)
    with pytest.raises(PlanError, match="non-finite"):
        replan_arm_moved({**new, "wrist": np.array([np.nan] * 3)})


def test_snag_backs_off_along_the_path_then_shifts_the_rest() -> None:
    plan = plan_dressing(reachable_joints())
    s_fail = 0.4
    offset = snag_offsets(np.array([1.0, 0.0, 0.0]))["up"]
    new = replan_after_snag(plan, s_fail, offset)
    # No jump where it stopped (up to the interpolation between two waypoints).
    np.testing.assert_allclose(new.waypoints_m[0], plan.point_at(s_fail), atol=1e-3)
    back = plan.axis_at(s_fail - 0.05)
    i_back = int(np.argmin(np.linalg.norm(new.axis_m - back, axis=1)))
    assert np.linalg.norm(new.axis_m[i_back] - back) < 1e-9
    # Backing off retraces the old path with the old orientation; then the opening steps across by the offset.
    for p, q in zip(new.axis_m[: i_back + 1], new.quaternions[: i_back + 1], strict=True):
        j = int(np.argmin(np.linalg.norm(plan.axis_m - p, axis=1)))
        assert np.linalg.norm(plan.axis_m[j] - p) < 0.011
        assert abs(float(q @ plan.quaternions[j])) > 0.99
    np.testing.assert_allclose(new.axis_m[-1], plan.axis_m[-1] + offset)
    np.testing.assert_allclose(new.waypoints_m[-1], plan.waypoints_m[-1] + offset)
    assert new.segment[0] == -1 and new.segment[-1] == 3
    np.testing.assert_allclose(new.offset_m, plan.offset_m + offset)


def test_offsets_are_tried_up_first_then_towards_the_thumb() -> None:
    thumb = np.array([0.0, 1.0, 0.0])
    offs = snag_offsets(thumb)
    assert tuple(offs) == SNAG_OFFSETS
    np.testing.assert_allclose(offs["up"], [0, 0, 0.05])
    np.testing.assert_allclose(offs["thumb"], [0, 0.05, 0])


def test_thumb_is_horizontal_across_the_forearm_towards_the_midline() -> None:
    plan = plan_dressing(reachable_joints())
    t = thumb_direction(plan.joints, midline_m=np.array([0.0, 0.0, 1.0]))
    fore = plan.joints.elbow - plan.joints.wrist
    assert abs(t[2]) < 1e-12 and abs(t @ fore) < 1e-12 and np.linalg.norm(t) == pytest.approx(1.0)
    assert t @ (np.array([0.0, 0.0, 1.0]) - plan.joints.wrist) > 0


def test_bad_offset_is_refused() -> None:
    plan = plan_dressing(reachable_joints())
    with pytest.raises(PlanError, match="finite"):
        replan_after_snag(plan, 0.3, np.array([np.nan, 0, 0]))


def test_arm_moved_mid_run_joins_the_new_path_from_where_the_opening_is() -> None:
    old = plan_dressing(reachable_joints())
    moved = dict(reachable_joints())
    moved["wrist"] = moved["wrist"] + np.array([0.0, 0.0, 0.06])  # the user lifts the hand
    s_now = float(old.arc_m[old.segment == 2][0]) + 0.02  # on the wrist-to-elbow segment
    new = replan_arm_moved(moved, current=old, s_now_m=s_now)
    np.testing.assert_allclose(new.axis_m[0], old.axis_at(s_now), atol=1e-12)
    np.testing.assert_allclose(new.waypoints_m[0], old.point_at(s_now), atol=1e-3)  # the gripper does not jump
    np.testing.assert_allclose(new.axis_m[-1], old.key_points["shoulder"], atol=1e-12)
    assert new.segment[0] == -1 and set(new.segment[new.segment >= 0].tolist()) <= {2, 3}
    assert np.linalg.norm(new.axis_m - new.key_points["elbow"], axis=1).min() < 1e-12  # through the new elbow
    assert np.linalg.norm(new.axis_m - new.key_points["hand"], axis=1).min() > 0.05  # not back over the hand
