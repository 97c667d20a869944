"""The dressing scene's ground truth: which leg is in which tube, the states it labels, the smoothing; the scene
compiles, its grippers pass the workspace check, a nominal dressing ends with each leg in its own tube (slow)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cml.robot.interface import WorkspaceError
from cml.robot.sim.dressing_scene import DressingScene, quat_for_normal, rim_encloses, smooth_states
from cml.robot.sim.dressing_states import STATES, state_name
from cml.robot.sim.mannequin import MannequinPose, MannequinSpec


def _ring(centre: tuple[float, float, float], r: float, tilt_rad: float = 0.0) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    ring = np.stack([r * np.cos(a), r * np.sin(a) * math.cos(tilt_rad), r * np.sin(a) * math.sin(tilt_rad)], 1)
    return ring + np.asarray(centre)


LEG = np.array([[0.0, -0.1, 0.1], [0.0, 0.0, 0.3], [0.0, 0.0, 0.7], [0.0, 0.4, 0.7]])  # toe, ankle, knee, hip


def test_rim_encloses_a_leg_through_it_and_not_one_beside_it() -> None:
    assert rim_encloses(_ring((0.0, 0.0, 0.5), 0.1), LEG)
    assert not rim_encloses(_ring((0.25, 0.0, 0.5), 0.1), LEG)  # beside the shin
    assert rim_encloses(_ring((0.0, 0.02, 0.5), 0.1, tilt_rad=0.4), LEG)  # tilted, still round it
    assert not rim_encloses(_ring((0.0, 0.0, 0.05), 0.1), LEG)  # under the toe: not yet on the leg


def test_smoothing_removes_short_flicker_but_keeps_real_runs() -> None:
    s = [1, 1, 1, 5, 1, 1, 1, 2, 2, 2, 2, 6, 6, 6, 6]
    out = smooth_states(s)
    assert 5 not in out
    assert list(out[-4:]) == [6, 6, 6, 6]
    assert len(out) == len(s)


def test_state_names() -> None:
    assert state_name(0) == "unknown"
    assert state_name(9) == STATES[9]
    with pytest.raises(ValueError, match="unknown dressing state"):
        state_name(99)


def test_scene_refuses_a_gripper_move_outside_the_workspace_before_moving() -> None:
    sc = DressingScene(MannequinSpec(), MannequinPose())
    try:
        p, q = sc.gripper_pose("left")
        with pytest.raises(WorkspaceError, match="outside the workspace"):
            sc.move({"left": (p + np.array([0.0, 0.0, 5.0]), q)}, 0.2)
        np.testing.assert_array_equal(sc.gripper_pose("left")[0], p)
        assert sc.steps == 0
    finally:
        sc.close()


def test_the_trousers_start_below_the_feet_with_no_leg_in_a_tube() -> None:
    sc = DressingScene(MannequinSpec(), MannequinPose())
    try:
        t = sc.truth()
        assert not t.inside.any() and not t.entered.any()
        assert t.state == 1
        rgb, mask, _ = sc.render()
        assert rgb.shape == (sc.config.height_px, sc.config.width_px, 3) and mask.any()
    finally:
        sc.close()


@pytest.mark.slow
def test_a_nominal_dressing_puts_each_leg_in_its_own_tube() -> None:
    from cml.classic.trousers.trials import Trial, record_stream

    trial = Trial(1, "medium", MannequinSpec(), MannequinPose(), (0.0, 0.0, 0.0), noise_m=0.0)
    r = record_stream(trial)
    last = r.frames[-1].truth
    assert r.success
    np.testing.assert_array_equal(last.inside, np.eye(2, dtype=bool))
    assert list(dict.fromkeys(r.states.tolist()))[:2] == [1, 2]


def test_quaternion_turns_the_rim_normal() -> None:
    import mujoco

    for n in (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.6, 0.8]), np.array([0.0, 0.0, 1.0])):
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, quat_for_normal(n))
        np.testing.assert_allclose(m.reshape(3, 3) @ [0, 0, 1], n / np.linalg.norm(n), atol=1e-9)
