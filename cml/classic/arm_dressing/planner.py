"""Waypoints for pulling a sleeve from the hand to the shoulder, from three joint positions (Chance et al.).

The paper's geometry (their eqs. 6-15), world frame in metres with ``z`` up:

- segment lengths ``L_ew = |E - W|`` (forearm) and ``L_se = |S - E|`` (upper arm) from the wrist ``W``, elbow
  ``E`` and shoulder ``S`` of motion capture;
- the forearm's elevation ``theta = arcsin(Z_diff / L_ew)`` with ``Z_diff = z_E - z_W`` (eq. 6), and the angles
  ``beta`` and ``alpha`` of its x-y projection (length ``L_xy = L_ew cos theta``) with the x and y axes:
  ``cos beta = X_diff / L_xy``, ``cos alpha = Y_diff / L_xy`` (eqs. 7-9);
- the hand point ``H`` continues the elbow-to-wrist line past the wrist by ``L_fingers-wrist = 0.13 m``:
  ``H = W - L_fw (cos theta cos beta, cos theta cos alpha, sin theta)`` (eqs. 10-12);
- the start point ``P0`` lies ``L_ref + L_fw`` beyond the wrist on the same line (eqs. 13-15), with ``L_ref``
  less than half the sleeve opening, so the opening surrounds the fingertips before the arm enters it;
- waypoints run ``P0 -> H -> W -> E -> S``, sampled every ``spacing_m``; the end effector's orientation at each
  waypoint is perpendicular to the path (its x axis along the path, its z axis the world's down direction with
  the along-path part removed), as a quaternion ``(w, x, y, z)`` (MuJoCo's order). Around a corner the path
  direction is averaged over ``blend_m`` either side, so the orientation turns smoothly.

A vertical forearm has no x-y projection: ``beta`` and ``alpha`` are then undefined and taken as 90 deg (their
cosines 0), which keeps eqs. 10-15 exact.

The key points are where the sleeve opening's *centre* goes (:attr:`Plan.axis_m`). The gripper holds the top of
the rim, so each gripper waypoint lies ``rim_offset_m`` (the opening's radius) above that centre along the
gripper's own ``-z`` (up, perpendicular to the path); a gripper following the waypoints with their orientations
carries the opening's centre along the arm's axis. Corrections from the user and re-planning offsets move the
centre path: a correction moves the start, hand and wrist points (the user corrects where the sleeve is around the
hand) and the path re-joins the measured elbow and shoulder; a re-planning offset shifts the whole rest of the path.

Bad input is refused before any waypoint exists (:class:`PlanError`): a missing joint, a NaN or infinite
coordinate, segment lengths no human arm has, a pose the robot cannot reach.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from cml.errors import UserError

__all__ = [
    "JOINT_NAMES",
    "ArmJoints",
    "Plan",
    "PlanError",
    "PlannerConfig",
    "ProjectionAngles",
    "Reach",
    "hand_point",
    "plan_dressing",
    "projection_angles",
    "quaternion_from_matrix",
    "start_point",
]

#: The joints a plan needs, as motion capture names them.
JOINT_NAMES: tuple[str, ...] = ("shoulder", "elbow", "wrist")

#: The paper's wrist-to-fingertip length ``L_fingers-wrist`` (metres).
FINGERS_WRIST_M = 0.13

#: Key points of a plan, in path order.
KEY_POINTS: tuple[str, ...] = ("start", "hand", "wrist", "elbow", "shoulder")


class PlanError(UserError):
    """The joint positions or the pose cannot give a safe plan; the arm does not move."""


def _point(name: str, value: object) -> np.ndarray:
    try:
        p = np.asarray(value, np.float64)
    except (TypeError, ValueError) as e:
        raise PlanError(f"joint {name!r} must be 3 numbers (x, y, z) in metres, got {value!r}") from e
    if p.shape != (3,):
        raise PlanError(f"joint {name!r} must be 3 numbers (x, y, z) in metres, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise PlanError(f"joint {name!r} has a non-finite coordinate {p.tolist()} (lost motion-capture marker?)")
    return p


@dataclass(frozen=True)
class ArmJoints:
    """Shoulder, elbow and wrist of the arm to dress, each (3,) world metres."""

    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray

    @classmethod
    def from_mapping(cls, joints: Mapping[str, object] | None) -> ArmJoints:
        """Validated joints from ``{"shoulder": xyz, "elbow": xyz, "wrist": xyz}`` (extra keys are ignored).

        Raises:
            PlanError: for a missing joint, a value that is not 3 numbers, or a NaN/inf coordinate.
        """
        if joints is None:
            raise PlanError("no joint positions (motion capture gave nothing)")
        missing = [n for n in JOINT_NAMES if n not in joints or joints[n] is None]
        if missing:
            raise PlanError(f"missing joint position(s) {missing}; a plan needs {list(JOINT_NAMES)}")
        return cls(*(_point(n, joints[n]) for n in JOINT_NAMES))

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"shoulder": self.shoulder, "elbow": self.elbow, "wrist": self.wrist}


@dataclass(frozen=True)
class ProjectionAngles:
    """The paper's forearm angles (radians) and segment lengths (metres)."""

    theta_rad: float
    beta_rad: float
    alpha_rad: float
    forearm_m: float
    upper_arm_m: float

    def direction(self) -> np.ndarray:
        """(3,) unit vector from the wrist towards the elbow: ``(cos t cos b, cos t cos a, sin t)``."""
        ct = math.cos(self.theta_rad)
        return np.array([ct * math.cos(self.beta_rad), ct * math.cos(self.alpha_rad), math.sin(self.theta_rad)])


def projection_angles(joints: ArmJoints) -> ProjectionAngles:
    """``theta``, ``beta``, ``alpha`` and the two segment lengths of eqs. 6-9.

    Raises:
        PlanError: when the wrist and elbow (or elbow and shoulder) coincide.
    """
    d = joints.elbow - joints.wrist
    l_ew = float(np.linalg.norm(d))
    l_se = float(np.linalg.norm(joints.shoulder - joints.elbow))
    if l_ew < 1e-6 or l_se < 1e-6:
        raise PlanError(f"degenerate arm: forearm {l_ew:.4f} m, upper arm {l_se:.4f} m (coincident joints)")
    theta = math.asin(float(np.clip(d[2] / l_ew, -1.0, 1.0)))
    l_xy = l_ew * math.cos(theta)
    if l_xy < 1e-9:
        beta = alpha = math.pi / 2  # vertical forearm: no projection, cosines 0
    else:
        beta = math.acos(float(np.clip(d[0] / l_xy, -1.0, 1.0)))
        alpha = math.acos(float(np.clip(d[1] / l_xy, -1.0, 1.0)))
    return ProjectionAngles(theta, beta, alpha, l_ew, l_se)


def hand_point(joints: ArmJoints, fingers_wrist_m: float = FINGERS_WRIST_M) -> np.ndarray:
    """(3,) the hand point of eqs. 10-12: ``fingers_wrist_m`` beyond the wrist, away from the elbow."""
    return joints.wrist - fingers_wrist_m * projection_angles(joints).direction()


def start_point(joints: ArmJoints, l_ref_m: float, fingers_wrist_m: float = FINGERS_WRIST_M) -> np.ndarray:
    """(3,) the start point of eqs. 13-15: ``l_ref_m + fingers_wrist_m`` beyond the wrist."""
    return joints.wrist - (l_ref_m + fingers_wrist_m) * projection_angles(joints).direction()


def quaternion_from_matrix(r: np.ndarray) -> np.ndarray:
    """Rotation matrix ``r (3, 3)`` (columns: the frame's axes) -> unit quaternion ``(w, x, y, z)``, ``w >= 0``."""
    m = np.asarray(r, np.float64)
    tr = float(np.trace(m))
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-12))
        q = np.empty(4)
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions ``(w, x, y, z)`` at ``u`` in [0, 1] (shortest way round)."""
    a, b = np.asarray(q0, np.float64), np.asarray(q1, np.float64)
    dot = float(a @ b)
    if dot < 0:
        b, dot = -b, -dot
    if dot > 0.9995:
        q = a + u * (b - a)
    else:
        w = math.acos(dot)
        q = (math.sin((1 - u) * w) * a + math.sin(u * w) * b) / math.sin(w)
    return q / np.linalg.norm(q)


def _frame(tangent: np.ndarray) -> np.ndarray:
    """(3, 3) gripper axes as columns: x along ``tangent``, z towards world down with the along-path part removed."""
    x = tangent / np.linalg.norm(tangent)
    down = np.array([0.0, 0.0, -1.0])
    z = down - (down @ x) * x
    if np.linalg.norm(z) < 1e-6:  # a vertical path: point the fingers along world x instead
        z = np.array([1.0, 0.0, 0.0]) - x[0] * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass(frozen=True)
class Reach:
    """Where the robot can put its end effector: a ball around its shoulder, inside a box.

    Attributes:
        base_m: (x, y, z) the robot arm's shoulder.
        max_reach_m: the farthest the end effector gets from ``base_m``.
        min_reach_m: the closest (the arm folds no tighter).
    """

    base_m: tuple[float, float, float] = (0.0, -0.75, 1.0)
    max_reach_m: float = 1.05
    min_reach_m: float = 0.15

    def check(self, points_m: np.ndarray, what: str = "waypoint") -> None:
        """Raise :class:`PlanError` naming the first point of ``points_m (N, 3)`` out of reach."""
        d = np.linalg.norm(np.asarray(points_m) - np.asarray(self.base_m), axis=1)
        bad = np.flatnonzero((d > self.max_reach_m) | (d < self.min_reach_m))
        if bad.size:
            p = points_m[bad[0]]
            raise PlanError(
                f"unreachable pose: {what} {int(bad[0])} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is "
                f"{d[bad[0]]:.3f} m from the robot's base (reach {self.min_reach_m}-{self.max_reach_m} m)"
            )


@dataclass(frozen=True)
class PlannerConfig:
    """The planner's parameters (metres).

    Attributes:
        fingers_wrist_m: the paper's ``L_fingers-wrist``.
        l_ref_m: the paper's ``L_ref``, less than half the sleeve opening.
        sleeve_opening_m: the opening's diameter.
        rim_offset_m: the gripper above the opening's centre (it holds the rim's top).
        spacing_m: distance between successive waypoints.
        blend_m: the orientation turns over this arc length either side of a corner.
        forearm_range_m: forearm lengths accepted as a human arm's.
        upper_arm_range_m: upper-arm lengths accepted.
        reach: where the robot can go.
    """

    fingers_wrist_m: float = FINGERS_WRIST_M
    l_ref_m: float = 0.05
    sleeve_opening_m: float = 0.15
    rim_offset_m: float = 0.075
    spacing_m: float = 0.02
    blend_m: float = 0.05
    forearm_range_m: tuple[float, float] = (0.15, 0.45)
    upper_arm_range_m: tuple[float, float] = (0.18, 0.50)
    reach: Reach = field(default_factory=Reach)

    def __post_init__(self) -> None:
        if not 0 < self.l_ref_m < 0.5 * self.sleeve_opening_m:
            raise UserError(
                f"l_ref_m={self.l_ref_m} must be positive and less than half the sleeve opening "
                f"({0.5 * self.sleeve_opening_m} m)"
            )
        if not self.spacing_m > 0:
            raise UserError(f"spacing_m must be positive, got {self.spacing_m}")


@dataclass(frozen=True)
class Plan:
    """A dressing path.

    Attributes:
        waypoints_m: (N, 3) end-effector positions, path order.
        quaternions: (N, 4) orientations ``(w, x, y, z)``, perpendicular to the path.
        arc_m: (N,) distance along the path from the first waypoint.
        segment: (N,) index of the path segment each waypoint lies on (``0`` start->hand ... ``3`` elbow->shoulder
            for a fresh plan; re-planned paths number their own pieces).
        key_points: the named points of the plan (``start``, ``hand``, ``wrist``, ``elbow``, ``shoulder``) on the
            arm's axis, before the rim offset and corrections.
        offset_m: (3,) the user's corrections (added to the start, hand and wrist) plus the re-planning offsets
            (added to the whole rest of the path).
        joints: the joint positions the plan was made from.
        axis_m: (N, 3) where the opening's centre goes at each waypoint (the gripper is ``rim_offset_m`` above it,
            perpendicular to the path).
        tangents: (N, 3) the unit path direction each orientation was made from.
    """

    waypoints_m: np.ndarray
    quaternions: np.ndarray
    arc_m: np.ndarray
    segment: np.ndarray
    key_points: dict[str, np.ndarray]
    offset_m: np.ndarray
    joints: ArmJoints
    axis_m: np.ndarray
    tangents: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.arc_m[-1])

    def point_at(self, s_m: float) -> np.ndarray:
        """(3,) the path's point at arc length ``s_m`` (clamped to the path)."""
        s = float(np.clip(s_m, 0.0, self.length_m))
        return np.array([np.interp(s, self.arc_m, self.waypoints_m[:, k]) for k in range(3)])

    def quaternion_at(self, s_m: float) -> np.ndarray:
        """(4,) the orientation at arc length ``s_m``: spherical interpolation between the neighbouring waypoints."""
        s = float(np.clip(s_m, 0.0, self.length_m))
        i = min(int(np.searchsorted(self.arc_m, s, side="right")) - 1, len(self.arc_m) - 2)
        if i < 0:
            return np.array(self.quaternions[0])
        span = float(self.arc_m[i + 1] - self.arc_m[i])
        return slerp(self.quaternions[i], self.quaternions[i + 1], (s - float(self.arc_m[i])) / max(span, 1e-12))

    def axis_at(self, s_m: float) -> np.ndarray:
        """(3,) the opening centre's point at the gripper's arc length ``s_m``."""
        s = float(np.clip(s_m, 0.0, self.length_m))
        return np.array([np.interp(s, self.arc_m, self.axis_m[:, k]) for k in range(3)])

    def index_at(self, s_m: float) -> int:
        """The waypoint at or after arc length ``s_m``."""
        return min(int(np.searchsorted(self.arc_m, s_m - 1e-12)), len(self.arc_m) - 1)


def sample_polyline(corners: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``corners (K, 3)`` -> ``(points (N, 3), arc (N,), segment (N,))`` every ``<= spacing_m``, corners kept."""
    pts, seg = [corners[0]], [0]
    for i in range(len(corners) - 1):
        a, b = corners[i], corners[i + 1]
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / spacing_m)))
        for j in range(1, n + 1):
            pts.append(a + (b - a) * (j / n))
            seg.append(i)
    p = np.asarray(pts)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    return p, arc, np.asarray(seg, np.int64)


def smoothed_tangents(points: np.ndarray, arc_m: np.ndarray, blend_m: float) -> np.ndarray:
    """(N, 3) unit path directions of the polyline ``points (N, 3)``: the mean direction of the segments within
    ``blend_m`` (arc length) of each point, so the orientation turns over ``2 blend_m`` around a corner instead of
    jumping at it (``blend_m = 0``: each point's outgoing segment, the last its incoming one)."""
    seg = np.diff(points, axis=0)
    unit = seg / np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-12)
    mid = 0.5 * (arc_m[1:] + arc_m[:-1])
    out = np.empty_like(points)
    for i, s in enumerate(arc_m):
        near = np.abs(mid - s) <= blend_m
        t = unit[near].sum(axis=0) if blend_m > 0 and near.any() else unit[min(i, len(unit) - 1)]
        out[i] = t / max(float(np.linalg.norm(t)), 1e-12)
    return out


def orientations(tangents: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions ``(w, x, y, z)`` of the gripper frames of unit path directions ``tangents (N, 3)``."""
    return np.stack([quaternion_from_matrix(_frame(t)) for t in tangents])


def path_from_axis(
    axis_points: np.ndarray, segment: np.ndarray, config: PlannerConfig, joints: ArmJoints,
    key_points: dict[str, np.ndarray], offset_m: np.ndarray, tangents: np.ndarray | None = None,
) -> Plan:  # fmt: skip
    """A :class:`Plan` whose opening centre follows ``axis_points (N, 3)``: orientations from the smoothed path
    direction (or from ``tangents (N, 3)`` when given: a re-planned path keeps the orientation it had while it
    backs off), the gripper ``rim_offset_m`` above the centre along each frame's ``-z``; checked against the
    robot's reach."""
    pts = np.asarray(axis_points, np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    tan = smoothed_tangents(pts, arc, config.blend_m) if tangents is None else np.asarray(tangents, np.float64)
    quats = orientations(tan)
    up = np.stack([-_frame_from_quaternion(q)[:, 2] for q in quats])
    grip = pts + config.rim_offset_m * up
    config.reach.check(grip)
    g_arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(grip, axis=0), axis=1))])
    return Plan(grip, quats, g_arc, np.asarray(segment, np.int64), key_points, np.asarray(offset_m, np.float64),
                joints, pts, tan)  # fmt: skip


def _frame_from_quaternion(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix (columns: the frame's axes) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def plan_dressing(
    joints: ArmJoints | Mapping[str, object] | None,
    config: PlannerConfig | None = None,
    correction_m: np.ndarray | None = None,
) -> Plan:
    """The dressing path ``start -> hand -> wrist -> elbow -> shoulder`` from joint positions.

    Args:
        joints: the arm's joints (an :class:`ArmJoints` or a mapping with ``shoulder``, ``elbow``, ``wrist``).
        config: planner parameters (defaults: :class:`PlannerConfig`).
        correction_m: (3,) world offset of the user's voice corrections: it moves the start, hand and wrist
            points (where the user says the sleeve should be around the hand); the path then runs on to the elbow
            and shoulder as motion capture measured them.

    Raises:
        PlanError: for missing or non-finite joints, segment lengths outside the human ranges, or a waypoint the
            robot cannot reach. Nothing is returned, so nothing moves.
    """
    cfg = config or PlannerConfig()
    j = joints if isinstance(joints, ArmJoints) else ArmJoints.from_mapping(joints)
    ang = projection_angles(j)
    for name, value, (lo, hi) in (("forearm", ang.forearm_m, cfg.forearm_range_m),
                                  ("upper arm", ang.upper_arm_m, cfg.upper_arm_range_m)):  # fmt: skip
        if not lo <= value <= hi:
            raise PlanError(f"{name} length {value:.3f} m is outside {lo}-{hi} m: the joint positions are wrong")
    corr = np.zeros(3) if correction_m is None else _point("correction", correction_m)
    keys = {
        "start": start_point(j, cfg.l_ref_m, cfg.fingers_wrist_m),
        "hand": hand_point(j, cfg.fingers_wrist_m),
        "wrist": j.wrist,
        "elbow": j.elbow,
        "shoulder": j.shoulder,
    }
    moved = {"start": corr, "hand": corr, "wrist": corr}
    corners = np.stack([keys[k] + moved.get(k, 0.0) for k in KEY_POINTS])
    pts, _, seg = sample_polyline(corners, cfg.spacing_m)
    return path_from_axis(pts, seg, cfg, j, keys, corr)
