"""Arm-dressing planner: the paper's projection angles on hand-worked arms, the waypoint path and its
orientations, and refusals of bad joint positions."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cml.classic.arm_dressing.planner import (
    ArmJoints,
    PlanError,
    PlannerConfig,
    Reach,
    hand_point,
    plan_dressing,
    projection_angles,
    start_point,
)
from cml.errors import UserError


def arm(wrist: tuple[float, float, float], elbow: tuple[float, float, float],
        shoulder: tuple[float, float, float] | None = None) -> ArmJoints:  # fmt: skip
    e = np.array(elbow, np.float64)
    s = e + np.array([0.0, 0.3, 0.0]) if shoulder is None else np.array(shoulder, np.float64)
    return ArmJoints(s, e, np.array(wrist, np.float64))


def test_horizontal_forearm_along_x() -> None:
    a = projection_angles(arm((0, 0, 0), (0.3, 0, 0)))
    assert a.theta_rad == pytest.approx(0.0)
    assert a.beta_rad == pytest.approx(0.0)
    assert a.alpha_rad == pytest.approx(math.pi / 2)
    assert a.forearm_m == pytest.approx(0.3)
    j = arm((0, 0, 0), (0.3, 0, 0))
    np.testing.assert_allclose(hand_point(j), [-0.13, 0, 0], atol=1e-12)
    np.testing.assert_allclose(start_point(j, 0.05), [-0.18, 0, 0], atol=1e-12)


def test_forearm_raised_30_degrees() -> None:
    # Elbow 0.3 m away along x and 0.15 m up: sin(theta) = 0.15 / 0.3.
    j = arm((0, 0, 0), (0.3 * math.cos(math.radians(30)), 0, 0.15))
    a = projection_angles(j)
    assert math.degrees(a.theta_rad) == pytest.approx(30.0)
    assert a.beta_rad == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(hand_point(j), [-0.13 * math.cos(math.radians(30)), 0, -0.065], atol=1e-12)


def test_forearm_along_y_at_45_degrees() -> None:
    a = projection_angles(arm((0, 0, 0), (0, 0.2, 0.2)))
    assert math.degrees(a.theta_rad) == pytest.approx(45.0)
    assert math.degrees(a.beta_rad) == pytest.approx(90.0)
    assert a.alpha_rad == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(a.direction(), [0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-9)


def test_forearm_pointing_to_negative_x_and_y() -> None:
    # Projection at 225 deg: its angle with +x and with +y are both 135 deg.
    j = arm((0.5, 0.5, 1.0), (0.4, 0.4, 1.0))
    a = projection_angles(j)
    assert math.degrees(a.beta_rad) == pytest.approx(135.0)
    assert math.degrees(a.alpha_rad) == pytest.approx(135.0)
    np.testing.assert_allclose(hand_point(j), [0.5 + 0.13 / math.sqrt(2), 0.5 + 0.13 / math.sqrt(2), 1.0])


def test_vertical_forearm_has_no_projection_angles_but_a_hand_point() -> None:
    j = arm((0, 0, 1.0), (0, 0, 1.3))
    a = projection_angles(j)
    assert math.degrees(a.theta_rad) == pytest.approx(90.0)
    np.testing.assert_allclose(hand_point(j), [0, 0, 0.87], atol=1e-12)


def reachable_joints() -> dict[str, np.ndarray]:
    return {"shoulder": np.array([-0.18, 0.0, 1.2]), "elbow": np.array([-0.3, -0.22, 1.0]),
            "wrist": np.array([-0.36, -0.46, 1.05])}  # fmt: skip


def test_the_opening_runs_from_start_to_shoulder_through_every_key_point() -> None:
    cfg = PlannerConfig(spacing_m=0.02)
    p = plan_dressing(reachable_joints(), cfg)
    for name in ("start", "hand", "wrist", "elbow", "shoulder"):
        assert np.linalg.norm(p.axis_m - p.key_points[name], axis=1).min() < 1e-9, name
    np.testing.assert_allclose(p.axis_m[0], p.key_points["start"])
    np.testing.assert_allclose(p.axis_m[-1], p.key_points["shoulder"])
    steps = np.linalg.norm(np.diff(p.axis_m, axis=0), axis=1)
    assert steps.max() <= 0.02 + 1e-9 and np.all(np.diff(p.arc_m) > 0)
    assert list(np.unique(p.segment)) == [0, 1, 2, 3] and np.all(np.diff(p.segment) >= 0)


def rotation(q: np.ndarray) -> np.ndarray:
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


def test_orientations_are_unit_quaternions_perpendicular_to_the_path() -> None:
    cfg = PlannerConfig(blend_m=0.05)
    p = plan_dressing(reachable_joints(), cfg)
    corners = np.array([np.linalg.norm(p.axis_m - p.key_points[k], axis=1).argmin() for k in ("wrist", "elbow")])
    for i, q in enumerate(p.quaternions[:-1]):
        assert np.linalg.norm(q) == pytest.approx(1.0)
        r = rotation(q)
        np.testing.assert_allclose(r[:, 0], p.tangents[i], atol=1e-9)  # x along the path
        assert r[2, 2] < 0  # the approach axis points down, onto the rim the gripper holds
        if np.abs(p.arc_m[corners] - p.arc_m[i]).min() > cfg.blend_m + 0.02:  # away from corners: the segment's
            seg = p.axis_m[i + 1] - p.axis_m[i]
            np.testing.assert_allclose(r[:, 0], seg / np.linalg.norm(seg), atol=1e-9)
            assert abs(r[:, 2] @ seg) < 1e-9  # the approach axis is perpendicular to the path


def test_the_gripper_rides_on_top_of_the_opening() -> None:
    cfg = PlannerConfig(rim_offset_m=0.075)
    p = plan_dressing(reachable_joints(), cfg)
    for g, c, q in zip(p.waypoints_m, p.axis_m, p.quaternions, strict=True):
        np.testing.assert_allclose(g - c, -0.075 * rotation(q)[:, 2], atol=1e-12)
        assert (g - c)[2] > 0


def test_correction_moves_the_hand_part_and_rejoins_the_measured_elbow_and_shoulder() -> None:
    a = plan_dressing(reachable_joints())
    b = plan_dressing(reachable_joints(), correction_m=np.array([0.0, 0.0, 0.03]))
    np.testing.assert_allclose(b.waypoints_m[0] - a.waypoints_m[0], [0, 0, 0.03], atol=1e-12)
    for name in ("start", "hand", "wrist"):
        assert np.linalg.norm(b.axis_m - (a.key_points[name] + [0, 0, 0.03]), axis=1).min() < 1e-12
    for name in ("elbow", "shoulder"):
        assert np.linalg.norm(b.axis_m - a.key_points[name], axis=1).min() < 1e-12


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"wrist": None}, "missing joint"),
        ({"elbow": np.array([np.nan, 0.0, 1.0])}, "non-finite"),
        ({"shoulder": [0.1, 0.2]}, "3 numbers"),
        ({"shoulder": "left"}, "3 numbers"),
        ({"elbow": np.array([-0.36, -0.46, 1.05])}, "coincident"),
        ({"wrist": np.array([-0.3, -1.2, 1.0])}, "forearm length"),
    ],
)
def test_bad_joint_positions_are_refused(change: dict[str, object], message: str) -> None:
    joints: dict[str, object] = dict(reachable_joints())
    joints.update(change)
    with pytest.raises(PlanError, match=message):
        plan_dressing(joints)


def test_missing_everything_is_refused() -> None:
    with pytest.raises(PlanError, match="no joint positions"):
        plan_dressing(None)
    with pytest.raises(PlanError, match="missing joint"):
        plan_dressing({})


def test_unreachable_pose_is_refused_naming_the_waypoint() -> None:
    far = {k: v + np.array([0.0, 2.0, 0.0]) for k, v in reachable_joints().items()}
    with pytest.raises(PlanError, match="unreachable pose"):
        plan_dressing(far)
    with pytest.raises(PlanError, match="unreachable"):
        plan_dressing(reachable_joints(), PlannerConfig(reach=Reach(max_reach_m=0.3)))


def test_l_ref_must_be_less_than_half_the_opening() -> None:
    with pytest.raises(UserError, match="half the sleeve opening"):
        PlannerConfig(l_ref_m=0.09, sleeve_opening_m=0.16)
