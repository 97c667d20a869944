"""The interactive workspace: spheres around the planned path that the end effector must stay inside.

Chance et al. surround the planned path with spheres; an end effector outside all of them means the motion went
somewhere it was not planned to go (pushed by the user, dragged by a snagged garment, a controller fault), and
the motion is interrupted. :class:`InteractiveWorkspace` holds the spheres (one per waypoint, all of one radius)
and :meth:`InteractiveWorkspace.check` raises :class:`WorkspaceInterrupt` for a point outside their union.
The spheres overlap (a radius above half the waypoint spacing), so their union is a tube around the path with no
gaps between waypoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cml.classic.arm_dressing.planner import Plan
from cml.errors import UserError

__all__ = ["InteractiveWorkspace", "WorkspaceInterrupt"]


class WorkspaceInterrupt(RuntimeError):
    """The end effector left the interactive workspace; the motion stops."""


@dataclass(frozen=True)
class InteractiveWorkspace:
    """Spheres ``centres_m (N, 3)`` of radius ``radius_m``."""

    centres_m: np.ndarray
    radius_m: float

    def __post_init__(self) -> None:
        c = np.asarray(self.centres_m)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) == 0 or not np.all(np.isfinite(c)):
            raise UserError(f"workspace centres must be a non-empty finite (N, 3) array, got shape {c.shape}")
        if not self.radius_m > 0:
            raise UserError(f"workspace radius must be positive, got {self.radius_m}")

    @classmethod
    def around(cls, plan: Plan, radius_m: float = 0.06) -> InteractiveWorkspace:
        """Spheres on every waypoint of ``plan``; ``radius_m`` must exceed half the waypoint spacing so the union
        has no gaps."""
        gaps = np.linalg.norm(np.diff(plan.waypoints_m, axis=0), axis=1)
        if len(gaps) and radius_m <= 0.5 * float(gaps.max()):
            raise UserError(f"workspace radius {radius_m} m leaves gaps between waypoints {gaps.max():.3f} m apart")
        return cls(np.array(plan.waypoints_m), float(radius_m))

    def distance_outside(self, point_m: np.ndarray) -> float:
        """How far ``point_m (3,)`` is outside the union (<= 0 inside; ``inf`` for a non-finite point)."""
        p = np.asarray(point_m, np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            return float("inf")
        return float(np.min(np.linalg.norm(self.centres_m - p, axis=1))) - self.radius_m

    def contains(self, point_m: np.ndarray) -> bool:
        return self.distance_outside(point_m) <= 0.0

    def check(self, point_m: np.ndarray, what: str = "end effector") -> None:
        """Raise :class:`WorkspaceInterrupt` when ``point_m`` is outside every sphere."""
        out = self.distance_outside(point_m)
        if out > 0.0:
            p = np.asarray(point_m, np.float64).ravel()
            raise WorkspaceInterrupt(
                f"{what} at {np.round(p, 3).tolist()} m is {out:.3f} m outside the interactive workspace "
                f"(spheres of {self.radius_m} m around the plan): motion interrupted"
            )
