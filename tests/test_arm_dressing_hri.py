"""Voice corrections in the user's frame and the re-planning they trigger."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cml.classic.arm_dressing.hri import STEP_M, VOCABULARY, CommandError, UserFrame, correction
from cml.classic.arm_dressing.planner import plan_dressing
from tests.test_arm_dressing_planner import reachable_joints


def test_up_moves_the_target_three_centimetres_up_whatever_way_the_user_faces() -> None:
    for yaw in (0.0, 1.0, -math.pi / 2):
        np.testing.assert_allclose(correction("up", UserFrame.facing(yaw)), [0, 0, STEP_M], atol=1e-12)
    base = plan_dressing(reachable_joints())
    moved = plan_dressing(reachable_joints(), correction_m=correction("up", UserFrame.facing(-math.pi / 2)))
    # The end effector's target (the start) goes 0.03 m up, the hand part of the path with it.
    np.testing.assert_allclose(moved.waypoints_m[0] - base.waypoints_m[0], [0, 0, 0.03], atol=1e-12)
    for name in ("hand", "wrist"):
        assert np.linalg.norm(moved.axis_m - (base.key_points[name] + [0, 0, 0.03]), axis=1).min() < 1e-12


def test_left_and_forward_are_the_users_not_the_robots() -> None:
    # The mannequin faces -y, so its left is +x and its forward is -y.
    user = UserFrame.facing(-math.pi / 2)
    np.testing.assert_allclose(correction("left", user), [STEP_M, 0, 0], atol=1e-12)
    np.testing.assert_allclose(correction("right", user), [-STEP_M, 0, 0], atol=1e-12)
    np.testing.assert_allclose(correction("forward", user), [0, -STEP_M, 0], atol=1e-12)
    np.testing.assert_allclose(correction("backward", user), [0, STEP_M, 0], atol=1e-12)
    np.testing.assert_allclose(correction("down", user), [0, 0, -STEP_M], atol=1e-12)


@pytest.mark.parametrize("word", ["banana", "", "stop", "UPP", "yes", "no"])
def test_other_words_move_nothing(word: str) -> None:
    with pytest.raises(CommandError):
        correction(word, UserFrame.facing(0.0))


def test_vocabulary_is_the_papers() -> None:
    assert set(VOCABULARY) == {"yes", "no", "up", "down", "left", "right", "forward", "backward"}
