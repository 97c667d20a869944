"""Executing a dressing plan in the simulated scene, the ground truth of a run, and the paper's whole strategy.

:func:`execute` moves the mocap target along a :class:`~cml.classic.arm_dressing.planner.Plan` at the speed law's
speed (distance from the target to the user's head and torso as motion capture reports them), steps the physics,
and records one sample per control step (100 Hz): the gripper's accelerometer and gyroscope (clean, in its own
frame), the wrist force, the gripper's and the target's positions, and the ground truth. Every control step the
gripper's actual position passes the interactive workspace (:class:`~.workspace.InteractiveWorkspace`), and an
optional ``monitor`` (the live failure detector) may stop the motion.

Ground truth (from the simulator only):

- **snag**: the total contact force between the sleeve and the mannequin exceeds :attr:`ExecConfig.snag_force_n`
  for at least :attr:`ExecConfig.snag_min_s` (the body holds the garment back); its onset is the first sample
  of that stretch;
- **success** (:func:`sleeve_state`): the armhole's centre lies around the upper arm (closer to its axis than the
  armhole's radius) within :data:`SHOULDER_TOLERANCE_M` of the shoulder, and the cuff's centre lies around the
  forearm or hand (the hand came out through the cuff).

:func:`dress` is the strategy of the paper: plan from the noisy joints, optionally let the (simulated) user correct
the start by voice, execute with the gyroscope detector, and after a detected failure back off 0.05 m and try the
offsets (up, then towards the thumb) until an attempt reaches the shoulder or the attempts run out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np

from cml.classic.arm_dressing.planner import ArmJoints, Plan, PlanError, PlannerConfig, plan_dressing
from cml.classic.arm_dressing.scene import DressingScene
from cml.classic.arm_dressing.speed import SpeedLaw
from cml.classic.arm_dressing.workspace import InteractiveWorkspace, WorkspaceInterrupt
from cml.robot.interface import Workspace
from cml.robot.sim.tube import equality_force

__all__ = [
    "SHOULDER_TOLERANCE_M",
    "Tracking",
    "ExecConfig",
    "Trace",
    "UserBody",
    "execute",
    "quat_mul",
    "sleeve_state",
    "snag_onset",
]

#: The armhole must end within this distance of the shoulder (along the upper arm) for a success.
SHOULDER_TOLERANCE_M = 0.12

#: The reason of a motion the speed law brought to a halt (the end effector reached ``d_stop`` of the user).
STOPPED_BY_SPEED_LAW = "speed law: at the user"

Monitor = Callable[[int, Mapping[str, np.ndarray]], str | None]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions ``(w, x, y, z)``."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])  # fmt: skip


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """``(distance from p to segment ab, position of its foot along ab in [0, 1])``."""
    ab = b - a
    u = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + u * ab))), u


@dataclass(frozen=True)
class UserBody:
    """The body parts the speed law keeps the end effector from, around the motion-capture points ``neck`` and
    ``pelvis``: a head sphere and a torso capsule (metres)."""

    head_above_neck_m: float = 0.14
    head_radius_m: float = 0.10
    torso_radius_m: float = 0.14

    def distance(self, point_m: np.ndarray, joints: Mapping[str, np.ndarray]) -> float:
        """Distance from ``point_m`` to the head or torso surface (<= 0 inside); ``nan`` when a joint is missing."""
        neck, pelvis = joints.get("neck"), joints.get("pelvis")
        if neck is None or pelvis is None or not (np.all(np.isfinite(neck)) and np.all(np.isfinite(pelvis))):
            return math.nan
        p = np.asarray(point_m, np.float64)
        head = float(np.linalg.norm(p - (neck + np.array([0.0, 0.0, self.head_above_neck_m])))) - self.head_radius_m
        torso = _segment_distance(p, pelvis, neck)[0] - self.torso_radius_m
        return min(head, torso)


@dataclass(frozen=True)
class ExecConfig:
    """How a plan is executed and what counts as a snag.

    Attributes:
        control_dt_s: control and sensor period (100 Hz).
        speed: the speed law.
        workspace_radius_m: radius of the interactive workspace's spheres.
        settle_s: hold at the start before moving (the sleeve comes to rest).
        hold_s: hold at the end.
        snag_force_n: sleeve-body contact force above which the body holds the garment (ground truth).
        snag_min_s: for at least this long.
        user: the body model of the speed law.
        robot_workspace: the one motion check of :mod:`cml.robot.interface` (a box around the seated user and the
            fastest allowed speed): every plan passes :meth:`~cml.robot.interface.Workspace.check_path` before the
            gripper moves.
    """

    control_dt_s: float = 0.01
    speed: SpeedLaw = field(default_factory=lambda: SpeedLaw(d_stop_m=0.05, v_max_mps=0.2))
    workspace_radius_m: float = 0.06
    settle_s: float = 0.5
    hold_s: float = 0.3
    snag_force_n: float = 3.0
    snag_min_s: float = 0.05
    user: UserBody = field(default_factory=UserBody)
    robot_workspace: Workspace = field(default_factory=lambda: Workspace(min_xyz_m=(-1.0, -1.2, 0.3),
                                                                         max_xyz_m=(0.6, 0.6, 1.7),
                                                                         max_speed_mps=0.25))  # fmt: skip


@dataclass(frozen=True)
class Tracking:
    """The robot's run-to-run tracking variation: the commanded pose wanders by a smooth random process
    (Ornstein-Uhlenbeck, correlation time ``tau_s``) of ``pos_std_m`` in position and ``rot_std_rad`` about each axis.
    An assumption standing for a real arm's repeatability (Baxter's is about +-5 mm); without it the garment-free
    repeats differ only by sensor noise and the bands are far narrower than a real robot's."""

    pos_std_m: float = 0.003
    rot_std_rad: float = math.radians(0.5)
    tau_s: float = 0.3

    def sample(self, n: int, dt_s: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``(position offsets (n, 3), rotation vectors (n, 3))`` of one run."""
        a = math.exp(-dt_s / self.tau_s)
        out = np.zeros((n, 6))
        x = rng.normal(0.0, 1.0, 6)
        for i in range(n):
            x = a * x + math.sqrt(1 - a * a) * rng.normal(0.0, 1.0, 6)
            out[i] = x
        return out[:, :3] * self.pos_std_m, out[:, 3:] * self.rot_std_rad


def _rotvec_quat(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * v / angle])


@dataclass
class Trace:
    """One executed attempt, one row per control step.

    Attributes:
        t_s: (T,) time since the motion started.
        s_m: (T,) commanded arc length.
        target_m, gripper_m: (T, 3) planned (without tracking variation) and actual gripper positions.
        gyro, accel: (T, 3) clean IMU readings in the gripper frame (rad/s, m/s^2).
        force: (T, 3) clean wrist force, world axes (N).
        contact_n: (T,) magnitude of the summed sleeve-body contact force (ground truth, N).
        stretch: (T,) armhole-to-cuff distance over the sleeve's rest length (ground truth; 0 without a sleeve).
        stopped: why the motion stopped early (``"workspace"``, a monitor's reason), ``None`` when it reached the
            end of the plan.
        stop_index: the sample it stopped at (``T - 1`` when it did not stop).
    """

    t_s: np.ndarray
    s_m: np.ndarray
    target_m: np.ndarray
    gripper_m: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    force: np.ndarray
    contact_n: np.ndarray
    stretch: np.ndarray
    stopped: str | None
    stop_index: int

    def signal(self, sensor: str) -> np.ndarray:
        """(T, 3) the clean reading of ``gyro``, ``accel`` or ``force``."""
        return {"gyro": self.gyro, "accel": self.accel, "force": self.force}[sensor]

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0


def sleeve_contact_force(scene: DressingScene) -> float:
    """Magnitude of the summed contact force between the sleeve and the mannequin now (N)."""
    m, d = scene.model, scene.data
    if scene.tube is None or d.ncon == 0:
        return 0.0
    body = set(scene.body_geoms.tolist())
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if c.geom[0] in body or c.geom[1] in body:
            if c.flex[0] < 0 and c.flex[1] < 0:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            total += np.asarray(c.frame).reshape(3, 3).T @ f6[:3]
    return float(np.linalg.norm(total))


def sleeve_stretch(scene: DressingScene) -> float:
    """Distance between the armhole's and the cuff's centres over the sleeve's length (0 without a sleeve)."""
    if scene.tube is None:
        return 0.0
    v = scene.sleeve_vertices()
    gap = float(np.linalg.norm(v[scene.tube.bottom_rim].mean(axis=0) - v[scene.tube.top_rim].mean(axis=0)))
    return gap / scene.tube.spec.length_m


def _place(scene: DressingScene, pos: np.ndarray, quat: np.ndarray) -> None:
    """Teleport target and gripper (a garment-free scene) to ``pos``/``quat``, at rest."""
    d = scene.data
    d.mocap_pos[scene.target_mocap] = pos
    d.mocap_quat[scene.target_mocap] = quat
    adr = int(scene.model.jnt_qposadr[scene.model.body_jntadr[scene.gripper_body]])
    d.qpos[adr : adr + 3] = pos
    d.qpos[adr + 3 : adr + 7] = quat
    d.qvel[:] = 0.0
    mujoco.mj_forward(scene.model, d)


def execute(
    scene: DressingScene,
    plan: Plan,
    joints_est: Mapping[str, np.ndarray],
    q_ref: np.ndarray,
    config: ExecConfig | None = None,
    monitor: Monitor | None = None,
    speed_scale: float = 1.0,
    max_s: float | None = None,
    disturb: Callable[[float, DressingScene], None] | None = None,
    tracking: tuple[np.ndarray, np.ndarray] | None = None,
) -> Trace:
    """Run ``plan`` in ``scene`` and record it (see the module docstring).

    Raises:
        WorkspaceError: from the robot's one motion check (a waypoint outside its box, a speed above its limit),
            before anything moves.

    Args:
        scene: the scene; a garment-free one is first placed at the plan's start pose.
        plan: the path; the gripper's commanded offset from the path is ``scene.gripper_offset_m`` (the plan's rim
            offset puts the waypoints where the gripper goes, so none is added here).
        joints_est: motion-capture joints (``neck``, ``pelvis`` for the speed law).
        q_ref: the plan orientation the scene was built in (the first plan's first quaternion).
        config: execution settings.
        monitor: called with ``(sample index, {"gyro", "accel", "force"} clean readings)``; a string it returns
            stops the motion with that reason.
        speed_scale: multiplies the commanded speed (the nominal repeats' controller variation).
        max_s: stop commanding at this arc length (default: the plan's end).
        disturb: called before every control step with the time since the motion started (an injected snag
            applies its force through ``scene.data.xfrc_applied`` here).
        tracking: ``(position offsets (n, 3), rotation vectors (n, 3))`` added to the command at each control step
            (:meth:`Tracking.sample`; the last row holds beyond ``n``).
    """
    cfg = config or ExecConfig()
    cfg.robot_workspace.check_path("dressing plan", plan.waypoints_m, cfg.speed.v_max_mps * speed_scale)
    m, d = scene.model, scene.data
    dt = cfg.control_dt_s
    sub = max(1, int(round(dt / m.opt.timestep)))
    q_inv = quat_conj(np.asarray(q_ref, np.float64))
    end = plan.length_m if max_s is None else min(plan.length_m, max_s)
    if scene.tube is None:
        _place(scene, plan.waypoints_m[0], quat_mul(plan.quaternion_at(0.0), q_inv))
    for _ in range(int(round(cfg.settle_s / m.opt.timestep))):
        mujoco.mj_step(m, d)
    ws = InteractiveWorkspace.around(plan, cfg.workspace_radius_m)
    rows: dict[str, list] = {k: [] for k in ("t", "s", "target", "gripper", "gyro", "accel", "force", "contact",
                                             "stretch")}
    s, t, hold_left = 0.0, 0.0, int(round(cfg.hold_s / dt))
    stopped: str | None = None
    a_adr, g_adr = scene.sensor_adr["accelerometer"], scene.sensor_adr["gyro"]
    while True:
        target = plan.point_at(s)
        v = float(cfg.speed.speed(cfg.user.distance(target, joints_est))) * speed_scale
        if s < end:
            s = min(end, s + v * dt)
        elif hold_left <= 0:
            break
        else:
            hold_left -= 1
        if disturb is not None:
            disturb(t, scene)
        k = len(rows["t"])
        pos, quat = plan.point_at(s), quat_mul(plan.quaternion_at(s), q_inv)
        if tracking is not None:
            j = min(k, len(tracking[0]) - 1)
            pos, quat = pos + tracking[0][j], quat_mul(_rotvec_quat(tracking[1][j]), quat)
        d.mocap_pos[scene.target_mocap] = pos
        d.mocap_quat[scene.target_mocap] = quat
        for _ in range(sub):
            mujoco.mj_step(m, d)
        t += dt
        grip = np.array(d.xpos[scene.gripper_body])
        sample = {
            "gyro": np.array(d.sensordata[g_adr : g_adr + 3]),
            "accel": np.array(d.sensordata[a_adr : a_adr + 3]),
            "force": equality_force(m, d, scene.rim_eq) if len(scene.rim_eq) else np.zeros(3),
        }
        for key, value in (("t", t), ("s", s), ("target", plan.point_at(s)),
                           ("gripper", grip), ("gyro", sample["gyro"]), ("accel", sample["accel"]),
                           ("force", sample["force"]), ("contact", sleeve_contact_force(scene)),
                           ("stretch", sleeve_stretch(scene))):  # fmt: skip
            rows[key].append(value)
        try:
            ws.check(grip, "gripper")
        except WorkspaceInterrupt:
            stopped = "workspace"
        if stopped is None and monitor is not None:
            stopped = monitor(len(rows["t"]) - 1, sample)
        if stopped is None and v == 0.0 and s < end:
            stopped = STOPPED_BY_SPEED_LAW
        if stopped is not None:
            break
    n = len(rows["t"])
    return Trace(
        t_s=np.asarray(rows["t"]), s_m=np.asarray(rows["s"]),
        target_m=np.asarray(rows["target"]).reshape(n, 3), gripper_m=np.asarray(rows["gripper"]).reshape(n, 3),
        gyro=np.asarray(rows["gyro"]).reshape(n, 3), accel=np.asarray(rows["accel"]).reshape(n, 3),
        force=np.asarray(rows["force"]).reshape(n, 3), contact_n=np.asarray(rows["contact"]),
        stretch=np.asarray(rows["stretch"]),
        stopped=stopped, stop_index=n - 1,
    )  # fmt: skip


def snag_onset(trace: Trace, config: ExecConfig | None = None) -> int:
    """The first sample of the first stretch of at least ``snag_min_s`` with sleeve-body contact force above
    ``snag_force_n``; -1 when the run had no snag."""
    cfg = config or ExecConfig()
    need = max(1, int(round(cfg.snag_min_s / cfg.control_dt_s)))
    run = 0
    for i, f in enumerate(trace.contact_n):
        run = run + 1 if f > cfg.snag_force_n else 0
        if run >= need:
            return i - need + 1
    return -1


def sleeve_state(scene: DressingScene, truth: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Where the sleeve is on the true arm now.

    Returns:
        ``armhole_to_shoulder_m`` (distance along the upper arm from the armhole's centre to the shoulder; inf when
        the armhole is not around the upper arm), ``armhole_off_axis_m``, ``cuff_off_axis_m`` (the cuff's centre
        from the forearm-and-hand axis), ``cuff_on_arm`` (0/1) and ``success`` (0/1).
    """
    if scene.tube is None:
        raise ValueError("sleeve_state: the scene has no sleeve")
    v = scene.sleeve_vertices()
    arm_hole = v[scene.tube.top_rim].mean(axis=0)
    cuff = v[scene.tube.bottom_rim].mean(axis=0)
    sh, el, wr, tip = (np.asarray(truth[k]) for k in ("shoulder", "elbow", "wrist", "fingertip"))
    off_upper, u = _segment_distance(arm_hole, el, sh)
    upper_len = float(np.linalg.norm(sh - el))
    around_upper = off_upper < scene.tube.spec.radius_top_m
    to_shoulder = (1.0 - u) * upper_len if around_upper else math.inf
    off_fore, u_f = _segment_distance(cuff, el, tip)
    cuff_on = off_fore < scene.tube.spec.radius_bottom_m + 0.03 and 0.0 < u_f < 1.0
    ok = around_upper and to_shoulder <= SHOULDER_TOLERANCE_M and cuff_on
    return {"armhole_to_shoulder_m": to_shoulder, "armhole_off_axis_m": off_upper, "cuff_off_axis_m": off_fore,
            "cuff_on_arm": float(cuff_on), "success": float(ok)}  # fmt: skip


def plan_from_estimate(joints_est: Mapping[str, np.ndarray], config: PlannerConfig,
                       correction_m: np.ndarray | None = None) -> Plan:  # fmt: skip
    """The plan of the estimated joints (a :class:`PlanError` refusal propagates: the arm does not move)."""
    return plan_dressing(ArmJoints.from_mapping(joints_est), config, correction_m)


__all__ += ["PlanError", "plan_from_estimate", "sleeve_contact_force"]
