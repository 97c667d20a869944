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

NUM_GRIPPERS = 2
GRIPPER_GROUP = 3  # geom group not drawn by the default renderer options: grippers are invisible
PATTERNS: tuple[str, ...] = ("plain", "checker", "gradient", "grid", "speckle")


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
        """(6,) the MJCF ``xyaxes`` (camera x = image right, camera y = image up; it looks along -z)."""
        forward = np.asarray(self.lookat_m, np.float64) - np.asarray(self.pos_m, np.float64)
        forward /= np.linalg.norm(forward)
        up = np.array([0.0, 0.0, 1.0])
        if abs(forward @ up) > 0.999:
            up = np.array([0.0, 1.0, 0.0])  # looking straight down: image up is +y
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


def build_mjcf(
    garment: Garment,
    physics: PhysicsConfig | None = None,
    appearance: Appearance | None = None,
    cameras: tuple[CameraSpec, ...] = DEFAULT_CAMERAS,
) -> str:
    """The MJCF text of the world with ``garment`` lying flat (its rest shape) just above the table.

    Camera jitter from ``appearance`` is applied here, so the compiled cameras are the jittered ones.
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
    {_texture("table_tex", appearance.table_pattern, appearance.table_rgb, appearance.table_rgb2)}
    <material name="table_mat" texture="table_tex" texuniform="true" specular="0.05"
              texrepeat="{appearance.table_repeat:.6g} {appearance.table_repeat:.6g}"/>
    {_texture("garment_tex", appearance.garment_pattern, appearance.garment_rgb, appearance.garment_rgb2)}
    <material name="garment_mat" texture="garment_tex"
              texrepeat="{appearance.garment_repeat:.6g} {appearance.garment_repeat:.6g}" specular="0.05"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="0 0 3" dir="{_f(appearance.light_dir)}"
           diffuse="{_f([appearance.light_diffuse] * 3)}" specular="0.1 0.1 0.1" castshadow="false"/>
    <geom name="table" type="plane" size="3 3 0.05" material="table_mat" friction="{physics.friction} 0.005 0.0001"/>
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
