"""The simulated arm-dressing scene: the seated mannequin's right arm, a jacket sleeve held by one compliant gripper
with an IMU and a wrist force sensor.

Built from the shared simulator pieces: the mannequin of :mod:`cml.robot.sim.mannequin` (faces ``-y``, its right
is ``-x``) and a cloth tube of :mod:`cml.robot.sim.tube` as the sleeve, in one of two jacket materials (``light``
and ``stiff``, the tube presets of those names).

- **The sleeve** starts with its armhole (ring 0, the top rim) around the plan's start point, perpendicular to the
  forearm's line, and its cuff (the bottom rim) farther out along that line, away from the user: pulled from the
  hand to the shoulder, the hand enters the armhole and leaves through the cuff.
- **The gripper** is a free body of :data:`GRIPPER_MASS_KG` with gravity compensation, held to a mocap *target*
  (what the robot commands) by a soft weld (``solref`` time constant :attr:`SceneConfig.compliance_s`): a
  position-controlled arm with some compliance, so a snagged sleeve pulls the gripper off its target and shakes it.
  The armhole's vertices are welded to the gripper (:func:`cml.robot.sim.tube.rim_welds`), which holds the
  opening open as a ring; the gripper sits on top of the ring (``radius_top_m`` above its centre), where a hand
  would hold a rim.
- **Sensors** at the gripper: MuJoCo's ``accelerometer`` (specific force, gravity included) and ``gyro`` in the
  gripper's frame, and the summed rim-weld force (:func:`cml.robot.sim.tube.equality_force`), the wrist force.
  Sensor noise is added by :mod:`cml.classic.arm_dressing.sensors`, not here.

A scene without a garment (``garment=False``) has the same gripper and target but no sleeve: the paper's nominal
runs that make the confidence bands.

Ten poses (:data:`POSES`): the right arm raised about 30 degrees (20-40) in planes from 35 to 75 degrees off
straight ahead, the elbow bent 0-30 degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from cml.robot.sim.mannequin import MannequinPose, MannequinSpec, joint_positions, mannequin_mjcf
from cml.robot.sim.tube import Tube, TubeMaterial, TubeSpec, make_tube, material, rim_welds, tube_flexcomp

__all__ = [
    "GRIPPER_MASS_KG",
    "JACKETS",
    "POSES",
    "ArmPose",
    "DressingScene",
    "SceneConfig",
    "arm_truth",
    "build_scene",
]

GRIPPER_MASS_KG = 0.6
#: The geoms that move with the forearm when the elbow bends.
FOREARM_GEOMS: tuple[str, ...] = ("mannequin_right_forearm", "mannequin_right_hand", "hand_palm", "hand_thumb")
#: The two jackets of the paper's table: a light one and a stiff one (tube material presets).
JACKETS: tuple[str, ...] = ("light", "stiff")


@dataclass(frozen=True)
class ArmPose:
    """One arm pose: the right arm's shoulder elevation, shoulder azimuth and elbow flexion (degrees)."""

    name: str
    elevation_deg: float
    azimuth_deg: float
    elbow_deg: float

    def mannequin_pose(self) -> MannequinPose:
        return MannequinPose(shoulder_elevation_rad=math.radians(self.elevation_deg),
                             shoulder_azimuth_rad=math.radians(self.azimuth_deg),
                             elbow_flex_rad=math.radians(self.elbow_deg))  # fmt: skip


#: The ten poses: elevated about 30 degrees and varied in plane and elbow bend, as in the paper's trials.
POSES: tuple[ArmPose, ...] = (
    ArmPose("p01", 30, 60, 10),
    ArmPose("p02", 25, 45, 0),
    ArmPose("p03", 35, 70, 15),
    ArmPose("p04", 30, 35, 20),
    ArmPose("p05", 20, 55, 5),
    ArmPose("p06", 40, 65, 10),
    ArmPose("p07", 30, 75, 25),
    ArmPose("p08", 25, 50, 30),
    ArmPose("p09", 35, 40, 0),
    ArmPose("p10", 30, 60, 20),
)


@dataclass(frozen=True)
class SceneConfig:
    """Physics and sleeve settings.

    Attributes:
        sleeve: the sleeve's tube (armhole = top rim, cuff = bottom rim).
        timestep_s: physics step.
        iterations: solver iterations.
        compliance_s: time constant of the gripper-to-target weld (the robot arm's compliance).
        mannequin: the body.
    """

    sleeve: TubeSpec = field(default_factory=lambda: TubeSpec(radius_top_m=0.06, radius_bottom_m=0.045,
                                                                length_m=0.5, n_around=10, ring_spacing_m=0.07))
    timestep_s: float = 0.005
    iterations: int = 30
    compliance_s: float = 0.03
    mannequin: MannequinSpec = field(default_factory=MannequinSpec)


def arm_truth(pose: ArmPose, spec: MannequinSpec | None = None) -> dict[str, np.ndarray]:
    """Ground-truth joints of the right arm and the body parts the speed law keeps away from: ``shoulder``,
    ``elbow``, ``wrist``, ``fingertip``, ``neck``, ``pelvis`` (world metres)."""
    j = joint_positions(spec or MannequinSpec(), pose.mannequin_pose())
    out = {k: j[f"mannequin_right_{k}"] for k in ("shoulder", "elbow", "wrist", "fingertip")}
    out["neck"], out["pelvis"] = j["mannequin_neck"], j["mannequin_pelvis"]
    return out


def _f(v: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.ravel(v))


def hand_mjcf(truth: dict[str, np.ndarray], spec: MannequinSpec) -> str:
    """A palm and a thumb on the right hand (static geoms named ``hand_palm`` and ``hand_thumb``).

    The shared mannequin's hand is a slim capsule; a real hand is a palm about :data:`PALM_WIDTH_M` wide with the
    thumb standing off its inner side, which is where the paper's sleeve caught. The palm is a box along the hand,
    palm down (its width horizontal, across the forearm); the thumb a capsule from the base of the palm, angled
    :data:`THUMB_ANGLE_DEG` from the hand's direction towards the body's midline.
    """
    wrist, tip, neck = truth["wrist"], truth["fingertip"], truth["neck"]
    along = (tip - wrist) / np.linalg.norm(tip - wrist)
    across = np.cross(along, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    if across @ (neck - wrist) < 0:  # across points to the thumb side: towards the midline
        across = -across
    length = 0.55 * spec.hand_length_m
    centre = wrist + along * (0.5 * length + 0.01)
    half = (0.5 * length, 0.5 * PALM_WIDTH_M, 0.5 * PALM_THICKNESS_M)
    a = math.radians(THUMB_ANGLE_DEG)
    base = wrist + along * 0.03 + across * 0.5 * PALM_WIDTH_M * 0.7
    thumb_dir = math.cos(a) * along + math.sin(a) * across
    end = base + THUMB_LENGTH_M * thumb_dir
    rgba = "0.86 0.72 0.62 1"
    return (f'<geom name="hand_palm" type="box" pos="{_f(centre)}" size="{_f(half)}" '
            f'xyaxes="{_f(along)} {_f(across)}" rgba="{rgba}" friction="0.6 0.005 0.0001"/>\n'
            f'<geom name="hand_thumb" type="capsule" fromto="{_f(base)} {_f(end)}" size="{THUMB_RADIUS_M}" '
            f'rgba="{rgba}" friction="0.6 0.005 0.0001"/>')


#: Palm width and thickness, thumb length, radius and angle off the hand's direction (an adult hand).
PALM_WIDTH_M, PALM_THICKNESS_M = 0.085, 0.025
THUMB_LENGTH_M, THUMB_RADIUS_M, THUMB_ANGLE_DEG = 0.06, 0.011, 40.0


@dataclass
class DressingScene:
    """A compiled scene.

    Attributes:
        model, data: MuJoCo.
        pose: the arm pose; jacket: the material name (``None`` without a garment).
        tube: the sleeve's rest geometry (``None`` without a garment).
        gripper_offset_m: (3,) the gripper relative to the armhole's centre at the start (world axes).
        target_mocap: mocap index of the target; gripper_body: the gripper's body id.
        rim_eq: equality ids of the rim welds; sleeve_bodies: (N,) body id per sleeve vertex.
        body_geoms: geom ids of the mannequin; arm_geoms: those of the right arm (upper arm, forearm, hand).
        sensor_adr: ``{"accelerometer": adr, "gyro": adr}`` into ``data.sensordata``.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    pose: ArmPose
    jacket: str | None
    tube: Tube | None
    gripper_offset_m: np.ndarray
    target_mocap: int
    gripper_body: int
    rim_eq: np.ndarray
    sleeve_bodies: np.ndarray
    body_geoms: np.ndarray
    arm_geoms: np.ndarray
    sensor_adr: dict[str, int]

    def turn_forearm(self, rotation: np.ndarray, elbow_m: np.ndarray) -> None:
        """Turn the forearm, hand, palm and thumb geoms by ``rotation (3, 3)`` about the elbow ``elbow_m`` from where
        they were built (the user moving their arm; the next physics step sees it)."""
        m = self.model
        if not hasattr(self, "_forearm0"):
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FOREARM_GEOMS]
            self._forearm0 = [(i, np.array(m.geom_pos[i]), np.array(m.geom_quat[i])) for i in ids if i >= 0]
        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.asarray(rotation, np.float64).ravel())
        for i, pos, quat in self._forearm0:
            m.geom_pos[i] = elbow_m + rotation @ (pos - elbow_m)
            out = np.zeros(4)
            mujoco.mju_mulQuat(out, q, quat)
            m.geom_quat[i] = out

    def sleeve_vertices(self) -> np.ndarray:
        """(N, 3) current sleeve vertex positions (empty without a garment)."""
        if self.tube is None:
            return np.zeros((0, 3))
        return np.array(self.data.flexvert_xpos[: self.tube.num_vertices])


def build_scene(pose: ArmPose, jacket: str | None, start_m: np.ndarray, axis: np.ndarray,
                config: SceneConfig | None = None) -> DressingScene:  # fmt: skip
    """The scene with the armhole centred on ``start_m`` and the sleeve running along ``axis`` (unit, away from the
    user); ``jacket=None`` builds the garment-free scene of the nominal runs.

    Raises:
        ValueError: for an unknown jacket.
    """
    cfg = config or SceneConfig()
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    up = np.array([0.0, 0.0, 1.0]) - a[2] * a
    up /= np.linalg.norm(up)
    offset = cfg.sleeve.radius_top_m * up  # the gripper on top of the ring
    grip = np.asarray(start_m, np.float64) + offset
    mat: TubeMaterial | None = material(jacket) if jacket is not None else None
    tube = make_tube(cfg.sleeve, start_m, a, ref=up) if mat is not None else None
    body = mannequin_mjcf(cfg.mannequin, pose.mannequin_pose())
    hand = hand_mjcf(arm_truth(pose, cfg.mannequin), cfg.mannequin)
    sleeve_xml, welds = "", ""
    if tube is not None and mat is not None:
        sleeve_xml = tube_flexcomp(tube, mat, "sleeve")
        welds, _ = rim_welds("gripper", grip, "sleeve", tube, tube.top_rim)
    xml = f"""<mujoco model="arm_dressing">
  <compiler autolimits="true"/>
  <option timestep="{cfg.timestep_s}" solver="CG" integrator="discrete" iterations="{cfg.iterations}"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light name="key" directional="true" pos="0 0 3" dir="0.2 0.4 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="3 3 0.05" rgba="0.5 0.5 0.55 1"/>
    {body}
    {hand}
    <body name="target" mocap="true" pos="{_f(grip)}"/>
    <body name="gripper" pos="{_f(grip)}" gravcomp="1">
      <freejoint/>
      <geom type="box" size="0.03 0.02 0.02" mass="{GRIPPER_MASS_KG}" contype="0" conaffinity="0"
            rgba="0.2 0.2 0.2 1"/>
      <site name="imu" size="0.01"/>
    </body>
    {sleeve_xml}
  </worldbody>
  <equality>
    <weld name="compliance" body1="target" body2="gripper" solref="{cfg.compliance_s} 1" solimp="0.95 0.99 0.001"/>
    {welds}
  </equality>
  <sensor>
    <accelerometer name="accelerometer" site="imu"/>
    <gyro name="gyro" site="imu"/>
  </sensor>
</mujoco>
"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    target = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target")])
    gripper = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "gripper")
    rim_eq = np.array([i for i in range(m.neq) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_EQUALITY, i) or "")
                       .startswith("gripper_sleeve_")], np.int64)  # fmt: skip
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in range(m.ngeom)]
    body_geoms = np.array([i for i, n in enumerate(names) if n.startswith(("mannequin_", "hand_"))], np.int64)
    arm_geoms = np.array([i for i, n in enumerate(names)
                          if n in ("mannequin_right_upper_arm", "mannequin_right_forearm", "mannequin_right_hand",
                                   "hand_palm", "hand_thumb")], np.int64)  # fmt: skip
    sleeve_bodies = np.zeros(0, np.int64)
    if tube is not None:
        sleeve_bodies = np.asarray(m.flex_vertbodyid[: tube.num_vertices], np.int64)
    adr = {s: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s)]) for s in ("accelerometer", "gyro")}
    return DressingScene(m, d, pose, jacket, tube, offset, target, gripper, rim_eq, sleeve_bodies, body_geoms,
                         arm_geoms, adr)  # fmt: skip
