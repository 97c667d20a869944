"""The robot protocol shared by the simulator and the real-robot side, and the one safety check.

Every command a robot executes goes through :meth:`Workspace.check_pick_place` first: a point outside the
workspace box, a lift that leaves it, or a speed above the limit raises :class:`WorkspaceError` (a
``ValueError``) that names the offending point *before anything moves*.

Frames: world coordinates in metres, ``z`` up, the table top at ``z = 0``. Camera extrinsics map world to the
OpenCV camera frame (``x`` right, ``y`` down, ``z`` forward); pixel coordinates have integer values at pixel
centres. The camera math (projection, back-projection onto the table, homographies) is :mod:`cml.robot.geometry`.
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class Workspace:
    """The box the gripper may visit and the fastest it may move.

    Attributes:
        min_xyz_m: (x, y, z) lower corner, metres.
        max_xyz_m: (x, y, z) upper corner, metres.
        max_speed_mps: the fastest allowed Cartesian gripper speed.
        max_lift_m: the highest allowed lift above the pick/place points.
    """

    min_xyz_m: tuple[float, float, float] = (-0.6, -0.6, 0.0)
    max_xyz_m: tuple[float, float, float] = (0.6, 0.6, 0.8)
    max_speed_mps: float = 1.0
    max_lift_m: float = 0.5

    def check_point(self, name: str, xyz: np.ndarray | tuple[float, ...]) -> np.ndarray:
        """Return ``xyz`` as a (3,) float64 array, or raise :class:`WorkspaceError` naming ``name`` and the axis."""
        p = np.asarray(xyz, np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise WorkspaceError(f"{name} must be 3 finite numbers (x, y, z) in metres, got {np.asarray(xyz).tolist()}")
        for axis, value, lo, hi in zip("xyz", p, self.min_xyz_m, self.max_xyz_m, strict=True):
            if value < lo or value > hi:
                raise WorkspaceError(
                    f"{name} ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside the workspace: "
                    f"{axis}={value:.3f} not in [{lo:.3f}, {hi:.3f}]"
                )
        return p

    def check_pick_place(
        self, pick_xyz: np.ndarray | tuple[float, ...], place_xyz: np.ndarray | tuple[float, ...], lift_m: float,
        speed_mps: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The one safety check for a pick-and-place: every waypoint inside the box, lift and speed in range.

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
        if not np.isfinite(lift_m) or lift_m < 0 or lift_m > self.max_lift_m:
            raise WorkspaceError(f"lift_m={lift_m} outside [0, {self.max_lift_m}] m")
        if not np.isfinite(speed_mps) or speed_mps <= 0 or speed_mps > self.max_speed_mps:
            raise WorkspaceError(f"speed {speed_mps} m/s outside (0, {self.max_speed_mps}] m/s")
        carry_z = max(pick[2], place[2]) + lift_m
        self.check_point("lifted pick waypoint", (pick[0], pick[1], carry_z))
        self.check_point("lifted place waypoint", (place[0], place[1], carry_z))
        return pick, place


@runtime_checkable
class Robot(Protocol):
    """What the policy needs from a robot, simulated or real."""

    workspace: Workspace

    def observe(self, camera: str = "top") -> Observation:
        """Capture one frame from the named camera."""
        ...

    def pick_place(self, pick_xyz: np.ndarray, place_xyz: np.ndarray, lift_m: float = 0.1) -> None:
        """Grasp the cloth at ``pick_xyz``, carry it ``lift_m`` above, lay it down at ``place_xyz``.

        Implementations call :meth:`Workspace.check_pick_place` before moving.
        """
        ...

    def reset(self, state: str = "flat") -> None:
        """Bring the garment into a named initial state (a simulator) or ask the operator to (a real robot)."""
        ...
