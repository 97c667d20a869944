"""A seated mannequin for the dressing scenes: capsule limbs on a chair, named joint sites, analytic joint positions.

World frame (shared with the garment world): ``z`` up; the mannequin sits at ``x = 0`` on a chair whose seat top is
at ``seat_height_m``, facing ``-y`` (towards the scenes' front camera). Its LEFT side is ``+x`` (it faces ``-y``),
so the camera in front sees the mannequin's left leg on the image's right.

The body is static (a fixed body tree: the pose is baked into the geometry when the MJCF is written), so the
cloth collides with it but cannot move it. Segment directions follow from the joint angles in the sagittal plane
(angles measured from hanging straight down, positive forwards, i.e. towards ``-y``):

* thigh: ``hip_flex_rad`` from down (``pi/2`` is a horizontal thigh), then turned outwards by ``hip_abduct_rad``;
* shin: thigh angle minus ``knee_flex_rad`` (``hip_flex = knee_flex = pi/2`` gives a vertical shin);
* foot: perpendicular to the shin, toes forwards, turned toes-down by ``ankle_flex_rad`` (plantar flexion);
* right arm: raised from hanging by ``shoulder_elevation_rad`` in the vertical plane at ``shoulder_azimuth_rad``
  from straight ahead (``pi/2``: sideways, outwards); the elbow bends the forearm further up in that plane by
  ``elbow_flex_rad``. The left arm hangs slightly outwards.

:func:`joint_positions` computes every named site analytically (it is what :func:`mannequin_mjcf` writes), and
:func:`site_positions` reads the same sites back from a compiled model; the two agree to float precision.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

SIDES: tuple[str, ...] = ("left", "right")
#: Site names per side, in the order :func:`joint_positions` lists them.
JOINT_NAMES: tuple[str, ...] = ("hip", "knee", "ankle", "heel", "toe", "shoulder", "elbow", "wrist", "fingertip")
#: Height of the ankle joint above the sole, as a share of the foot length (anthropometric proportion).
ANKLE_HEIGHT_PER_FOOT = 0.25
#: Heel behind the ankle, as a share of the foot length.
HEEL_BACK_PER_FOOT = 0.2
#: Thigh radius over shin radius.
THIGH_PER_SHIN_RADIUS = 1.35
#: Half the foot's width over its length.
FOOT_HALF_WIDTH_PER_LENGTH = 0.17


@dataclass(frozen=True)
class MannequinSpec:
    """Body dimensions of the mannequin, metres (defaults: a slim adult).

    Attributes:
        seat_height_m: height of the seat top (the hip joints sit ``leg_radius_m * THIGH_PER_SHIN_RADIUS`` above it).
        hip_width_m: distance between the two hip joint centres.
        thigh_length_m: hip to knee.
        shin_length_m: knee to ankle.
        leg_radius_m: shin radius (the thighs are :data:`THIGH_PER_SHIN_RADIUS` times thicker).
        foot_length_m: heel to toe.
        torso_height_m: hip joints to shoulder joints.
        shoulder_width_m: distance between the shoulder joint centres.
        upper_arm_length_m: shoulder to elbow.
        forearm_length_m: elbow to wrist.
        arm_radius_m: upper-arm radius (the forearm is 0.85 of it).
        hand_length_m: wrist to fingertip.
    """

    seat_height_m: float = 0.62
    hip_width_m: float = 0.20
    thigh_length_m: float = 0.44
    shin_length_m: float = 0.42
    leg_radius_m: float = 0.045
    foot_length_m: float = 0.22
    torso_height_m: float = 0.52
    shoulder_width_m: float = 0.36
    upper_arm_length_m: float = 0.30
    forearm_length_m: float = 0.26
    arm_radius_m: float = 0.04
    hand_length_m: float = 0.18

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"MannequinSpec.{f.name} must be a positive finite length in metres, got {v!r}")
        if self.hip_width_m < 2 * self.leg_radius_m * THIGH_PER_SHIN_RADIUS:
            raise ValueError(
                f"MannequinSpec: hip_width_m={self.hip_width_m} is narrower than two thighs "
                f"(2 x {self.leg_radius_m * THIGH_PER_SHIN_RADIUS:.3f} m): the legs would overlap"
            )

    def scaled(self, scale: float) -> MannequinSpec:
        """A copy with every dimension times ``scale`` (> 0)."""
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive finite number, got {scale!r}")
        return replace(self, **{k: v * scale for k, v in asdict(self).items()})

    @property
    def thigh_radius_m(self) -> float:
        return self.leg_radius_m * THIGH_PER_SHIN_RADIUS


def sample_spec(rng: np.random.Generator, scale_range: tuple[float, float] = (0.88, 1.12),
                part_jitter: float = 0.06) -> MannequinSpec:
    """A random body: an overall scale in ``scale_range`` times an independent jitter of ``+- part_jitter`` per leg
    dimension (thigh, shin, leg radius, foot), so leg proportions vary too."""
    base = MannequinSpec().scaled(float(rng.uniform(*scale_range)))
    j = 1.0 + rng.uniform(-part_jitter, part_jitter, size=4)
    return replace(base, thigh_length_m=base.thigh_length_m * j[0], shin_length_m=base.shin_length_m * j[1],
                   leg_radius_m=base.leg_radius_m * j[2], foot_length_m=base.foot_length_m * j[3])


@dataclass(frozen=True)
class MannequinPose:
    """Joint angles of the mannequin, radians (see the module docstring for the conventions).

    Per leg (``_left`` / ``_right``): hip flexion, hip abduction (outwards), knee flexion, ankle plantar flexion.
    The right arm: shoulder elevation (from hanging; about 30 degrees in the arm-dressing paper), shoulder azimuth
    (0 straight ahead, ``pi/2`` sideways), elbow flexion.
    """

    hip_flex_rad_left: float = math.pi / 2
    hip_flex_rad_right: float = math.pi / 2
    hip_abduct_rad_left: float = 0.0
    hip_abduct_rad_right: float = 0.0
    knee_flex_rad_left: float = math.pi / 2
    knee_flex_rad_right: float = math.pi / 2
    ankle_flex_rad_left: float = 0.9
    ankle_flex_rad_right: float = 0.9
    shoulder_elevation_rad: float = math.radians(30.0)
    shoulder_azimuth_rad: float = math.radians(60.0)
    elbow_flex_rad: float = math.radians(10.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v) and abs(v) <= math.pi):
                raise ValueError(f"MannequinPose.{f.name} must be a finite angle in [-pi, pi] radians, got {v!r}")

    def leg(self, side: str) -> tuple[float, float, float, float]:
        """``(hip_flex, hip_abduct, knee_flex, ankle_flex)`` of leg ``side``."""
        _check_side(side)
        return (getattr(self, f"hip_flex_rad_{side}"), getattr(self, f"hip_abduct_rad_{side}"),
                getattr(self, f"knee_flex_rad_{side}"), getattr(self, f"ankle_flex_rad_{side}"))


def sample_pose(rng: np.random.Generator, spread: float = 1.0) -> MannequinPose:
    """A random seated pose around the default: shins within about 15 degrees of vertical, feet pointing down 35-65
    degrees, legs turned in/out by up to 5 degrees (times ``spread``)."""
    def around(x: float, dev_deg: float) -> float:
        return float(x + math.radians(dev_deg) * spread * rng.uniform(-1, 1))
    hip = [around(math.pi / 2, 8.0) for _ in SIDES]
    return MannequinPose(
        hip_flex_rad_left=hip[0], hip_flex_rad_right=hip[1],
        hip_abduct_rad_left=around(0.0, 5.0), hip_abduct_rad_right=around(0.0, 5.0),
        knee_flex_rad_left=around(hip[0], 12.0), knee_flex_rad_right=around(hip[1], 12.0),
        ankle_flex_rad_left=around(0.9, 15.0), ankle_flex_rad_right=around(0.9, 15.0),
    )


def _check_side(side: str) -> None:
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")


def _sagittal(angle_rad: float, abduct_rad: float = 0.0, outward: float = 1.0) -> np.ndarray:
    """Unit vector at ``angle_rad`` from straight down towards ``-y``, turned outwards (``outward`` = +1 for +x) by
    ``abduct_rad`` about the vertical."""
    fwd = np.array([outward * math.sin(abduct_rad), -math.cos(abduct_rad), 0.0])
    return math.sin(angle_rad) * fwd + math.cos(angle_rad) * np.array([0.0, 0.0, -1.0])


def joint_positions(spec: MannequinSpec, pose: MannequinPose, name: str = "mannequin") -> dict[str, np.ndarray]:
    """Ground-truth 3-D joint centres, world metres: ``{f"{name}_{side}_{joint}": (3,) float64}`` for every side in
    :data:`SIDES` and joint in :data:`JOINT_NAMES` (the same points as the MJCF's sites), plus
    ``{name}_pelvis`` and ``{name}_neck``."""
    out: dict[str, np.ndarray] = {}
    hip_z = spec.seat_height_m + spec.thigh_radius_m
    out[f"{name}_pelvis"] = np.array([0.0, 0.0, hip_z])
    out[f"{name}_neck"] = np.array([0.0, 0.0, hip_z + spec.torso_height_m])
    for side in SIDES:
        sx = 1.0 if side == "left" else -1.0
        hf, ha, kf, af = pose.leg(side)
        hip = np.array([sx * spec.hip_width_m / 2, 0.0, hip_z])
        thigh = _sagittal(hf, ha, sx)
        knee = hip + spec.thigh_length_m * thigh
        shin = _sagittal(hf - kf, ha, sx)
        ankle = knee + spec.shin_length_m * shin
        foot = _sagittal(hf - kf + math.pi / 2 - af, ha, sx)
        heel = ankle + spec.foot_length_m * (ANKLE_HEIGHT_PER_FOOT * shin - HEEL_BACK_PER_FOOT * foot)
        toe = heel + spec.foot_length_m * foot
        shoulder = np.array([sx * spec.shoulder_width_m / 2, 0.0, hip_z + spec.torso_height_m])
        if side == "right":
            elev, azim, elbow_flex = pose.shoulder_elevation_rad, pose.shoulder_azimuth_rad, pose.elbow_flex_rad
        else:
            elev, azim, elbow_flex = math.radians(8.0), math.pi / 2, math.radians(10.0)
        plane = np.array([sx * math.sin(azim), -math.cos(azim), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        upper = math.sin(elev) * plane + math.cos(elev) * down
        fore = math.sin(elev + elbow_flex) * plane + math.cos(elev + elbow_flex) * down
        elbow = shoulder + spec.upper_arm_length_m * upper
        wrist = elbow + spec.forearm_length_m * fore
        fingertip = wrist + spec.hand_length_m * fore
        for joint, p in zip(JOINT_NAMES, (hip, knee, ankle, heel, toe, shoulder, elbow, wrist, fingertip), strict=True):
            out[f"{name}_{side}_{joint}"] = p
    return out


def _f(v: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.ravel(v))


def _quat_z_to(direction: np.ndarray) -> np.ndarray:
    """(4,) ``w x y z`` quaternion turning ``+z`` onto the unit vector ``direction``."""
    d = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ d)
    if c < -0.999999:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross(z, d)
    q = np.array([1.0 + c, *axis])
    return q / np.linalg.norm(q)


def mannequin_mjcf(spec: MannequinSpec, pose: MannequinPose, name: str = "mannequin", chair: bool = True,
                   rgba: tuple[float, float, float, float] = (0.86, 0.72, 0.62, 1.0)) -> str:
    """An MJCF ``<body>`` fragment (for ``<worldbody>``): the static mannequin in ``pose`` and, when ``chair``, the
    chair under it.

    Geoms are named ``{name}_{part}`` (``torso``, ``head``, ``{side}_thigh``, ``{side}_shin``, ``{side}_foot``,
    ``{side}_upper_arm``, ``{side}_forearm``, ``{side}_hand``, ``chair_seat``, ``chair_back``) and collide with
    cloth (default ``contype``/``conaffinity``); sites ``{name}_{side}_{joint}`` sit at the joint centres of
    :func:`joint_positions`.
    """
    j = joint_positions(spec, pose, name)
    r_shin, r_thigh = spec.leg_radius_m, spec.thigh_radius_m
    r_arm, r_fore = spec.arm_radius_m, 0.85 * spec.arm_radius_m
    geoms: list[str] = []

    def capsule(part: str, a: np.ndarray, b: np.ndarray, r: float) -> None:
        geoms.append(f'<geom name="{name}_{part}" type="capsule" fromto="{_f(a)} {_f(b)}" size="{r:.6g}" '
                     f'rgba="{_f(rgba)}" friction="0.6 0.005 0.0001"/>')

    pelvis, neck = j[f"{name}_pelvis"], j[f"{name}_neck"]
    torso_r = 0.5 * spec.shoulder_width_m - r_arm
    capsule("torso", pelvis + np.array([0, 0.02, torso_r * 0.4]), neck - np.array([0, 0, torso_r * 0.6]), torso_r)
    geoms.append(f'<geom name="{name}_head" type="sphere" pos="{_f(neck + np.array([0, 0, 0.14]))}" size="0.1" '
                 f'rgba="{_f(rgba)}"/>')
    for side in SIDES:
        p = {k: j[f"{name}_{side}_{k}"] for k in JOINT_NAMES}
        capsule(f"{side}_thigh", p["hip"], p["knee"], r_thigh)
        capsule(f"{side}_shin", p["knee"], p["ankle"], r_shin)
        # The foot: a box from heel to toe, as high as the ankle sits above the sole.
        foot_dir = (p["toe"] - p["heel"]) / spec.foot_length_m
        shin_dir = (p["ankle"] - p["knee"]) / spec.shin_length_m
        up = -shin_dir - (-shin_dir @ foot_dir) * foot_dir
        up /= np.linalg.norm(up)
        side_dir = np.cross(foot_dir, up)
        h = ANKLE_HEIGHT_PER_FOOT * spec.foot_length_m
        centre = 0.5 * (p["heel"] + p["toe"]) + 0.5 * h * up
        half = (FOOT_HALF_WIDTH_PER_LENGTH * spec.foot_length_m, 0.5 * spec.foot_length_m, 0.5 * h)
        geoms.append(f'<geom name="{name}_{side}_foot" type="box" pos="{_f(centre)}" size="{_f(half)}" '
                     f'xyaxes="{_f(side_dir)} {_f(foot_dir)}" rgba="{_f(rgba)}" friction="0.6 0.005 0.0001"/>')
        capsule(f"{side}_upper_arm", p["shoulder"], p["elbow"], r_arm)
        capsule(f"{side}_forearm", p["elbow"], p["wrist"], r_fore)
        capsule(f"{side}_hand", p["wrist"], p["fingertip"] - 0.02 * (p["fingertip"] - p["wrist"]) / spec.hand_length_m,
                0.6 * r_fore)
    sites = "\n".join(f'<site name="{k}" pos="{_f(v)}" size="0.008" rgba="0.1 0.1 0.9 1" group="4"/>'
                      for k, v in j.items())
    chair_xml = ""
    if chair:
        depth = 0.55 * spec.thigh_length_m  # a stool: the front of the thighs is free for the trousers' waistband
        seat = (0.5 * spec.hip_width_m + r_thigh + 0.05, 0.5 * depth, 0.02)
        chair_xml = (
            f'<geom name="{name}_chair_seat" type="box" pos="0 {-0.5 * depth + 0.12:.6g} '
            f'{spec.seat_height_m - seat[2]:.6g}" size="{_f(seat)}" rgba="0.35 0.3 0.25 1"/>'
            f'<geom name="{name}_chair_back" type="box" pos="0 {0.12 + 0.03:.6g} {spec.seat_height_m + 0.3:.6g}" '
            f'size="{seat[0]:.6g} 0.02 0.3" rgba="0.35 0.3 0.25 1"/>'
        )
    return f'<body name="{name}">\n{chr(10).join(geoms)}\n{chair_xml}\n{sites}\n</body>'


def site_positions(model: object, data: object, name: str = "mannequin") -> dict[str, np.ndarray]:
    """The mannequin's joint sites from a compiled ``mujoco.MjModel`` and its ``MjData`` (after ``mj_forward``):
    ``{site name: (3,) float64}`` for every site whose name starts with ``{name}_``."""
    import mujoco

    out: dict[str, np.ndarray] = {}
    for i in range(model.nsite):  # type: ignore[attr-defined]
        site = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i)
        if site and site.startswith(f"{name}_"):
            out[site] = np.array(data.site_xpos[i])  # type: ignore[attr-defined]
    return out
