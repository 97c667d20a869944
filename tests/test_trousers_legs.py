"""Legs from depth against the simulator's joints, the trajectory fitted to them, and the refusals of depth
images without legs."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.trousers.flow import UnknownState
from cml.classic.trousers.legs import fit_legs, project_legs
from cml.classic.trousers.trajectory import plan_trajectory
from cml.classic.trousers.trials import DEPTH_SIZE
from cml.robot.sim.dressing_scene import DressingScene
from cml.robot.sim.mannequin import MannequinPose, MannequinSpec, joint_positions, sample_pose, sample_spec

#: The trajectory keeps 3 cm of clearance round the foot and a rim of 11 cm radius round a 4.5 cm shin: a knee or
#: ankle off by more than about 3 cm makes the rim hit the leg.
KNEE_OK_M, ANKLE_OK_M = 0.03, 0.045


def _scene(spec: MannequinSpec, pose: MannequinPose) -> tuple[DressingScene, np.ndarray]:
    sc = DressingScene(spec, pose)
    _, _, depth = sc.render(*DEPTH_SIZE, depth=True, hide_trousers=True)
    assert depth is not None
    return sc, depth


@pytest.mark.parametrize("seed", [None, 5])
def test_fitted_knees_and_ankles_match_the_simulator(seed: int | None) -> None:
    if seed is None:
        spec, pose = MannequinSpec(), MannequinPose()
    else:
        rng = np.random.default_rng(seed)
        spec, pose = sample_spec(rng), sample_pose(rng)
    sc, depth = _scene(spec, pose)
    try:
        legs = fit_legs(depth, sc.intrinsics(*DEPTH_SIZE), sc.extrinsics())
    finally:
        sc.close()
    truth = joint_positions(spec, pose)
    for side in ("left", "right"):
        leg = legs[side]
        assert np.linalg.norm(leg.knee - truth[f"mannequin_{side}_knee"]) < KNEE_OK_M
        assert np.linalg.norm(leg.ankle - truth[f"mannequin_{side}_ankle"]) < ANKLE_OK_M
        assert leg.radius_m == pytest.approx(spec.leg_radius_m, abs=0.01)
        assert leg.shin_dir[2] < -0.9  # the shins hang down
    assert legs["left"].knee[0] > legs["right"].knee[0]  # left is +x


def test_trajectory_starts_under_the_feet_keeps_the_rims_apart_and_ends_on_the_thighs() -> None:
    spec, pose = MannequinSpec(), MannequinPose()
    sc, depth = _scene(spec, pose)
    try:
        legs = fit_legs(depth, sc.intrinsics(*DEPTH_SIZE), sc.extrinsics())
        r, gap = sc.config.trousers.leg.radius_top_m, sc.config.trousers.rim_gap_m
        mask = project_legs(legs, sc.intrinsics(), sc.extrinsics(), sc.config.width_px, sc.config.height_px)
    finally:
        sc.close()
    plan = plan_trajectory(legs, r, gap)
    assert [s.phase for s in plan.segments] == [1, 2, 3, 4]
    assert all(len(a) == 10 for a in plan.anchors.values())
    first = plan.segments[0].steps[0]
    truth = joint_positions(spec, pose)
    for side in ("left", "right"):
        assert first[side].centre[2] < truth[f"mannequin_{side}_toe"][2]  # starts under the foot
    for step in plan.segments[0].steps:
        assert step["left"].centre[0] - step["right"].centre[0] >= 2 * r + gap - 1e-9
    last_left = plan.segments[2].steps[-1]["left"]
    assert last_left.centre[1] > truth["mannequin_left_knee"][1]  # up the thigh, towards the hip
    assert mask.any() and not mask.all()


def test_depth_without_legs_is_unknown_not_a_crash() -> None:
    k = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])
    ext = np.eye(4)
    with pytest.raises(UnknownState, match="no legs in view"):
        fit_legs(np.zeros((120, 160), np.float32), k, ext)
    with pytest.raises(UnknownState, match="no legs in view"):
        fit_legs(np.full((120, 160), 1.5, np.float32), k, ext)  # a wall facing the camera
    with pytest.raises(UnknownState, match="no legs in view"):
        fit_legs(np.full((120, 160), np.nan, np.float32), k, ext)
    with pytest.raises(ValueError, match="fit_legs needs"):
        fit_legs(np.zeros((120, 160, 3), np.float32), k, ext)


def test_depth_of_the_scene_without_the_mannequin_is_unknown() -> None:
    spec, pose = MannequinSpec(), MannequinPose()
    sc, depth = _scene(spec, pose)
    try:
        floor_only = np.where(depth > 3.0, depth, 0.0)  # keep only the far floor
        with pytest.raises(UnknownState, match="no legs in view"):
            fit_legs(floor_only, sc.intrinsics(*DEPTH_SIZE), sc.extrinsics())
    finally:
        sc.close()
