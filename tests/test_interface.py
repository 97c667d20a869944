"""The robot protocol and the one motion check (:class:`Workspace`), without a simulator."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping, Sequence

import numpy as np
import pytest

from cml.robot.geometry import intrinsics_from_fovy
from cml.robot.interface import Observation, Robot, Workspace, WorkspaceError

HERE = {0: np.array([-0.15, 0.0, 0.6]), 1: np.array([0.15, 0.0, 0.6])}  # where the two grippers are


def test_workspace_check_names_the_offending_point() -> None:
    ws = Workspace()
    with pytest.raises(WorkspaceError, match=r"place_xyz \(0\.900, 0\.000, 0\.000\).*x=0\.900 not in"):
        ws.check_pick_place((0, 0, 0), (0.9, 0, 0), 0.1, 0.5)
    with pytest.raises(WorkspaceError, match="lifted pick waypoint"):
        ws.check_pick_place((0, 0, 0.5), (0, 0, 0.0), 0.4, 0.5)
    with pytest.raises(WorkspaceError, match="speed 2.0"):
        ws.check_pick_place((0, 0, 0), (0.1, 0, 0), 0.1, 2.0)
    with pytest.raises(ValueError, match="3 finite numbers"):
        ws.check_pick_place((0, 0), (0.1, 0, 0), 0.1, 0.5)


@pytest.mark.parametrize(
    "bad",
    ["0.1", b"0 0 0", None, (0.1, 0.0), [[0.0, 0.0, 0.0]], np.zeros((3, 1)), [0.0, "0", 0.0], [0.0, None, 0.0],
     np.array([0.0, 0.0, 0.0], complex), np.array([True, False, True]), [0.0, np.nan, 0.0], (np.inf, 0, 0),
     [0, 0, 10**400], {"x": 0, "y": 0, "z": 0}, [[0.0], [0.0, 0.0]]],
)  # fmt: skip
def test_a_point_that_is_not_three_finite_reals_is_refused_by_name(bad: object) -> None:
    with pytest.raises(WorkspaceError, match=r"pick_xyz must be 3 finite numbers \(x, y, z\) in metres"):
        Workspace().check_point("pick_xyz", bad)


def test_limits_are_inclusive_where_documented() -> None:
    ws = Workspace(max_speed_mps=0.5, max_lift_m=0.2)
    np.testing.assert_array_equal(ws.check_point("p", [0.6, -0.6, 0.8]), [0.6, -0.6, 0.8])  # corners are inside
    np.testing.assert_array_equal(ws.check_point("p", np.array([0, 0, 0], np.int32)), [0.0, 0.0, 0.0])
    with pytest.raises(WorkspaceError, match=r"z=-0\.001 not in \[0\.000, 0\.800\]"):
        ws.check_point("p", [0.0, 0.0, -0.001])
    assert ws.check_speed(0.5) == 0.5 and ws.check_lift(0) == 0.0 and ws.check_lift(np.float32(0.125)) == 0.125
    for speed in (0.0, -0.1, 0.5001, np.nan, np.inf):
        with pytest.raises(WorkspaceError, match=r"speed .* m/s outside \(0, 0\.5\] m/s"):
            ws.check_speed(speed)
    for lift in (-1e-9, 0.21, np.nan):
        with pytest.raises(WorkspaceError, match=r"lift_m=.* outside \[0, 0\.2\] m"):
            ws.check_lift(lift)
    for garbage in ("0.1", True, np.array([0.1, 0.1]), None, 1j, 10**400):
        with pytest.raises(WorkspaceError, match="speed_mps must be a real number"):
            ws.check_speed(garbage)


def test_a_path_is_checked_through_every_waypoint() -> None:
    ws = Workspace()
    path = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.3), (0.5, 0.5, 0.3)]
    np.testing.assert_array_equal(ws.check_path("carry", path, 1.0), np.array(path))
    with pytest.raises(WorkspaceError, match=r"carry waypoint 2 \(0\.500, 0\.700, 0\.300\) m .* y=0\.700"):
        ws.check_path("carry", [*path[:2], (0.5, 0.7, 0.3)], 1.0)
    with pytest.raises(WorkspaceError, match=r"carry must be \(N, 3\) waypoints"):
        ws.check_path("carry", np.zeros((0, 3)), 1.0)
    with pytest.raises(WorkspaceError, match=r"carry must be \(N, 3\) waypoints"):
        ws.check_path("carry", "up and over", 1.0)
    with pytest.raises(WorkspaceError, match="speed 1.5"):
        ws.check_path("carry", path, 1.5)


def test_gripper_moves_are_checked_from_start_to_target() -> None:
    ws = Workspace()
    out = ws.check_gripper_moves({1: [0.2, 0.0, 0.5], 0: (-0.2, 0, 0.5)}, HERE, 0.5, dwell_s=1)
    assert sorted(out) == [0, 1] and out[0].dtype == np.float64
    np.testing.assert_array_equal(out[1], [0.2, 0.0, 0.5])
    cases: list[tuple[object, Mapping[int, np.ndarray], object, object, str]] = [
        ({2: [0, 0, 0.5]}, HERE, 0.5, 0.0, r"gripper 2 is not one of the robot's grippers \[0, 1\]"),
        ({True: [0, 0, 0.5]}, HERE, 0.5, 0.0, "gripper True is not one of"),
        ({"0": [0, 0, 0.5]}, HERE, 0.5, 0.0, "gripper '0' is not one of"),
        ({}, HERE, 0.5, 0.0, "targets_xyz must map gripper indices"),
        ([[0, 0, 0.5]], HERE, 0.5, 0.0, "targets_xyz must map gripper indices"),
        ({0: [0, 0, 0.9]}, HERE, 0.5, 0.0, r"gripper 0 target .* z=0\.900"),
        ({0: [0, 0, 0.5]}, {0: np.array([0.0, 0.0, 1.1]), 1: HERE[1]}, 0.5, 0.0, r"gripper 0 start .* z=1\.100"),
        ({0: [0, 0, 0.5]}, HERE, 1.01, 0.0, "speed 1.01"),
        ({0: [0, 0, 0.5]}, HERE, 0.5, -0.1, r"dwell_s=-0\.1 outside \[0, 10\.0\] s"),
        ({0: [0, 0, 0.5]}, HERE, 0.5, np.nan, "dwell_s=nan"),
        ({0: [0, 0, 0.5]}, HERE, 0.5, "0.1", "dwell_s must be a real number"),
    ]
    for targets, current, speed, dwell, message in cases:
        with pytest.raises(WorkspaceError, match=message):
            ws.check_gripper_moves(targets, current, speed, dwell)


def test_observation_projects_and_back_projects_in_its_own_frame() -> None:
    k = intrinsics_from_fovy(np.deg2rad(45), 64, 48)
    ext = np.diag([1.0, -1.0, -1.0, 1.0])
    ext[2, 3] = 1.5  # 1.5 m above the table, looking straight down: image right = +x, image down = -y
    obs = Observation(rgb=np.zeros((48, 64, 3), np.uint8), depth=np.zeros((48, 64), np.float32), intrinsics=k,
                      extrinsics=ext)  # fmt: skip
    uv, depth = obs.project(np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.0]]))
    f = k[0, 0]
    np.testing.assert_allclose(uv, [[31.5, 23.5], [31.5 + f * 0.1 / 1.5, 23.5 - f * 0.2 / 1.5]], atol=1e-12)
    np.testing.assert_allclose(depth, [1.5, 1.5])
    np.testing.assert_allclose(obs.pixels_to_table(uv), [[0.0, 0.0, 0.0], [0.1, 0.2, 0.0]], atol=1e-12)


class _Arm:
    """The smallest thing that satisfies the protocol."""

    workspace = Workspace()

    def observe(self, camera: str = "top") -> Observation:
        raise NotImplementedError

    def pick_place(self, pick_xyz: np.ndarray, place_xyz: np.ndarray, lift_m: float = 0.1, arc: bool = False) -> None:
        self.workspace.check_pick_place(pick_xyz, place_xyz, lift_m, 0.5)

    def pick_place_pair(self, picks_xyz: np.ndarray, places_xyz: np.ndarray, lifts_m: Sequence[float],
                        arc: bool = False) -> None:
        for pick, place, lift in zip(picks_xyz, places_xyz, lifts_m, strict=True):
            self.workspace.check_pick_place(pick, place, lift, 0.5)

    def move_grippers(self, targets_xyz: Mapping[int, np.ndarray], speed_mps: float) -> None:
        self.workspace.check_gripper_moves(targets_xyz, HERE, speed_mps)

    def reset(self, state: str = "flat") -> None:
        return None


class _OneArm:
    workspace = Workspace()

    def observe(self, camera: str = "top") -> Observation:
        raise NotImplementedError

    def pick_place(self, pick_xyz: np.ndarray, place_xyz: np.ndarray, lift_m: float = 0.1, arc: bool = False) -> None:
        return None

    def reset(self, state: str = "flat") -> None:
        return None


def test_the_protocol_requires_the_two_gripper_command() -> None:
    assert isinstance(_Arm(), Robot)
    assert not isinstance(_OneArm(), Robot)


def test_interface_imports_without_mujoco() -> None:
    code = "import sys, cml.robot.interface; assert 'mujoco' not in sys.modules and 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
