"""The trousers-dressing scene: the seated mannequin, trousers held at the waistband by two grippers, a camera in
front, wrist forces, and the ground truth of every frame (which leg is in which tube, how far each tube has risen).

Layout (world frame of :mod:`cml.robot.sim.mannequin`): the mannequin sits at ``x = 0`` facing ``-y`` on a high
seat, its feet dangling well above the floor (at ``FLOOR_Z_M``, low enough that the trousers hang free below the
feet at the start); the camera looks at the legs from ``y ~ -1.5 m``. The trousers start hanging below
the feet (:func:`start_waist_m`), their two top rims held open and horizontal by grippers 0 (left rim, ``+x``) and
1 (right rim). Every gripper move goes through :class:`cml.robot.interface.Workspace` before anything moves.

Ground truth (:func:`label_truth`) comes from the simulator alone:

* a leg is *in* a tube when the leg's centre line (toe - ankle - knee - hip) crosses the plane of the tube's top
  rim inside the rim polygon;
* a tube's *rise* is how far its rim centre has travelled up its own leg's centre line from the toe, metres;
* a rim's *strain* is how far its vertices are pushed off the positions the gripper holds them at (a foot or a knee
  pressing on the rim).

From these every frame gets a state (:data:`cml.robot.sim.dressing_states.STATES`): the four success phases
(1 insert both feet, 2 pull up over the knees, 3 pull up the left side, 4 pull up the right side) by how far the
tubes have risen, and the failure states 5-11 when the legs are not where they belong (a foot snagged on the rim,
a leg outside its tube, both legs in one tube, a rim caught at the knee).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from cml.robot.interface import Workspace
from cml.robot.sim.mannequin import MannequinPose, MannequinSpec, joint_positions, mannequin_mjcf
from cml.robot.sim.render import camera_extrinsics, camera_intrinsics
from cml.robot.sim.tube import (
    SIDES,
    Trousers,
    TrousersSpec,
    TubeMaterial,
    TubeSpec,
    equality_force,
    make_trousers,
    material,
    trousers_mjcf,
)

#: Rim strain above which a rim counts as pushed by the body (snag / caught), metres.
STRAIN_SNAG_M = 0.03
#: How far along the thigh (share of its length) phase 2 ends and phases 3/4 end.
THIGH_PHASE2, THIGH_PHASE34 = 0.35, 0.6

#: Height of the floor: the trousers' legs (0.5 m) hang free from a waistband just below the feet.
FLOOR_Z_M = -0.6

DEFAULT_TROUSERS = TrousersSpec(
    leg=TubeSpec(radius_top_m=0.11, radius_bottom_m=0.08, length_m=0.5, n_around=12, ring_spacing_m=0.0625),
    rim_gap_m=0.03,
)


@dataclass(frozen=True)
class SceneConfig:
    """Rendering, camera and solver settings of the dressing scene.

    Attributes:
        width_px, height_px: rendered image size (streams are rendered smaller than the paper's 640 x 480 to save
            time; the estimator's speed is measured at 640 x 480 separately).
        fps: frames recorded per simulated second while recording.
        camera_pos_m, camera_lookat_m, fovy_deg: the front camera.
        timestep_s: physics step.
        iterations: solver iterations per step.
        trousers: the trousers' shape.
    """

    width_px: int = 160
    height_px: int = 120
    fps: float = 10.0
    camera_pos_m: tuple[float, float, float] = (0.08, -1.65, 1.05)
    camera_lookat_m: tuple[float, float, float] = (0.0, -0.35, 0.42)
    fovy_deg: float = 42.0
    timestep_s: float = 0.01
    iterations: int = 30
    trousers: TrousersSpec = DEFAULT_TROUSERS


@dataclass
class FrameTruth:
    """Ground truth of one frame.

    Attributes:
        time_s: simulation time.
        inside: (2, 2) bool, ``inside[leg, tube]`` (index 0 = left, 1 = right).
        entered: (2,) bool, each rim has passed its own leg's toe.
        rise_m: (2,) each tube's rise along its own leg from the toe, metres.
        strain_m: (2,) each rim's strain, metres.
        force_n: (2, 3) each gripper's wrist force, newtons.
        state: the frame's state (:data:`cml.robot.sim.dressing_states.STATES`).
    """

    time_s: float
    inside: np.ndarray
    entered: np.ndarray
    rise_m: np.ndarray
    strain_m: np.ndarray
    force_n: np.ndarray
    state: int


@dataclass
class Frame:
    """One recorded frame: the image and its ground truth (``mask``: the trousers' pixels)."""

    rgb: np.ndarray
    mask: np.ndarray
    truth: FrameTruth


def start_waist_m(spec: MannequinSpec, pose: MannequinPose, clearance_m: float = 0.05) -> np.ndarray:
    """(3,) a waistband centre below the feet (``clearance_m`` under the lowest toe/heel), between them."""
    j = joint_positions(spec, pose)
    feet = np.array([j[f"mannequin_{s}_{k}"] for s in SIDES for k in ("toe", "heel")])
    centre = feet.mean(0)
    return np.array([centre[0], centre[1], feet[:, 2].min() - clearance_m])


def _quat_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = float(a @ b)
    if c < -0.999999:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def quat_for_normal(normal: np.ndarray) -> np.ndarray:
    """(4,) ``w x y z`` gripper orientation that turns the held rim (horizontal at the start, normal ``+z``) so
    that its normal points along ``normal``."""
    return _quat_between(np.array([0.0, 0.0, 1.0]), np.asarray(normal, np.float64))


def _slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(d)
    return (math.sin((1 - a) * th) * q0 + math.sin(a * th) * q1) / math.sin(th)


def _leg_lines(spec: MannequinSpec, pose: MannequinPose) -> dict[str, np.ndarray]:
    j = joint_positions(spec, pose)
    return {s: np.array([j[f"mannequin_{s}_{k}"] for k in ("toe", "ankle", "knee", "hip")]) for s in SIDES}


def _polyline_param(points: np.ndarray, p: np.ndarray) -> float:
    """Arc length along ``points`` (M, 3) of the closest point to ``p``; below the first point, minus the distance
    to it."""
    best, best_s, s0 = math.inf, 0.0, 0.0
    for a, b in zip(points[:-1], points[1:], strict=True):
        ab = b - a
        length = float(np.linalg.norm(ab))
        t = float(np.clip((p - a) @ ab / length**2, 0.0, 1.0))
        d = float(np.linalg.norm(a + t * ab - p))
        if d < best:
            best, best_s = d, s0 + t * length
        s0 += length
    if best_s == 0.0:
        return -float(np.linalg.norm(p - points[0]))
    return best_s


def _inside_polygon(pt: np.ndarray, poly: np.ndarray) -> bool:
    x, y = pt
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def rim_plane(rim: np.ndarray, up_point: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(centre, u, v, normal)`` of the rim's best-fit plane, the normal on the side of ``up_point`` (the hip)."""
    c = rim.mean(0)
    _, _, vt = np.linalg.svd(rim - c)
    u, v, n = vt
    if (up_point - c) @ n < 0:
        n, v = -n, -v
    return c, u, v, n


def rim_encloses(rim: np.ndarray, line: np.ndarray, near_m: float = 0.08) -> bool:
    """Whether the closed rim ``rim`` (K, 3), in ring order, encircles the polyline ``line`` (M, 3), toe to hip: the
    line crosses the rim's best-fit plane inside the rim polygon (the crossing nearest the rim's centre counts);
    where it does not cross the plane at all, the line's point nearest the centre, when it is not an end of the line
    and lies within ``near_m`` of the plane, must project inside the polygon (a rim turning round the knee)."""
    c, u, v, n = rim_plane(rim, line[-1])
    side = (line - c) @ n
    best, best_pt = math.inf, None
    for i in range(len(line) - 1):
        if side[i] * side[i + 1] > 0 or side[i] == side[i + 1]:
            continue
        t = side[i] / (side[i] - side[i + 1])
        q = line[i] + t * (line[i + 1] - line[i])
        d = float(np.linalg.norm(q - c))
        if d < best:
            best, best_pt = d, q
    if best_pt is None:
        best_pt = _closest_on_polyline(line, c)
        at_end = min(float(np.linalg.norm(best_pt - line[0])), float(np.linalg.norm(best_pt - line[-1]))) < 1e-9
        if at_end or abs(float((best_pt - c) @ n)) > near_m:
            return False  # beyond the toe (or the hip) the line has not reached the rim
    poly = np.stack([(rim - c) @ u, (rim - c) @ v], 1)
    return _inside_polygon(np.array([(best_pt - c) @ u, (best_pt - c) @ v]), poly)


def _closest_on_polyline(line: np.ndarray, p: np.ndarray) -> np.ndarray:
    best, best_q = math.inf, line[0]
    for a, b in zip(line[:-1], line[1:], strict=True):
        ab = b - a
        t = float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
        q = a + t * ab
        d = float(np.linalg.norm(q - p))
        if d < best:
            best, best_q = d, q
    return best_q


def label_truth(inside: np.ndarray, entered: np.ndarray, rise_m: np.ndarray, strain_m: np.ndarray,
                lines: dict[str, np.ndarray], rim_centres: np.ndarray, rim_radius_m: float, leg_radius_m: float) -> int:
    """The state of a frame from the simulator's ground truth (see the module docstring).

    Args:
        inside: (2, 2) ``inside[leg, tube]``.
        entered: (2,) whether each rim has passed its own leg's toe (the toe lies below the rim's plane).
        rise_m: (2,) each tube's rise along its own leg from the toe.
        strain_m: (2,) each rim's strain.
        lines: ``{side: (4, 3)}`` the legs' centre lines, toe to hip.
        rim_centres: (2, 3) each top rim's centre.
        rim_radius_m: the top rim's radius.
        leg_radius_m: the shin radius.
    """
    seg = {s: np.cumsum([0.0, *np.linalg.norm(np.diff(lines[s], axis=0), axis=1)]) for s in SIDES}
    ankle = np.array([seg[s][1] for s in SIDES])
    knee = np.array([seg[s][2] for s in SIDES])
    thigh = np.array([seg[s][3] - seg[s][2] for s in SIDES])
    if not entered.any():
        return 1
    for t in (0, 1):
        if inside[0, t] and inside[1, t]:
            return 9 if t == 0 else 10
    for leg in (0, 1):
        if not entered[leg] or inside[leg].any():
            continue
        # Not in any tube: snagged when its own rim is pushed or overlaps the leg, missed when the rim went past.
        c = rim_centres[leg]
        own = lines[SIDES[leg]]
        nearest = float(np.linalg.norm(c - _closest_on_polyline(own, c)))
        snag = strain_m[leg] > STRAIN_SNAG_M or nearest < rim_radius_m + leg_radius_m
        return (5 + leg) if snag else (7 + leg)
    if np.all(rise_m < ankle):
        return 1
    if np.any(rise_m > knee - 0.05) and np.any(rise_m < knee + 0.5 * thigh) and strain_m.max() > STRAIN_SNAG_M \
            and np.all(rise_m < knee + THIGH_PHASE2 * thigh):
        return 11
    if np.all(rise_m < knee + THIGH_PHASE2 * thigh - 0.02):
        return 2
    up34 = rise_m >= knee + THIGH_PHASE34 * thigh - 0.03
    if up34.all():
        return 4
    if rise_m[0] >= knee[0] + THIGH_PHASE2 * thigh[0] + 0.03:
        return 3
    return 2


class DressingScene:
    """The mannequin, the trousers and two grippers in MuJoCo, with a front camera.

    Args:
        spec: the mannequin's body.
        pose: its pose.
        cloth: the trousers' material (a :class:`TubeMaterial` or a preset name).
        config: rendering and solver settings.
        waist_m: where the waistband starts (default :func:`start_waist_m`).
        workspace: the motion check every gripper move passes.
    """

    def __init__(self, spec: MannequinSpec, pose: MannequinPose, cloth: TubeMaterial | str = "medium",
                 config: SceneConfig | None = None, waist_m: np.ndarray | None = None,
                 workspace: Workspace | None = None) -> None:
        self.spec, self.pose = spec, pose
        self.cloth = material(cloth) if isinstance(cloth, str) else cloth
        self.config = cfg = config or SceneConfig()
        self.workspace = workspace or Workspace(min_xyz_m=(-0.6, -1.0, FLOOR_Z_M), max_xyz_m=(0.6, 0.6, 1.0),
                                                max_speed_mps=0.5)
        waist = start_waist_m(spec, pose) if waist_m is None else np.asarray(waist_m, np.float64)
        self.trousers: Trousers = make_trousers(cfg.trousers, waist)
        body, eq = trousers_mjcf(self.trousers, self.cloth)
        fwd = np.asarray(cfg.camera_lookat_m) - np.asarray(cfg.camera_pos_m)
        fwd /= np.linalg.norm(fwd)
        x = np.cross(fwd, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(-fwd, x)
        self.xml = f"""<mujoco model="trousers_dressing">
  <compiler autolimits="true"/>
  <option timestep="{cfg.timestep_s}" solver="CG" integrator="discrete" iterations="{cfg.iterations}"/>
  <visual><global offwidth="640" offheight="480"/><map znear="0.05" zfar="10"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.3 0.3 0.3" specular="0 0 0"/></visual>
  <asset><texture name="floor_tex" type="2d" builtin="checker" width="64" height="64" rgb1="0.42 0.42 0.45"
    rgb2="0.36 0.36 0.4"/><material name="floor_mat" texture="floor_tex" texrepeat="6 6"/></asset>
  <worldbody>
    <light directional="true" pos="0 -1 3" dir="0.1 0.4 -1" diffuse="0.6 0.6 0.6" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 {FLOOR_Z_M}" size="3 3 0.05" material="floor_mat"
          friction="0.8 0.005 0.0001"/>
    <camera name="front" pos="{' '.join(f'{v:.6g}' for v in cfg.camera_pos_m)}"
            xyaxes="{' '.join(f'{v:.6g}' for v in (*x, *y))}" fovy="{cfg.fovy_deg}"/>
    {mannequin_mjcf(spec, pose)}
    {body}
  </worldbody>
  <equality>{eq}</equality>
</mujoco>"""
        self.model = m = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(m)
        self._mocap = {s: int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY,
                                                                 self.trousers.gripper_names[s])]) for s in SIDES}
        self._welds = {s: np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, n)
                                    for n in self.trousers.weld_names[s]]) for s in SIDES}
        self._vert_adr = {s: int(m.flex_vertadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX,
                                                                    self.trousers.flex_names[s])]) for s in SIDES}
        self._anchor = {s: self.trousers.legs[s].vertices[self.trousers.legs[s].top_rim]
                        - self.trousers.gripper_pos_m[s] for s in SIDES}
        self.lines = _leg_lines(spec, pose)
        self._renderer: mujoco.Renderer | None = None
        self._renderer_size = (0, 0)
        self.cam_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "front")
        self.frames: list[Frame] = []
        self.recording = False
        self._next_frame_t = 0.0
        self.steps = 0
        self.render_s = 0.0
        self.physics_s = 0.0
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------------------------------------ state
    def gripper_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """``(position (3,), quaternion (4,) w x y z)`` of the gripper holding rim ``side`` (copies)."""
        k = self._mocap[side]
        return np.array(self.data.mocap_pos[k]), np.array(self.data.mocap_quat[k])

    def rim(self, side: str) -> np.ndarray:
        """(n_around, 3) the top rim of tube ``side`` now, in ring order."""
        tube = self.trousers.legs[side]
        return np.array(self.data.flexvert_xpos[self._vert_adr[side] + tube.top_rim])

    def tube_vertices(self, side: str) -> np.ndarray:
        tube = self.trousers.legs[side]
        a = self._vert_adr[side]
        return np.array(self.data.flexvert_xpos[a: a + tube.num_vertices])

    def wrist_force(self, side: str) -> np.ndarray:
        """(3,) the force the gripper of rim ``side`` holds the cloth with, newtons."""
        return equality_force(self.model, self.data, self._welds[side])

    def truth(self) -> FrameTruth:
        """The ground truth now (see :func:`label_truth`)."""
        rims = {s: self.rim(s) for s in SIDES}
        inside = np.array([[rim_encloses(rims[t], self.lines[leg]) for t in SIDES] for leg in SIDES])
        entered = np.zeros(2, bool)
        for i, s in enumerate(SIDES):
            c, _, _, n = rim_plane(rims[s], self.lines[s][-1])
            entered[i] = bool((self.lines[s][0] - c) @ n < 0)
        rise = np.array([_polyline_param(self.lines[s], rims[s].mean(0)) for s in SIDES])
        strain = np.zeros(2)
        for i, s in enumerate(SIDES):
            pos, quat = self.gripper_pose(s)
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, quat)
            held = pos + self._anchor[s] @ rot.reshape(3, 3).T
            strain[i] = float(np.linalg.norm(rims[s] - held, axis=1).max())
        force = np.stack([self.wrist_force(s) for s in SIDES])
        centres = np.stack([rims[s].mean(0) for s in SIDES])
        state = label_truth(inside, entered, rise, strain, self.lines, centres, self.config.trousers.leg.radius_top_m,
                            self.spec.leg_radius_m)
        return FrameTruth(float(self.data.time), inside, entered, rise, strain, force, state)

    # ---------------------------------------------------------------------------------------------- camera
    def intrinsics(self, width_px: int | None = None, height_px: int | None = None) -> np.ndarray:
        return camera_intrinsics(self.model, self.cam_id, width_px or self.config.width_px,
                                 height_px or self.config.height_px)

    def extrinsics(self) -> np.ndarray:
        return camera_extrinsics(self.data, self.cam_id)

    def render(self, width_px: int | None = None, height_px: int | None = None, depth: bool = False,
               hide_trousers: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(rgb (H, W, 3) uint8, trousers mask (H, W) bool, depth (H, W) float32 metres or None)`` of the front
        camera; ``hide_trousers`` renders the legs alone (depth 0 where nothing is drawn)."""
        import time

        t0 = time.perf_counter()
        w, h = width_px or self.config.width_px, height_px or self.config.height_px
        if self._renderer is None or self._renderer_size != (w, h):
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(self.model, h, w)
            self._renderer_size = (w, h)
        r = self._renderer
        opt = mujoco.MjvOption()
        if hide_trousers:
            opt.flexgroup[:] = 0
        r.update_scene(self.data, camera="front", scene_option=opt)
        rgb = r.render().copy()
        r.enable_segmentation_rendering()
        r.update_scene(self.data, camera="front", scene_option=opt)
        seg = r.render()
        r.disable_segmentation_rendering()
        mask = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_FLEX)
        depth_m = None
        if depth:
            r.enable_depth_rendering()
            r.update_scene(self.data, camera="front", scene_option=opt)
            depth_m = r.render().astype(np.float32)
            r.disable_depth_rendering()
            depth_m[depth_m >= 0.999 * float(self.model.vis.map.zfar * self.model.stat.extent)] = 0.0
        self.render_s += time.perf_counter() - t0
        return rgb, mask, depth_m

    def geom_mask(self, prefix: str, width_px: int | None = None, height_px: int | None = None) -> np.ndarray:
        """(H, W) bool pixels of geoms whose names start with ``prefix`` (e.g. ``mannequin_left_``)."""
        w, h = width_px or self.config.width_px, height_px or self.config.height_px
        self.render(w, h)
        r = self._renderer
        assert r is not None
        r.enable_segmentation_rendering()
        r.update_scene(self.data, camera="front")
        seg = r.render()
        r.disable_segmentation_rendering()
        ids = [i for i in range(self.model.ngeom)
               if (mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, i) or "").startswith(prefix)]
        return (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], ids)

    # --------------------------------------------------------------------------------------------- motion
    def _record(self) -> None:
        if self.recording and self.data.time + 1e-9 >= self._next_frame_t:
            rgb, mask, _ = self.render()
            self.frames.append(Frame(rgb, mask, self.truth()))
            self._next_frame_t = self.data.time + 1.0 / self.config.fps

    def step(self, n: int = 1) -> None:
        import time

        for _ in range(n):
            t0 = time.perf_counter()
            mujoco.mj_step(self.model, self.data)
            self.physics_s += time.perf_counter() - t0
            self.steps += 1
            self._record()

    def move(self, targets: dict[str, tuple[np.ndarray, np.ndarray]], speed_mps: float, dwell_s: float = 0.0,
             watch: Callable[[], bool] | None = None) -> bool:
        """Move grippers (``{side: (position (3,), quaternion (4,))}``) in straight lines, turning their rims by
        slerp, all arriving together at ``speed_mps`` (the rims' fastest point moves at most that fast), then hold
        for ``dwell_s``. ``watch`` is called after every recorded frame; when it returns True the move stops there.

        Returns:
            False when ``watch`` stopped the move, True when it arrived.

        Raises:
            WorkspaceError: from :meth:`Workspace.check_gripper_moves` before anything moves.
        """
        index = {s: i for i, s in enumerate(SIDES)}
        current = {index[s]: self.gripper_pose(s)[0] for s in SIDES}
        self.workspace.check_gripper_moves({index[s]: p for s, (p, _) in targets.items()}, current, speed_mps,
                                           dwell_s)
        start = {s: self.gripper_pose(s) for s in targets}
        r = self.config.trousers.leg.radius_top_m
        dist = 0.0
        for s, (p, q) in targets.items():
            turn = 2 * math.acos(min(1.0, abs(float(np.asarray(q) @ start[s][1]))))
            dist = max(dist, float(np.linalg.norm(np.asarray(p) - start[s][0])) + r * turn)
        n = max(1, int(math.ceil(dist / (speed_mps * self.config.timestep_s))))
        frames = len(self.frames)
        for i in range(1, n + 1):
            a = i / n
            for s, (p, q) in targets.items():
                k = self._mocap[s]
                self.data.mocap_pos[k] = start[s][0] + a * (np.asarray(p) - start[s][0])
                self.data.mocap_quat[k] = _slerp(start[s][1], np.asarray(q, np.float64), a)
            self.step()
            if watch is not None and len(self.frames) > frames:
                frames = len(self.frames)
                if watch():
                    return False
        self.step(int(round(dwell_s / self.config.timestep_s)))
        return True

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def smooth_states(states: list[int] | np.ndarray, width: int = 5) -> np.ndarray:
    """(N,) the per-frame states after a centred majority vote over ``width`` frames (ties keep the frame's own
    state): the enclosure and strain tests flicker for a frame or two at their thresholds."""
    s = np.asarray(states, np.int64)
    out = s.copy()
    h = width // 2
    for i in range(len(s)):
        window = s[max(0, i - h): i + h + 1]
        values, counts = np.unique(window, return_counts=True)
        best = counts.max()
        if counts[values == s[i]][0] < best:
            out[i] = int(values[np.argmax(counts)])
    return out


@dataclass
class StreamRecord:
    """A recorded stream: frames, the camera, and how long it took.

    Attributes:
        frames: the recorded frames.
        intrinsics: (3, 3) of the stream's images.
        sim_time_s: simulated duration.
        physics_s, render_s: wall time of physics steps and of rendering (frames + ground truth).
        meta: the trial's parameters.
    """

    frames: list[Frame]
    intrinsics: np.ndarray
    sim_time_s: float
    physics_s: float
    render_s: float
    meta: dict[str, object] = field(default_factory=dict)
