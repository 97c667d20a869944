"""The simulated arm dressing: a plan from the true joints dresses the arm (by the simulator's ground truth), the
interactive workspace stops a gripper pushed off its path, an injected snag shows on the gyroscope, and the
evaluation command refuses bad arguments."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.arm_dressing.evaluate import default_setup, main, nominal_bands, roc_run
from cml.classic.arm_dressing.planner import PlanError, plan_dressing
from cml.classic.arm_dressing.scene import POSES, arm_truth, build_scene
from cml.classic.arm_dressing.sensors import SENSOR_NOISE
from cml.classic.arm_dressing.sim import execute, sleeve_state


def test_a_plan_from_the_true_joints_puts_the_sleeve_up_to_the_shoulder() -> None:
    setup = default_setup()
    pose = POSES[1]
    truth = arm_truth(pose)
    plan = plan_dressing(truth, setup.planner)
    scene = build_scene(pose, "light", plan.axis_m[0], -plan.tangents[0], setup.scene)
    before = sleeve_state(scene, truth)
    assert not before["success"] and before["cuff_on_arm"] == 0
    trace = execute(scene, plan, truth, plan.quaternions[0], setup.execution)
    after = sleeve_state(scene, truth)
    assert trace.stopped is None or trace.s_m[-1] > plan.length_m - 0.1
    assert after["success"] == 1.0, after
    assert after["armhole_to_shoulder_m"] < 0.12 and after["cuff_on_arm"] == 1.0


def test_a_gripper_pushed_off_its_path_is_stopped_by_the_workspace() -> None:
    setup = default_setup()
    pose = POSES[0]
    truth = arm_truth(pose)
    plan = plan_dressing(truth, setup.planner)
    scene = build_scene(pose, None, plan.axis_m[0], -plan.tangents[0], setup.scene)
    push = np.zeros((2000, 3))
    push[100:, 0] = np.linspace(0.0, 0.3, 1900)  # from 1 s on the command drifts sideways, 0.16 m per second
    trace = execute(scene, plan, truth, plan.quaternions[0], setup.execution, tracking=(push, np.zeros((2000, 3))))
    assert trace.stopped == "workspace"
    assert trace.s_m[-1] < plan.length_m - 0.1  # stopped well before the end
    off = np.linalg.norm(trace.gripper_m[-1] - trace.target_m[-1])
    assert setup.execution.workspace_radius_m - 0.01 < off < setup.execution.workspace_radius_m + 0.02


def test_bad_joints_build_no_plan_and_nothing_moves() -> None:
    truth = arm_truth(POSES[0])
    with pytest.raises(PlanError, match="non-finite"):
        plan_dressing({**truth, "elbow": np.array([np.nan, 0.0, 1.0])}, default_setup().planner)


def test_garment_free_bands_contain_their_own_repeats() -> None:
    setup = default_setup()
    pose = POSES[0]
    truth = arm_truth(pose)
    plan = plan_dressing(truth, setup.planner)
    bands = nominal_bands(setup, pose, plan, truth, plan.quaternions[0], np.random.default_rng(0), repeats=5)
    assert set(bands) == {"gyro", "accel", "force"}
    assert all(b.repeats == 5 and len(b.mean) > 300 for b in bands.values())
    # No sleeve, no weld force: the force band is sensor bias, drift and noise around zero.
    assert np.all(np.abs(bands["force"].mean) < 3 * bands["force"].std)
    # The gyro band follows the turning gripper: it is not centred on zero everywhere.
    assert np.abs(bands["gyro"].mean).max() > 5 * SENSOR_NOISE["gyro"].white_std


@pytest.mark.slow
def test_an_injected_snag_shows_on_the_gyroscope_soon_after_it_starts() -> None:
    run = roc_run(default_setup(), POSES[2], "light", 0, inject=True)
    z, i0 = run["_z"]["gyro"], run["inject_index"]
    assert i0 > 0
    # At a 15-sigma band: quiet before the pull, an alarm within 0.5 s of it.
    assert np.max(z[:i0]) < 15.0 < np.max(z[i0 : i0 + 50])


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--poses", "p99"], "unknown pose"), (["--repeats", "0"], "--repeats"), (["--jackets", "silk"], "unknown")],
)
def test_bad_arguments_are_one_clear_error(argv: list[str], message: str, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--out", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err


def test_a_plan_outside_the_robots_box_is_refused_before_anything_moves() -> None:
    from dataclasses import replace

    from cml.robot.interface import Workspace, WorkspaceError

    setup = default_setup()
    pose = POSES[0]
    truth = arm_truth(pose)
    plan = plan_dressing(truth, setup.planner)
    scene = build_scene(pose, "light", plan.axis_m[0], -plan.tangents[0], setup.scene)
    low_ceiling = replace(setup.execution, robot_workspace=Workspace((-1.0, -1.2, 0.3), (0.6, 0.6, 1.0), 0.25))
    with pytest.raises(WorkspaceError, match="dressing plan waypoint"):
        execute(scene, plan, truth, plan.quaternions[0], low_ceiling)
    assert scene.data.time == 0.0
