"""The robot protocol shared by the simulator and the real-robot side, and the one motion check.

Every motion command a robot executes (:meth:`Robot.pick_place`, :meth:`Robot.pick_place_pair`,
:meth:`Robot.move_grippers`) goes through :class:`Workspace` first: a point outside the workspace box, a lift that
leaves it, a speed above the limit, or anything that is not a well-formed command (NaN, inf, a string, a wrong shape
or dtype) raises :class:`WorkspaceError` (a ``ValueError``) that names the offending argument *before anything
moves*.

Frames: world coordinates in metres, ``z`` up, the table top at ``z = 0``. Camera extrinsics map world to the
OpenCV camera frame (``x`` right, ``y`` down, ``z`` forward); pixel coordinates have integer values at pixel
centres. The camera math (projection, back-projection onto the table, homographies) is :mod:`cml.robot.geometry`.
"""

from __future__ import annotations

import reprlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from cml.robot.geometry import pixels_to_table, project_points


@dataclass
class Observation:
    """One camera frame plus whatever ground truth the source can provide.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 metres along the optical axis, 0 where invalid.
        intrinsics: (3, 3) float64 ``K``.
        extrinsics: (4, 4) float64 world-to-camera transform (OpenCV camera frame).
        camera: the camera's name.
        landmarks_px: optional (8, 2) float32 ground-truth landmark pixels (``LANDMARK_NAMES`` order; rows of
            landmarks the garment does not have are 0).
        landmarks_visible: optional (8,) uint8, 1 where the landmark exists, lies in the picture and is not
            occluded.
        landmarks_in_picture: optional (8,) uint8, 1 where the landmark exists and projects into the picture.
        landmarks_xyz: optional (8, 3) float64 world positions (NaN rows for absent landmarks).
        mask: optional (H, W) bool garment mask.
        meta: free-form extras (garment type, category, state name).
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: np.ndarray
    extrinsics: np.ndarray
    camera: str = ""
    landmarks_px: np.ndarray | None = None
    landmarks_visible: np.ndarray | None = None
    landmarks_in_picture: np.ndarray | None = None
    landmarks_xyz: np.ndarray | None = None
    mask: np.ndarray | None = None
    meta: dict[str, object] = field(default_factory=dict)

    def project(self, points_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points into this frame.

        Args:
            points_xyz: (N, 3) world metres.

        Returns:
            ``(pixels (N, 2) float64, depth_m (N,) float64)``; depth <= 0 means behind the camera.
        """
        return project_points(points_xyz, self.intrinsics, self.extrinsics)

    def pixels_to_table(self, pixels_px: np.ndarray, plane_z_m: float = 0.0) -> np.ndarray:
        """Back-project pixels (N, 2) of this frame onto the plane ``z = plane_z_m``: (N, 3) world metres, NaN rows
        for pixels whose ray misses it (see :func:`cml.robot.geometry.pixels_to_table`)."""
        return pixels_to_table(pixels_px, self.intrinsics, self.extrinsics, plane_z_m)


class WorkspaceError(ValueError):
    """A command was refused by the safety check; nothing moved."""


def _describe(value: object) -> str:
    """A short description of a (possibly huge or odd) command argument for an error message."""
    if isinstance(value, np.ndarray):
        if value.size <= 6 and value.dtype.kind in "biuf":
            return f"{value.tolist()} ({value.dtype})"
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    return reprlib.repr(value)


def _real(name: str, value: object) -> float:
    """``value`` as a float, or :class:`WorkspaceError` unless it is one real number (bools, strings, arrays of
    more than one element and complex numbers are refused; the value may still be NaN or inf)."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise WorkspaceError(f"{name} must be a real number, got {_describe(value)}")
    try:
        return float(value)
    except OverflowError as e:
        raise WorkspaceError(f"{name} must be a real number, got {_describe(value)} (too large)") from e


def _xyz(name: str, xyz: object) -> np.ndarray:
    """``xyz`` as a (3,) float64 array of finite numbers, or :class:`WorkspaceError` naming ``name``."""
    bad = WorkspaceError(f"{name} must be 3 finite numbers (x, y, z) in metres, got {_describe(xyz)}")
    if isinstance(xyz, (str, bytes)) or xyz is None:
        raise bad
    try:
        arr = np.asarray(xyz)
    except (ValueError, TypeError, OverflowError) as e:  # ragged or unconvertible sequences
        raise bad from e
    if arr.shape != (3,) or arr.dtype.kind not in "iuf":
        raise bad
    p = arr.astype(np.float64)
    if not np.all(np.isfinite(p)):
        raise bad
    return p


#: Straight segments of an arc carry (:meth:`Robot.pick_place` with ``arc=True``).
ARC_POINTS = 12


def carry_path(start_xyz: np.ndarray, end_xyz: np.ndarray, lift_m: float, arc: bool = False) -> np.ndarray:
    """(N, 3) waypoints of a pick-and-place carry from ``start_xyz`` to ``end_xyz``: a box (straight up to
    ``lift_m`` above the higher end, across, down) or an arc (a half-ellipse in the vertical plane through both ends,
    ``lift_m`` above their midpoint at the top, :data:`ARC_POINTS` segments; with ``lift_m`` half the distance it is
    a semicircle, every point as far from the midpoint as the ends are)."""
    start, end = np.asarray(start_xyz, np.float64), np.asarray(end_xyz, np.float64)
    if arc:
        theta = np.linspace(0.0, np.pi, ARC_POINTS + 1)[:, None]
        mid, half = 0.5 * (start + end), 0.5 * (start - end)
        return mid + half * np.cos(theta) + np.array([0.0, 0.0, float(lift_m)]) * np.sin(theta)
    carry_z = max(start[2], end[2]) + float(lift_m)
    return np.array([start, (start[0], start[1], carry_z), (end[0], end[1], carry_z), end])


@dataclass(frozen=True)
class Workspace:
    """The box the grippers may visit, the fastest they may move, the highest lift and the longest hold: the one
    place that validates every motion command (pick-and-place, gripper moves, lifts) before anything moves.

    The box is convex, so a straight move between two points inside it stays inside: a path is checked through its
    waypoints (and the start it leaves from).

    Attributes:
        min_xyz_m: (x, y, z) lower corner, metres.
        max_xyz_m: (x, y, z) upper corner, metres.
        max_speed_mps: the fastest allowed Cartesian gripper speed.
        max_lift_m: the highest allowed lift above the pick/place points.
        max_dwell_s: the longest a gripper move may hold still at its end.
        min_gripper_separation_m: the closest the two grippers may come during a two-handed pick-and-place.
    """

    min_xyz_m: tuple[float, float, float] = (-0.6, -0.6, 0.0)
    max_xyz_m: tuple[float, float, float] = (0.6, 0.6, 0.8)
    max_speed_mps: float = 1.0
    max_lift_m: float = 0.5
    max_dwell_s: float = 10.0
    min_gripper_separation_m: float = 0.05

    def check_point(self, name: str, xyz: object) -> np.ndarray:
        """Return ``xyz`` as a (3,) float64 array, or raise :class:`WorkspaceError` naming ``name`` and the axis
        (also for anything that is not 3 finite real numbers: strings, bools, complex, other shapes)."""
        p = _xyz(name, xyz)
        for axis, value, lo, hi in zip("xyz", p, self.min_xyz_m, self.max_xyz_m, strict=True):
            if value < lo or value > hi:
                raise WorkspaceError(
                    f"{name} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside the workspace: "
                    f"{axis}={value:.3f} not in [{lo:.3f}, {hi:.3f}]"
                )
        return p

    def check_speed(self, speed_mps: object) -> float:
        """Return the speed as a float in ``(0, max_speed_mps]``, or raise :class:`WorkspaceError`."""
        v = _real("speed_mps", speed_mps)
        if not np.isfinite(v) or v <= 0 or v > self.max_speed_mps:
            raise WorkspaceError(f"speed {v} m/s outside (0, {self.max_speed_mps}] m/s")
        return v

    def check_lift(self, lift_m: object) -> float:
        """Return the lift as a float in ``[0, max_lift_m]``, or raise :class:`WorkspaceError`."""
        v = _real("lift_m", lift_m)
        if not np.isfinite(v) or v < 0 or v > self.max_lift_m:
            raise WorkspaceError(f"lift_m={v} outside [0, {self.max_lift_m}] m")
        return v

    def check_path(self, name: str, waypoints_xyz: object, speed_mps: object) -> np.ndarray:
        """A straight-line path through ``waypoints_xyz`` (N, 3) metres at ``speed_mps``: every waypoint inside the
        box (so every segment is) and the speed in range.

        Returns:
            (N, 3) float64 waypoints.

        Raises:
            WorkspaceError: naming ``name``, the waypoint and the axis, or the speed.
        """
        if isinstance(waypoints_xyz, (str, bytes)):
            raise WorkspaceError(f"{name} must be (N, 3) waypoints in metres, got {_describe(waypoints_xyz)}")
        try:
            arr = np.asarray(waypoints_xyz)
        except (ValueError, TypeError, OverflowError) as e:
            raise WorkspaceError(f"{name} must be (N, 3) waypoints in metres, got {_describe(waypoints_xyz)}") from e
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
            raise WorkspaceError(f"{name} must be (N, 3) waypoints in metres, got {_describe(waypoints_xyz)}")
        out = np.stack([self.check_point(f"{name} waypoint {i}", p) for i, p in enumerate(arr)])
        self.check_speed(speed_mps)
        return out

    def check_pick_place(
        self, pick_xyz: object, place_xyz: object, lift_m: object, speed_mps: object
    ) -> tuple[np.ndarray, np.ndarray]:
        """The safety check of a pick-and-place: every waypoint inside the box, lift and speed in range.

        Args:
            pick_xyz: (3,) metres.
            place_xyz: (3,) metres.
            lift_m: height of the carry above the higher of the two points.
            speed_mps: the commanded gripper speed.

        Returns:
            ``(pick (3,), place (3,))`` as float64 arrays.

        Raises:
            WorkspaceError: naming the offending point or value.
        """
        pick = self.check_point("pick_xyz", pick_xyz)
        place = self.check_point("place_xyz", place_xyz)
        lift = self.check_lift(lift_m)
        self.check_speed(speed_mps)
        carry_z = max(pick[2], place[2]) + lift
        self.check_point("lifted pick waypoint", (pick[0], pick[1], carry_z))
        self.check_point("lifted place waypoint", (place[0], place[1], carry_z))
        return pick, place

    def check_gripper_moves(
        self, targets_xyz: object, current_xyz: Mapping[int, np.ndarray], speed_mps: object, dwell_s: object = 0.0
    ) -> dict[int, np.ndarray]:
        """The safety check of a gripper move (one or both grippers, straight lines, arriving together).

        Args:
            targets_xyz: ``{gripper index: (3,) metres}``, a non-empty mapping.
            current_xyz: ``{gripper index: (3,) metres}`` where every gripper of the robot is now (the keys are the
                robot's grippers).
            speed_mps: the commanded gripper speed.
            dwell_s: how long the grippers hold still at the targets, in ``[0, max_dwell_s]``.

        Returns:
            ``{gripper: target (3,) float64}``.

        Raises:
            WorkspaceError: for a gripper the robot does not have, a start or target outside the box, a speed or
                dwell out of range, or anything that is not such a mapping.
        """
        if not isinstance(targets_xyz, Mapping) or not targets_xyz:
            raise WorkspaceError(
                f"targets_xyz must map gripper indices {sorted(current_xyz)} to (x, y, z) metres, got "
                f"{_describe(targets_xyz)}"
            )
        out: dict[int, np.ndarray] = {}
        for g, target in targets_xyz.items():
            if isinstance(g, (bool, np.bool_)) or not isinstance(g, (int, np.integer)) or int(g) not in current_xyz:
                raise WorkspaceError(f"gripper {_describe(g)} is not one of the robot's grippers {sorted(current_xyz)}")
            out[int(g)] = self.check_point(f"gripper {int(g)} target", target)
        for g in out:
            self.check_point(f"gripper {g} start", current_xyz[g])
        self.check_speed(speed_mps)
        dwell = _real("dwell_s", dwell_s)
        if not np.isfinite(dwell) or dwell < 0 or dwell > self.max_dwell_s:
            raise WorkspaceError(f"dwell_s={dwell} outside [0, {self.max_dwell_s}] s")
        return out


@runtime_checkable
class Robot(Protocol):
    """What the policy needs from a robot, simulated or real."""

    workspace: Workspace

    def observe(self, camera: str = "top") -> Observation:
        """Capture one frame from the named camera."""
        ...

    def pick_place(self, pick_xyz: np.ndarray, place_xyz: np.ndarray, lift_m: float = 0.1, arc: bool = False) -> None:
        """Grasp the cloth at ``pick_xyz``, carry it ``lift_m`` above, lay it down at ``place_xyz``: up, across and
        down, or with ``arc`` along a half-ellipse ``lift_m`` high in the middle (a flap flipped over its fold line).

        Implementations call :meth:`Workspace.check_pick_place` before moving.
        """
        ...

    def pick_place_pair(
        self, picks_xyz: np.ndarray, places_xyz: np.ndarray, lifts_m: Sequence[float], arc: bool = False
    ) -> None:
        """Both grippers at once: gripper ``k`` grasps at ``picks_xyz[k]`` (2, 3) and lays the cloth at
        ``places_xyz[k]`` along :func:`carry_path` ``lifts_m[k]`` high, the two in step, arriving together.

        Implementations call :meth:`Workspace.check_pick_place` for each and keep the grippers
        :attr:`Workspace.min_gripper_separation_m` apart, before moving.
        """
        ...

    def move_grippers(self, targets_xyz: Mapping[int, np.ndarray], speed_mps: float) -> None:
        """The two-gripper command: move grippers (``{index: (3,) metres}``, one or both) in straight lines so
        that they arrive together, carrying whatever they hold (a garment held up by both grippers, as in the
        ``hanging`` scene, moves with them).

        Implementations call :meth:`Workspace.check_gripper_moves` before moving.
        """
        ...

    def reset(self, state: str = "flat") -> None:
        """Bring the garment into a named initial state (a simulator) or ask the operator to (a real robot)."""
        ...
