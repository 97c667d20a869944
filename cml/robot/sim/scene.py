"""MJCF for the garment world: table plane, lights, cameras, two mocap grippers and one flex cloth.

Physics settings (known to work on a CPU with MuJoCo 4.0): integrator ``discrete`` (4.0 rejects implicit
integration of flex elasticity), CG solver, 0.01 s step, a plane as the table, membrane + bending elasticity
``young=5e7`` with ``thickness=1e-4`` (the default material stretches like rubber), contact friction 0.8 (passive
flex contact is frictionless otherwise) and self-collision on (layers pass through each other otherwise).

A grasp is a mocap body plus one ``connect`` equality whose second body is re-pointed at the grasped vertex's
body at run time and switched on and off through ``data.eq_active``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cml.robot.geometry import fovy_from_focal, intrinsics_from_fovy
from cml.robot.sim.garments import Garment
from cml.robot.sim.materials import Cloth, cloth_texture, png_bytes, wall_texture, wood_texture

NUM_GRIPPERS = 2
GRIPPER_GROUP = 3  # geom group not drawn by the default renderer options: grippers are invisible
PATTERNS: tuple[str, ...] = ("plain", "checker", "gradient", "grid", "speckle")
#: Surroundings: ``table`` (a patterned plane), ``lab`` (the In-Lab scene: wooden table, a wall behind, two white
#: robot arms holding the grippers, drawn), ``floor`` (the CTU scene: wooden boards seen from above).
SCENES: tuple[str, ...] = ("table", "lab", "floor")
#: The lab scene's wall: distance behind the garment plane ``y = 0``, metres.
WALL_Y_M = 0.75
#: The drawn arms (lab scene): parts of each arm, in the order :func:`arm_part_poses` returns them.
ARM_PARTS: tuple[str, ...] = ("base", "upper", "fore", "shoulder", "elbow", "wrist", "hand", "finger_a", "finger_b")
ARM_UPPER_M, ARM_FORE_M, ARM_BASE_HEIGHT_M = 0.42, 0.45, 0.33


@dataclass(frozen=True)
class PhysicsConfig:
    """Cloth and solver settings.

    Attributes:
        timestep_s: simulation step.
        young: Young's modulus of the cloth, Pa.
        poisson: Poisson ratio.
        thickness_m: shell thickness for the elasticity model.
        damping: elastic damping.
        friction: sliding friction of cloth contacts.
        selfcollide: cloth-cloth collision.
        selfcollide_mode: MuJoCo's self-collision broad phase when on (``sap`` was the fastest here, then ``bvh``,
            ``auto``, ``narrow``).
        radius_m: collision radius of the sheet (half its collision thickness).
        density_kg_m2: cloth mass per area.
        iterations: CG iterations per step.
    """

    timestep_s: float = 0.01
    young: float = 5e7
    poisson: float = 0.2
    thickness_m: float = 1e-4
    damping: float = 1e-3
    friction: float = 0.8
    selfcollide: bool = True
    selfcollide_mode: str = "sap"
    radius_m: float = 0.002
    density_kg_m2: float = 0.2
    iterations: int = 50


#: A camera looking within this many degrees of straight down or up has the world's ``+y`` as its image up.
STEEP_VIEW_DEG = 30.0


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera aimed at a point; ``fx = fy`` from ``fovy_deg``, principal point at the image centre.

    Attributes:
        name: MJCF camera name.
        pos_m: (x, y, z) optical centre.
        lookat_m: (x, y, z) the point on the optical axis.
        fovy_deg: vertical field of view.
        width_px: image width.
        height_px: image height.
    """

    name: str
    pos_m: tuple[float, float, float]
    lookat_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fovy_deg: float = 45.0
    width_px: int = 640
    height_px: int = 480

    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) ``K`` with integer pixel coordinates at pixel centres."""
        return intrinsics_from_fovy(np.deg2rad(self.fovy_deg), self.width_px, self.height_px)

    def with_size(self, width_px: int, height_px: int) -> CameraSpec:
        """The same camera rendering ``width_px x height_px`` (same field of view)."""
        return replace(self, width_px=width_px, height_px=height_px)

    def with_focal(self, focal_px: float) -> CameraSpec:
        """The same camera with focal length ``focal_px`` (``fx = fy``) at its current image size."""
        return replace(self, fovy_deg=float(np.rad2deg(fovy_from_focal(focal_px, self.height_px))))

    def xyaxes(self) -> np.ndarray:
        """(6,) the MJCF ``xyaxes`` (camera x = image right, camera y = image up; it looks along -z).

        A camera within :data:`STEEP_VIEW_DEG` of straight down (or up) has the world's ``+y`` (the top of the
        canonical top view) as its image up; any other keeps the world's ``+z`` up. Near the vertical, ``+z`` says
        nothing about the image's rotation: a top camera tilted by a degree would turn its image by whatever angle
        the tilt points to (generator version 1.1 drew the realistic CTU scene's orientation that way, uniformly).
        """
        forward = np.asarray(self.lookat_m, np.float64) - np.asarray(self.pos_m, np.float64)
        forward /= np.linalg.norm(forward)
        steep = abs(float(forward[2])) > np.cos(np.deg2rad(STEEP_VIEW_DEG))
        up = np.array([0.0, 1.0, 0.0]) if steep else np.array([0.0, 0.0, 1.0])
        x = np.cross(forward, up)
        x /= np.linalg.norm(x)
        y = np.cross(-forward, x)
        return np.concatenate([x, y])


DEFAULT_CAMERAS: tuple[CameraSpec, ...] = (
    CameraSpec("top", (0.0, 0.0, 1.45), (0.0, 0.0, 0.0), 45.0),
    CameraSpec("oblique", (0.0, -0.95, 1.0), (0.0, 0.0, 0.0), 50.0),
    CameraSpec("front", (0.0, -2.0, 0.6), (0.0, 0.0, 0.55), 45.0),
)


@dataclass(frozen=True)
class Appearance:
    """Everything domain randomisation changes (colours are RGB in [0, 1]).

    Attributes:
        garment_rgb: main cloth colour.
        garment_rgb2: second pattern colour.
        garment_pattern: one of :data:`PATTERNS`.
        garment_repeat: pattern repeats across the garment.
        table_rgb: main table colour.
        table_rgb2: second table colour.
        table_pattern: one of :data:`PATTERNS`.
        table_repeat: pattern repeats per metre.
        light_dir: direction of the key light (pointing down).
        light_diffuse: key light intensity.
        ambient: ambient intensity.
        backdrop_rgb: colour of the surroundings (a gradient skybox) seen beyond the table.
        camera_jitter: per camera name ``(dx, dy, dz, dlookat_x, dlookat_y, dfovy_deg)``.
        cloth: a procedural cloth material (:mod:`cml.robot.sim.materials`) instead of ``garment_pattern``.
        scene: one of :data:`SCENES`.
        scene_seed: seed of the scene's procedural textures (boards, wall).
    """

    garment_rgb: tuple[float, float, float] = (0.75, 0.2, 0.2)
    garment_rgb2: tuple[float, float, float] = (0.95, 0.9, 0.85)
    garment_pattern: str = "plain"
    garment_repeat: float = 4.0
    table_rgb: tuple[float, float, float] = (0.55, 0.55, 0.6)
    table_rgb2: tuple[float, float, float] = (0.45, 0.45, 0.5)
    table_pattern: str = "plain"
    table_repeat: float = 4.0
    light_dir: tuple[float, float, float] = (0.2, 0.3, -1.0)
    light_diffuse: float = 0.7
    ambient: float = 0.3
    backdrop_rgb: tuple[float, float, float] = (0.35, 0.38, 0.42)
    camera_jitter: dict[str, tuple[float, ...]] = field(default_factory=dict)
    cloth: Cloth | None = None
    scene: str = "table"
    scene_seed: int = 0

    def jittered(self, camera: CameraSpec) -> CameraSpec:
        """The camera moved by this appearance's jitter for it (unchanged when there is none)."""
        j = self.camera_jitter.get(camera.name)
        if j is None:
            return camera
        pos = tuple(float(a + b) for a, b in zip(camera.pos_m, j[:3], strict=True))
        look = (camera.lookat_m[0] + j[3], camera.lookat_m[1] + j[4], camera.lookat_m[2])
        return replace(camera, pos_m=pos, lookat_m=look, fovy_deg=camera.fovy_deg + j[5])  # type: ignore[arg-type]


def sample_appearance(
    rng: np.random.Generator, cameras: tuple[CameraSpec, ...] = DEFAULT_CAMERAS, jitter_m: float = 0.03
) -> Appearance:
    """Draw a random appearance: colours (HSV-uniform), patterns, table, key light, camera jitter."""

    def colour(sat: tuple[float, float], val: tuple[float, float]) -> tuple[float, float, float]:
        h, s, v = rng.uniform(0, 1), rng.uniform(*sat), rng.uniform(*val)
        k = (np.array([5.0, 3.0, 1.0]) + h * 6) % 6
        rgb = v - v * s * np.clip(np.minimum(k, 4 - k), 0, 1)
        return (float(rgb[0]), float(rgb[1]), float(rgb[2]))

    tilt = rng.uniform(-0.6, 0.6, size=2)
    jitter = {
        c.name: tuple(float(x) for x in np.concatenate([rng.uniform(-jitter_m, jitter_m, 5), rng.uniform(-2, 2, 1)]))
        for c in cameras
    }
    return Appearance(
        garment_rgb=colour((0.3, 1.0), (0.3, 1.0)),
        garment_rgb2=colour((0.0, 1.0), (0.2, 1.0)),
        garment_pattern=PATTERNS[int(rng.integers(len(PATTERNS)))],
        garment_repeat=float(rng.uniform(2, 10)),
        table_rgb=colour((0.0, 0.4), (0.3, 0.9)),
        table_rgb2=colour((0.0, 0.4), (0.3, 0.9)),
        table_pattern=PATTERNS[int(rng.integers(len(PATTERNS)))],
        table_repeat=float(rng.uniform(1, 8)),
        light_dir=(float(tilt[0]), float(tilt[1]), -1.0),
        light_diffuse=float(rng.uniform(0.4, 0.9)),
        ambient=float(rng.uniform(0.15, 0.45)),
        backdrop_rgb=colour((0.0, 0.5), (0.2, 0.8)),
        camera_jitter=jitter,
    )


def _f(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.ravel(values))


def _texture(name: str, pattern: str, rgb1: tuple[float, ...], rgb2: tuple[float, ...]) -> str:
    if pattern not in PATTERNS:
        raise ValueError(f"unknown pattern {pattern!r}; known: {', '.join(PATTERNS)}")
    common = f'name="{name}" type="2d" width="128" height="128" rgb1="{_f(rgb1)}" rgb2="{_f(rgb2)}"'
    if pattern == "plain":
        return f'<texture {common} builtin="flat"/>'
    if pattern == "checker":
        return f'<texture {common} builtin="checker"/>'
    if pattern == "gradient":
        return f'<texture {common} builtin="gradient"/>'
    if pattern == "grid":
        return f'<texture {common} builtin="flat" mark="edge" markrgb="{_f(rgb2)}"/>'
    return f'<texture {common} builtin="flat" mark="random" random="0.08" markrgb="{_f(rgb2)}"/>'


def build_assets(appearance: Appearance) -> dict[str, bytes]:
    """The in-memory texture files ``build_mjcf(..., appearance)`` refers to (pass them to
    ``mujoco.MjModel.from_xml_string(xml, assets)``)."""
    assets: dict[str, bytes] = {}
    if appearance.cloth is not None:
        assets["garment.png"] = png_bytes(cloth_texture(appearance.cloth))
    if appearance.scene in ("lab", "floor"):
        rng = np.random.default_rng(appearance.scene_seed)
        assets["wood.png"] = png_bytes(wood_texture(rng))
        assets["wall.png"] = png_bytes(wall_texture(rng))
    return assets


def _quat_z_to(direction: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) turning ``+z`` onto ``direction``."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s = float(np.linalg.norm(axis))
    c = float(z @ d)
    if s < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    half = 0.5 * np.arctan2(s, c)
    return np.concatenate([[np.cos(half)], np.sin(half) * axis / s])


def arm_part_poses(gripper_xyz: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Where the drawn arm holding a gripper at ``gripper_xyz`` puts each of :data:`ARM_PARTS` (lab scene).

    The arm stands on the table behind the garment, beside it; its hand is above the grasp, pointing down, the
    fingers pinching the cloth; the elbow (two-link inverse kinematics) bends outwards and up. Visual only.

    Returns:
        Per part ``(position (3,), quaternion (4,) w x y z)``: the part's body frame, whose ``+z`` is the part's
        long axis.
    """
    g = np.asarray(gripper_xyz, np.float64)
    side = 1.0 if g[0] >= 0 else -1.0
    base = np.array([g[0] + side * 0.4, 0.3, 0.0])
    shoulder = base + np.array([0.0, 0.0, ARM_BASE_HEIGHT_M])
    wrist = g + np.array([0.0, 0.0, 0.16])
    d = wrist - shoulder
    dist = float(np.clip(np.linalg.norm(d), 1e-6, ARM_UPPER_M + ARM_FORE_M - 1e-3))
    unit = d / np.linalg.norm(d)
    bend = np.array([side, 0.3, 1.0])
    bend -= (bend @ unit) * unit
    bend /= np.linalg.norm(bend)
    a = (ARM_UPPER_M**2 - ARM_FORE_M**2 + dist**2) / (2 * dist)
    elbow = shoulder + a * unit + np.sqrt(max(ARM_UPPER_M**2 - a**2, 0.0)) * bend
    wrist = elbow + ARM_FORE_M * (wrist - elbow) / np.linalg.norm(wrist - elbow)
    up = np.array([0.0, 0.0, 1.0])
    down = np.array([0.0, 0.0, -1.0])
    hand = wrist + np.array([0.0, 0.0, -0.07])
    return [
        (0.5 * (base + shoulder), _quat_z_to(up)),
        (0.5 * (shoulder + elbow), _quat_z_to(elbow - shoulder)),
        (0.5 * (elbow + wrist), _quat_z_to(wrist - elbow)),
        (shoulder, _quat_z_to(np.array([0.0, 1.0, 0.0]))),
        (elbow, _quat_z_to(np.array([0.0, 1.0, 0.0]))),
        (wrist, _quat_z_to(np.array([0.0, 1.0, 0.0]))),
        (hand, _quat_z_to(down)),
        (g + np.array([0.0, -0.014, 0.035]), _quat_z_to(down)),
        (g + np.array([0.0, 0.014, 0.035]), _quat_z_to(down)),
    ]


def _arm_bodies() -> str:
    white, dark, grey = "0.93 0.93 0.92 1", "0.18 0.18 0.2 1", "0.55 0.56 0.58 1"
    shapes = {
        "base": f'type="cylinder" size="0.075 {ARM_BASE_HEIGHT_M / 2:.6g}" rgba="{white}"',
        "upper": f'type="capsule" size="0.055 {ARM_UPPER_M / 2 - 0.04:.6g}" rgba="{white}"',
        "fore": f'type="capsule" size="0.05 {ARM_FORE_M / 2 - 0.04:.6g}" rgba="{white}"',
        "shoulder": f'type="cylinder" size="0.065 0.07" rgba="{dark}"',
        "elbow": f'type="cylinder" size="0.06 0.065" rgba="{dark}"',
        "wrist": f'type="cylinder" size="0.05 0.06" rgba="{white}"',
        "hand": 'type="box" size="0.045 0.09 0.04" rgba="0.96 0.96 0.96 1"',
        "finger_a": f'type="box" size="0.012 0.006 0.028" rgba="{grey}"',
        "finger_b": f'type="box" size="0.012 0.006 0.028" rgba="{grey}"',
    }
    return "\n".join(
        f'<body name="arm{i}_{part}" mocap="true" pos="0 0 -5">'
        f'<geom {shapes[part]} contype="0" conaffinity="0"/></body>'
        for i in range(NUM_GRIPPERS)
        for part in ARM_PARTS
    )


def _surroundings(appearance: Appearance, friction: float) -> tuple[str, str]:
    """``(asset xml, worldbody xml)`` of the table/floor, wall and arms of ``appearance.scene``."""
    if appearance.scene not in SCENES:
        raise ValueError(f"unknown scene {appearance.scene!r}; known: {', '.join(SCENES)}")
    fr = f'friction="{friction} 0.005 0.0001"'
    if appearance.scene == "table":
        asset = (
            _texture("table_tex", appearance.table_pattern, appearance.table_rgb, appearance.table_rgb2)
            + f'<material name="table_mat" texture="table_tex" texuniform="true" specular="0.05" '
            f'texrepeat="{appearance.table_repeat:.6g} {appearance.table_repeat:.6g}"/>'
        )
        return asset, f'<geom name="table" type="plane" size="3 3 0.05" material="table_mat" {fr}/>'
    asset = (
        '<texture name="wood_tex" type="2d" file="wood.png"/>'
        '<material name="table_mat" texture="wood_tex" texuniform="true" texrepeat="0.9 0.9" specular="0.08"/>'
        '<texture name="wall_tex" type="2d" file="wall.png"/>'
        '<material name="wall_mat" texture="wall_tex" texuniform="true" texrepeat="0.3 0.3" specular="0.0"/>'
    )
    body = f'<geom name="table" type="plane" size="3 3 0.05" material="table_mat" {fr}/>'
    if appearance.scene == "lab":
        body += (
            f'<geom name="wall" type="box" pos="0 {WALL_Y_M + 0.05} 1.5" size="3 0.05 1.5" material="wall_mat" '
            'contype="0" conaffinity="0"/>' + _arm_bodies()
        )
    return asset, body


def build_mjcf(
    garment: Garment,
    physics: PhysicsConfig | None = None,
    appearance: Appearance | None = None,
    cameras: tuple[CameraSpec, ...] = DEFAULT_CAMERAS,
) -> str:
    """The MJCF text of the world with ``garment`` lying flat (its rest shape) just above the table.

    Camera jitter from ``appearance`` is applied here, so the compiled cameras are the jittered ones. Procedural
    textures are files of :func:`build_assets` (compile with ``MjModel.from_xml_string(xml, build_assets(a))``).
    """
    physics = physics or PhysicsConfig()
    appearance = appearance or Appearance()
    pts = garment.vertices + np.array([0.0, 0.0, physics.radius_m + 1e-4])
    area = 0.5 * np.abs(np.cross(*(pts[garment.triangles[:, k]] - pts[garment.triangles[:, 0]] for k in (1, 2)))[:, 2])
    mass = physics.density_kg_m2 * float(area.sum())
    width = max(c.width_px for c in cameras)
    height = max(c.height_px for c in cameras)
    cams = []
    for c in cameras:
        cj = appearance.jittered(c)
        cams.append(
            f'<camera name="{c.name}" pos="{_f(cj.pos_m)}" xyaxes="{_f(cj.xyaxes())}" fovy="{cj.fovy_deg:.12g}"/>'
        )
    grippers = "\n".join(
        f'<body name="gripper{i}" mocap="true" pos="{0.3 * i - 0.15} 0 0.6">'
        f'<geom type="sphere" size="0.012" contype="0" conaffinity="0" group="{GRIPPER_GROUP}" rgba="0.2 0.2 0.2 1"/>'
        "</body>"
        for i in range(NUM_GRIPPERS)
    )
    grasps = "\n".join(
        f'<connect name="grasp{i}" body1="gripper{i}" body2="cloth_0" anchor="0 0 0" active="false"'
        ' solref="0.02 1" solimp="0.9999 0.9999 0.001"/>'
        for i in range(NUM_GRIPPERS)
    )
    selfcollide = physics.selfcollide_mode if physics.selfcollide else "none"
    surroundings_asset, surroundings_body = _surroundings(appearance, physics.friction)
    if appearance.cloth is not None:
        garment_asset = ('<texture name="garment_tex" type="2d" file="garment.png"/>'
                         '<material name="garment_mat" texture="garment_tex" texrepeat="1 1" specular="0.03"/>')
    else:
        garment_asset = (
            _texture("garment_tex", appearance.garment_pattern, appearance.garment_rgb, appearance.garment_rgb2)
            + f'<material name="garment_mat" texture="garment_tex" specular="0.05" '
            f'texrepeat="{appearance.garment_repeat:.6g} {appearance.garment_repeat:.6g}"/>'
        )
    return f"""<mujoco model="garment_world">
  <compiler autolimits="true"/>
  <option timestep="{physics.timestep_s}" solver="CG" integrator="discrete" iterations="{physics.iterations}"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <headlight ambient="{_f([appearance.ambient] * 3)}" diffuse="0.25 0.25 0.25" specular="0 0 0"/>
    <map znear="0.05" zfar="20"/>
    <quality shadowsize="1024"/>
  </visual>
  <asset>
    <texture name="backdrop" type="skybox" builtin="gradient" width="64" height="64"
             rgb1="{_f(appearance.backdrop_rgb)}" rgb2="{_f(np.asarray(appearance.backdrop_rgb) * 0.4)}"/>
    {surroundings_asset}
    {garment_asset}
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0 0 3" dir="{_f(appearance.light_dir)}"
           diffuse="{_f([appearance.light_diffuse] * 3)}" specular="0.1 0.1 0.1" castshadow="false"/>
    {surroundings_body}
    {chr(10).join(cams)}
    {grippers}
    <flexcomp name="cloth" type="direct" dim="2" radius="{physics.radius_m}" mass="{mass:.6g}" material="garment_mat"
              point="{_f(pts)}" element="{_f(garment.triangles)}" texcoord="{_f(garment.uv)}">
      <elasticity young="{physics.young:.6g}" poisson="{physics.poisson}" thickness="{physics.thickness_m:.6g}"
                  damping="{physics.damping:.6g}" elastic2d="both"/>
      <contact selfcollide="{selfcollide}" friction="{physics.friction} 0.005 0.0001" condim="3" solref="0.01 1"/>
      <edge equality="false"/>
    </flexcomp>
  </worldbody>
  <equality>
    {grasps}
  </equality>
</mujoco>
"""
