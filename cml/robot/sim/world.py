"""The simulated robot: one garment on a table, two mocap grippers, cameras with ground truth.

:class:`GarmentWorld` implements :class:`cml.robot.interface.Robot`. Everything is deterministic: MuJoCo on one
thread and seeded ``numpy`` generators give bitwise-identical vertex positions and images for the same inputs.
"""

from __future__ import annotations

import reprlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from cml.data.tables import NUM_LANDMARKS
from cml.robot.geometry import in_image, project_points
from cml.robot.interface import Observation, Workspace, WorkspaceError, carry_path
from cml.robot.sim.garments import CATEGORY_TYPE_LOWER, CATEGORY_TYPE_UPPER, Garment
from cml.robot.sim.render import FrameRenderer, camera_extrinsics, camera_intrinsics, landmark_visibility
from cml.robot.sim.scene import (
    ARM_PARTS,
    DEFAULT_CAMERAS,
    NUM_GRIPPERS,
    Appearance,
    CameraSpec,
    PhysicsConfig,
    arm_part_poses,
    build_assets,
    build_mjcf,
)
from cml.robot.sim.states import (
    GEOMETRIC_STATES,
    INITIAL_STATES,
    LAYER_M,
    Fold,
    fold_vertices,
    geometric_state,
    jitter_fold,
    state_folds,
)

#: Physics substeps per step while a staged state settles (:meth:`GarmentWorld.settle`).
SETTLE_SUBSTEPS = 5

#: Radius of the gripper's finger pads: the disc around a pick point whose highest cloth the fingers close on
#: (:meth:`GarmentWorld.grasp_vertex`).
FINGER_RADIUS_M = 0.01
_FINGER_PAD = FINGER_RADIUS_M * np.array(
    [[0.0, 0.0]]
    + [[0.5 * np.cos(a), 0.5 * np.sin(a)] for a in np.linspace(0.0, 2 * np.pi, 6, endpoint=False)]
    + [[np.cos(a), np.sin(a)] for a in np.linspace(0.0, 2 * np.pi, 12, endpoint=False)]
)

def _top_triangle_under(vertices: np.ndarray, triangles: np.ndarray, points_xy: np.ndarray) -> int | None:
    """Of the triangles whose (x, y) shadow holds one of ``points_xy`` (P, 2), the one highest at such a point (its
    index), or ``None`` when none holds any."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    e1, e2 = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > 1e-12
    safe = np.where(ok, det, 1.0)
    r = points_xy[:, None, :] - a[None, :, :2]  # (P, T, 2)
    s = (r[..., 0] * e2[:, 1] - r[..., 1] * e2[:, 0]) / safe
    t = (e1[:, 0] * r[..., 1] - e1[:, 1] * r[..., 0]) / safe
    inside = ok & (s >= 0.0) & (t >= 0.0) & (s + t <= 1.0)
    if not inside.any():
        return None
    z = (1.0 - s - t) * a[:, 2] + s * b[:, 2] + t * c[:, 2]
    return int(np.unravel_index(np.argmax(np.where(inside, z, -np.inf)), z.shape)[1])


def _per_gripper(name: str, value: object) -> list[object]:
    """``value`` as one entry per gripper, or :class:`WorkspaceError` (the entries are checked by the caller)."""
    try:
        if isinstance(value, (str, bytes, Mapping)):
            raise TypeError
        entries = [value[k] for k in range(len(value))]  # type: ignore[index, arg-type]
    except (TypeError, KeyError, IndexError) as e:
        raise WorkspaceError(
            f"{name} must hold one entry per gripper ({NUM_GRIPPERS}), got {reprlib.repr(value)}"
        ) from e
    if len(entries) != NUM_GRIPPERS:
        raise WorkspaceError(f"{name} must hold one entry per gripper ({NUM_GRIPPERS}), got {len(entries)}")
    return entries


class GraspError(WorkspaceError):
    """No cloth under the commanded pick point; nothing moved."""


@dataclass(frozen=True)
class PickPlaceResult:
    """What the last pick-and-place did.

    Attributes:
        vertex: the grasped flex vertex.
        landmark: the landmark slot of that vertex, -1 when it is none.
        steps: simulation steps taken.
    """

    vertex: int
    landmark: int
    steps: int


class GarmentWorld:
    """A garment on a table with two grippers and cameras.

    Args:
        garment: the flat garment (its rest shape).
        physics: cloth and solver settings (defaults: :class:`PhysicsConfig`).
        appearance: colours, textures, light, camera jitter (defaults: :class:`Appearance`).
        cameras: camera specs (names ``top``, ``oblique``, ``front`` by default).
        workspace: the safety limits every motion command (:meth:`pick_place`, :meth:`move_grippers`) is checked
            against (default: :class:`Workspace`).
        speed_mps: gripper speed of :meth:`pick_place`.
        grasp_radius_m: how far (in x, y) from the pick point a cloth vertex may be to be grasped.
    """

    def __init__(
        self,
        garment: Garment,
        physics: PhysicsConfig | None = None,
        appearance: Appearance | None = None,
        cameras: tuple[CameraSpec, ...] = DEFAULT_CAMERAS,
        workspace: Workspace | None = None,
        speed_mps: float = 1.0,
        grasp_radius_m: float = 0.03,
    ) -> None:
        self.garment = garment
        self.physics = physics = physics or PhysicsConfig()
        self.appearance = appearance = appearance or Appearance()
        self.cameras = {c.name: c for c in cameras}
        self.workspace = workspace or Workspace()
        self.speed_mps = speed_mps
        self.grasp_radius_m = grasp_radius_m
        self.state = "flat"
        self.last_pick: PickPlaceResult | None = None
        self.model = mujoco.MjModel.from_xml_string(
            build_mjcf(garment, physics, appearance, cameras), build_assets(appearance)
        )
        self.data = mujoco.MjData(self.model)
        m = self.model
        n = garment.num_vertices
        if int(m.flex_vertnum[0]) != n:
            raise RuntimeError(f"compiled flex has {int(m.flex_vertnum[0])} vertices, garment has {n}")
        self._vert_body = np.asarray(m.flex_vertbodyid[:n], np.int64)
        self._qpos_adr = np.asarray(m.jnt_qposadr[m.body_jntadr[self._vert_body]], np.int64)
        self._dof_adr = np.asarray(m.jnt_dofadr[m.body_jntadr[self._vert_body]], np.int64)
        self._body_pos0 = np.array(m.body_pos[self._vert_body])
        self._mocap = [int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"gripper{i}")])
                       for i in range(NUM_GRIPPERS)]
        self._eq = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp{i}") for i in range(NUM_GRIPPERS)]
        # Lab scene: the mocap slot of each drawn arm part, per gripper (looked up once, posed before each render).
        body = mujoco.mjtObj.mjOBJ_BODY
        self._arm_mocap = [
            [int(m.body_mocapid[mujoco.mj_name2id(m, body, f"arm{i}_{part}")]) for part in ARM_PARTS]
            for i in range(NUM_GRIPPERS)
        ] if appearance.scene == "lab" else []
        tri = garment.triangles
        self._vertex_triangles = {int(v): tri[np.any(tri == v, axis=1)] for v in garment.landmark_vertex if v >= 0}
        self._renderer: FrameRenderer | None = None
        self._rest_z = physics.radius_m + 1e-4
        mujoco.mj_forward(m, self.data)

    # ------------------------------------------------------------------------------------------ state
    @property
    def sim_time_s(self) -> float:
        return float(self.data.time)

    def vertices(self) -> np.ndarray:
        """(N, 3) float64 current cloth vertex positions, world metres (a copy)."""
        return np.array(self.data.flexvert_xpos[: self.garment.num_vertices])

    def landmarks_xyz(self) -> np.ndarray:
        """(8, 3) current landmark positions, NaN rows for landmarks the garment does not have."""
        out = np.full((NUM_LANDMARKS, 3), np.nan)
        ok = self.garment.landmark_vertex >= 0
        out[ok] = self.vertices()[self.garment.landmark_vertex[ok]]
        return out

    def set_vertices(self, vertices_m: np.ndarray) -> None:
        """Teleport the cloth to ``vertices_m`` (N, 3) at rest and recompute positions (no physics step)."""
        v = np.asarray(vertices_m, np.float64)
        if v.shape != (self.garment.num_vertices, 3) or not np.all(np.isfinite(v)):
            raise ValueError(f"vertices must be finite ({self.garment.num_vertices}, 3), got {v.shape}")
        d = self.data
        offsets = v - self._body_pos0
        for k in range(3):
            d.qpos[self._qpos_adr + k] = offsets[:, k]
            d.qvel[self._dof_adr + k] = 0.0
        self._forward_positions()

    def _forward_positions(self) -> None:
        m = self.model
        saved = m.opt.disableflags
        m.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        mujoco.mj_forward(m, self.data)
        m.opt.disableflags = saved

    def step(self, n: int = 1) -> None:
        """Advance the physics ``n`` steps."""
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)

    def settle(self, seconds: float, substeps: int = SETTLE_SUBSTEPS) -> None:
        """Let the cloth fall and come to rest for ``seconds`` of physics at ``timestep / substeps``.

        For staging a state whose layers start apart (a fold's flap one fold diameter, about 3 cm, above the cloth
        below it): falling that far a layer reaches about 0.8 m/s, 8 mm per 10 ms step, twice the sheet's 4 mm
        collision thickness, and part of it passes through the layer below (a trousers' folded legs: about 30
        edges through the body). The finer step keeps every layer on its side.
        """
        m = self.model
        dt = float(m.opt.timestep)
        m.opt.timestep = dt / substeps
        try:
            self.step(int(round(seconds * substeps / dt)))
        finally:
            m.opt.timestep = dt

    # ----------------------------------------------------------------------------------------- grippers
    def grasp(self, gripper: int, vertex: int) -> None:
        """Attach gripper ``gripper`` to cloth vertex ``vertex`` where the vertex is now."""
        m, d = self.model, self.data
        eq = self._eq[gripper]
        d.mocap_pos[self._mocap[gripper]] = d.flexvert_xpos[vertex]
        m.eq_obj2id[eq] = self._vert_body[vertex]
        m.eq_data[eq, 0:6] = 0.0  # anchor at the mocap origin and at the vertex body's origin
        d.eq_active[eq] = 1

    def release(self, gripper: int | None = None) -> None:
        """Open one gripper (all when ``None``)."""
        for g in range(NUM_GRIPPERS) if gripper is None else (gripper,):
            self.data.eq_active[self._eq[g]] = 0

    def gripper_positions(self) -> dict[int, np.ndarray]:
        """``{gripper: (3,) metres}`` where each gripper is now (copies)."""
        return {g: np.array(self.data.mocap_pos[self._mocap[g]]) for g in range(NUM_GRIPPERS)}

    def move_grippers(self, targets_xyz: Mapping[int, np.ndarray], speed_mps: float, dwell_s: float = 0.1) -> None:
        """The two-gripper command (:meth:`cml.robot.interface.Robot.move_grippers`): move grippers in straight lines
        to ``targets_xyz`` (``{gripper: (3,) metres}``) at ``speed_mps``, all arriving together and carrying what
        they hold, stepping physics, then hold still for ``dwell_s`` (the soft grasp constraint trails a moving
        gripper by about ``2 * speed * 0.02 s``; the dwell lets the cloth catch up).

        Raises:
            WorkspaceError: from :meth:`Workspace.check_gripper_moves`, before anything moves.
        """
        targets = self.workspace.check_gripper_moves(targets_xyz, self.gripper_positions(), speed_mps, dwell_s)
        self._move_grippers(targets, float(speed_mps), float(dwell_s))

    def _move_grippers(self, targets: dict[int, np.ndarray], speed_mps: float, dwell_s: float = 0.1) -> int:
        """Unchecked :meth:`move_grippers` for commands already checked (:meth:`pick_place`) and for staging initial
        states (:meth:`crumple`). Returns the number of steps taken."""
        d = self.data
        start = {g: np.array(d.mocap_pos[self._mocap[g]]) for g in targets}
        dist = max(float(np.linalg.norm(targets[g] - start[g])) for g in targets)
        n = max(1, int(np.ceil(dist / (speed_mps * self.physics.timestep_s))))
        for i in range(1, n + 1):
            a = i / n
            for g, target in targets.items():
                d.mocap_pos[self._mocap[g]] = start[g] + a * (np.asarray(target) - start[g])
            mujoco.mj_step(self.model, d)
        dwell = int(round(dwell_s / self.physics.timestep_s))
        self.step(dwell)
        return n + dwell

    def grasp_vertex(self, pick_xyz: np.ndarray) -> int:
        """The vertex a gripper descending at ``pick_xyz`` closes on.

        Over the cloth, the fingers meet the top surface under their pads (a disc of :data:`FINGER_RADIUS_M` around
        the pick point): of the triangles whose (x, y) shadow holds a point of the disc, the one highest there, and
        of its corners the one nearest the pick point. A fold or a pucker farther beside the point is not what the
        fingers touch first (the earlier rule took the highest vertex within the whole grasp radius, so a placement
        of a visible corner beside a curl grasped the curl in about two placements of five: docs/stretching.md).
        Beside the cloth (a pick at the outline), the fingers close on its edge: the nearest vertex of the top
        layer within the grasp radius.

        Raises:
            GraspError: when no cloth lies within the radius.
        """
        v = self.vertices()
        p = np.asarray(pick_xyz, np.float64)[:2]
        dxy = np.linalg.norm(v[:, :2] - p, axis=1)
        near = np.flatnonzero(dxy <= self.grasp_radius_m)
        if near.size == 0:
            q = np.asarray(pick_xyz)
            raise GraspError(
                f"pick_xyz ({q[0]:.3f}, {q[1]:.3f}, {q[2]:.3f}) m: no cloth within {self.grasp_radius_m} m "
                f"(nearest vertex is {dxy.min():.3f} m away)"
            )
        under = _top_triangle_under(v, self.garment.triangles, p + _FINGER_PAD)
        if under is not None:
            corners = self.garment.triangles[under]
            return int(corners[np.argmin(dxy[corners])])
        top = v[near, 2].max()
        layer = near[v[near, 2] >= top - 0.5 * LAYER_M]
        return int(layer[np.argmin(dxy[layer])])

    def pick_place(self, pick_xyz: np.ndarray, place_xyz: np.ndarray, lift_m: float = 0.1, arc: bool = False) -> None:
        """Grasp the top layer at ``pick_xyz``, lift by ``lift_m``, carry, lay down at ``place_xyz``, release.

        ``arc=False`` flies up, across and down (a box); ``arc=True`` swings the grasped point along a half-ellipse
        in the vertical plane through pick and place, ``lift_m`` high at the middle, as a person flips a flap over
        its fold line: the fold line of a flap lies halfway between its landmark and the landmark's target, and on
        the arc the grasped point keeps its distance from it (a box path first lifts the point straight up, which
        stretches the flap over the fold and drags the garment along).

        The command passes :meth:`Workspace.check_pick_place`, the grasp check and :meth:`Workspace.check_path` of
        the path the gripper will fly from the grasped vertex before the simulator moves.
        Both grippers open first (a garment held in ``hanging`` falls before the pick).
        The grasped point is laid at ``place_xyz`` (its height clamped to the cloth's rest height on the table).
        The result is in :attr:`last_pick`.

        Raises:
            WorkspaceError: for a point, lift or speed outside the workspace limits.
            GraspError: when there is no cloth under ``pick_xyz``.
        """
        pick, place = self.workspace.check_pick_place(pick_xyz, place_xyz, lift_m, self.speed_mps)
        vertex = self.grasp_vertex(pick)
        # The gripper closes on the vertex where it is, which may lie above pick_xyz (a fold, a hanging garment):
        # the path actually flown is checked too, still before anything moves.
        path = self._flown_path("pick_place path", vertex, place, lift_m, arc)
        self._carry([vertex], [path])

    def pick_place_pair(
        self, picks_xyz: np.ndarray, places_xyz: np.ndarray, lifts_m: Sequence[float], arc: bool = False
    ) -> None:
        """Both grippers at once: gripper ``k`` grasps the top layer at ``picks_xyz[k]`` and lays it at
        ``places_xyz[k]`` along its own carry (:func:`carry_path`, ``lifts_m[k]`` high; a lift of 0 slides the point
        over the table), the two moving in step and arriving together, then both release.

        A garment laid out by one hand drags its other landmarks along (a stiff sheet moves as a whole); the
        second hand takes another landmark to its own target in the same motion, which stretches the cloth between
        them to the layout (a person laying out a towel by two corners).

        Every check runs before anything moves: :meth:`Workspace.check_pick_place` of each command, both grasps
        (and that they close on different vertices), both flown paths (:meth:`Workspace.check_path`), and the
        grippers' distance at every waypoint (at least :attr:`Workspace.min_gripper_separation_m`).
        The result (of gripper 0) is in :attr:`last_pick`.

        Raises:
            WorkspaceError: for a point, lift or speed outside the workspace limits, or grippers too close.
            GraspError: when there is no cloth under a pick, or both close on the same vertex.
        """
        picks = _per_gripper("picks_xyz", picks_xyz)
        places = _per_gripper("places_xyz", places_xyz)
        raw_lifts = _per_gripper("lifts_m", lifts_m)
        checked = [self.workspace.check_pick_place(picks[k], places[k], raw_lifts[k], self.speed_mps)
                   for k in range(NUM_GRIPPERS)]  # fmt: skip
        lifts = [self.workspace.check_lift(lift) for lift in raw_lifts]
        vertices = [self.grasp_vertex(pick) for pick, _ in checked]
        if vertices[0] == vertices[1]:
            raise GraspError(f"both grippers would close on the same cloth vertex ({vertices[0]})")
        paths = [self._flown_path(f"pick_place_pair path {k}", vertex, place, lifts[k], arc)
                 for k, ((_, place), vertex) in enumerate(zip(checked, vertices, strict=True))]  # fmt: skip
        gap = np.linalg.norm(paths[0] - paths[1], axis=1)
        if gap.min() < self.workspace.min_gripper_separation_m:
            i = int(np.argmin(gap))
            raise WorkspaceError(
                f"pick_place_pair: the grippers come {gap[i]:.3f} m apart at waypoint {i} "
                f"(at least {self.workspace.min_gripper_separation_m} m)"
            )
        self._carry(vertices, paths)

    def _flown_path(self, name: str, vertex: int, place: np.ndarray, lift_m: float, arc: bool) -> np.ndarray:
        """The checked waypoints a gripper closing on ``vertex`` (where it is now) flies to lay it at ``place``
        (its height clamped to the cloth's rest height on the table)."""
        start = np.array(self.data.flexvert_xpos[vertex])
        end = np.array([place[0], place[1], max(place[2], self._rest_z)])
        return self.workspace.check_path(name, carry_path(start, end, lift_m, arc), self.speed_mps)

    def _carry(self, vertices: Sequence[int], paths: Sequence[np.ndarray]) -> None:
        """Gripper ``k`` grasps ``vertices[k]`` and flies ``paths[k]`` (checked, equally long), all in step, dwelling
        0.1 s at the end; then all release and the cloth settles 0.1 s. Sets :attr:`last_pick` (gripper 0)."""
        self.release()
        for k, vertex in enumerate(vertices):
            self.grasp(k, vertex)
        steps, n = 0, len(paths[0])
        for i in range(1, n):
            targets = {k: path[i] for k, path in enumerate(paths)}
            steps += self._move_grippers(targets, self.speed_mps, dwell_s=0.1 if i == n - 1 else 0.0)
        self.release()
        settle = int(round(0.1 / self.physics.timestep_s))
        self.step(settle)
        slots = np.flatnonzero(self.garment.landmark_vertex == vertices[0])
        self.last_pick = PickPlaceResult(vertices[0], int(slots[0]) if slots.size else -1, steps + settle)

    # ------------------------------------------------------------------------------------------- reset
    def reset(self, state: str = "flat", seed: int = 0, settle_s: float = 0.3, jitter: bool = False) -> None:
        """Bring the garment into a named initial state (:data:`~cml.robot.sim.states.INITIAL_STATES`).

        Args:
            state: ``flat``, ``folded_*`` (analytic folds, then ``settle_s`` of physics), ``crumbled`` (picked at
                a random point, lifted, dropped and settled, twice) or ``hanging`` (held at two points by the two
                grippers, which stay closed).
            seed: randomness of ``crumbled`` and of jittered folds; the same ``(state, seed)`` gives the same
                result whatever happened before.
            settle_s: physics time after each fold of a geometric state; 0 keeps exactly the analytic shape with
                :data:`~cml.robot.sim.states.LAYER_M` layers, otherwise the folds are made one at a time by
                :meth:`stage_folds`, as round as the mesh can bend, each settling under gravity.
            jitter: shift/turn the fold lines randomly (seeded).

        Raises:
            ValueError: for an unknown state.
        """
        if state not in INITIAL_STATES:
            raise ValueError(f"unknown state {state!r}; known: {', '.join(INITIAL_STATES)}")
        rng = np.random.default_rng(seed)
        mujoco.mj_resetData(self.model, self.data)  # no history (warm starts, velocities) leaks into the new episode
        self.release()
        if state in GEOMETRIC_STATES:
            if settle_s == 0:
                v = geometric_state(self.garment, state, rng if jitter else None, layer_m=LAYER_M)
                self.set_vertices(v + np.array([0.0, 0.0, self._rest_z]))
            else:
                folds = state_folds(self.garment, state)
                self.stage_folds([jitter_fold(f, rng) for f in folds] if jitter else folds, settle_s)
        elif state == "crumbled":
            self.crumple(rng, drops=2)
        else:
            self.hang()
        self.state = state

    def stage_folds(self, folds: Sequence[Fold], settle_s: float = 0.3) -> None:
        """From flat, make ``folds`` one at a time, each followed by ``settle_s`` of physics (:meth:`settle`).

        A simulated fold is as round as the mesh can bend (diameter ``2 * spacing / pi``, at least
        :data:`~cml.robot.sim.states.LAYER_M`). A flap laid over lands one diameter above the cloth under where it
        lands (``local_top_m``, one mesh spacing): made all at once, the second of two folds started above the
        first fold's round, about 10 cm up for a long sleeve's folded sleeves, and part of it fell through the
        body (6-22 mesh edges through it on 19 of seeds 0-19, a cuff under the torso although the flap was laid
        over; one at a time: 5 of 20 with 2-13, docs/sim.md).
        """
        layer = max(LAYER_M, 2.0 * self.garment.spacing_m / np.pi)
        lift = np.array([0.0, 0.0, self._rest_z])
        v = self.garment.vertices
        steps: list[Fold | None] = list(folds) or [None]  # flat: settle once
        for fold in steps:
            if fold is not None:
                v = fold_vertices(v, fold, layer, local_top_m=self.garment.spacing_m)
            self.set_vertices(v + lift)
            self.settle(settle_s)
            v = self.vertices() - lift

    def crumple(self, rng: np.random.Generator, drops: int = 1) -> None:
        """From flat: ``drops`` times grasp a random vertex, lift it 0.25-0.45 m, shift it, drop it and settle."""
        self.set_vertices(self.garment.vertices + np.array([0.0, 0.0, self._rest_z]))
        dt = self.physics.timestep_s
        for _ in range(drops):
            vertex = int(rng.integers(self.garment.num_vertices))
            self.grasp(0, vertex)
            p = np.array(self.data.mocap_pos[self._mocap[0]])
            up = np.array([p[0] * 0.5, p[1] * 0.5, rng.uniform(0.25, 0.45)])
            self._move_grippers({0: up}, 1.0)
            over = up + np.array([*rng.uniform(-0.12, 0.12, size=2), 0.0])
            self._move_grippers({0: over}, 1.0)
            self.release(0)
            self.step(int(round(1.0 / dt)))

    def hang(self, settle_s: float = 0.8, rng: np.random.Generator | None = None, ruffle_m: float = 0.0) -> None:
        """Hold the garment up in the vertical plane ``y = 0`` by two points (shoulders / waist corners / top
        corners), front towards ``-y``, and let it hang for ``settle_s``; both grippers stay closed.

        ``ruffle_m`` (with ``rng``) starts the cloth that far out of its plane in a smooth random pattern: a real
        garment is never hung perfectly flat, and without it a perfectly planar sheet cannot buckle, so sleeves
        stay sticking out instead of falling.

        This stages the scene (the cloth is placed and the grippers close where it is, as :meth:`reset` does for
        every state); from here the two-gripper command :meth:`move_grippers` moves the held garment. A garment
        longer than about 0.68 m hangs with its held points above the default workspace box (``z <= 0.8 m``), so
        the motion check refuses to move it until the box allows that height."""
        g = self.garment
        if g.category_type == CATEGORY_TYPE_UPPER:
            names = ("shoulder_left", "shoulder_right")
        elif g.category_type == CATEGORY_TYPE_LOWER:
            names = ("left_waistline", "right_waistline")
        else:
            names = ("corner_top_left", "corner_top_right")
        held = [g.points[n] for n in names]
        flat = g.vertices
        top_y = float(flat[held, 1].max())
        height = max(0.75, float(flat[:, 1].max() - flat[:, 1].min()) + 0.12)
        # The front faces -y (the front camera); a two-layer garment's back panel hangs behind it.
        v = np.stack([flat[:, 0], -flat[:, 2], height + (flat[:, 1] - top_y)], 1)
        v[:, 2] = np.maximum(v[:, 2], self._rest_z)  # anything longer than the drop lies on the table
        if ruffle_m > 0:
            if rng is None:
                raise ValueError("hang: ruffle_m > 0 needs an rng")
            kx, kz = rng.uniform(4.0, 9.0, 2)
            px, pz = rng.uniform(0, 2 * np.pi, 2)
            v[:, 1] += ruffle_m * np.sin(kx * v[:, 0] + px) * np.cos(kz * v[:, 2] + pz)
        self.set_vertices(v)
        for i, vid in enumerate(held):
            self.grasp(i, vid)
        self.step(int(round(settle_s / self.physics.timestep_s)))

    # ----------------------------------------------------------------------------------------- observe
    def observe(self, camera: str = "top", depth: bool = True, mask: bool = True) -> Observation:
        """Render a camera and compute the ground truth of this frame.

        Returns:
            An :class:`~cml.robot.interface.Observation` with ``landmarks_px``, ``landmarks_visible``,
            ``landmarks_in_picture``, ``landmarks_xyz`` and ``mask`` filled (``depth`` zeros when ``depth=False``).
        """
        if camera not in self.cameras:
            raise ValueError(f"unknown camera {camera!r}; known: {', '.join(self.cameras)}")
        spec = self.cameras[camera]
        w, h = spec.width_px, spec.height_px
        if self.appearance.scene == "lab":
            self._pose_arms()
        if self._renderer is None:
            self._renderer = FrameRenderer(self.model)
        rgb, depth_m, mask_px = self._renderer.render(self.data, camera, w, h, depth, mask)
        cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        k = camera_intrinsics(self.model, cam_id, w, h)
        ext = camera_extrinsics(self.data, cam_id)
        xyz = self.landmarks_xyz()
        has = self.garment.has_landmark
        uv, z = project_points(np.nan_to_num(xyz), k, ext)
        in_pic = has & (z > 0) & in_image(uv, w, h)
        seen = landmark_visibility(
            self.model, self.data, self.data.cam_xpos[cam_id], self.garment.landmark_vertex, self._vertex_triangles
        )
        px = np.where(has[:, None], np.nan_to_num(uv), 0.0).astype(np.float32)
        return Observation(
            rgb=rgb,
            depth=depth_m if depth_m is not None else np.zeros((h, w), np.float32),
            intrinsics=k,
            extrinsics=ext,
            camera=camera,
            landmarks_px=px,
            landmarks_visible=(in_pic & seen).astype(np.uint8),
            landmarks_in_picture=in_pic.astype(np.uint8),
            landmarks_xyz=xyz,
            mask=mask_px,
            meta={"garment": self.garment.kind, "category": self.garment.category, "state": self.state},
        )

    def _pose_arms(self) -> None:
        """Lab scene: put the drawn arms where they hold the grippers (visual only), then recompute positions."""
        d = self.data
        for gripper, parts in zip(self._mocap, self._arm_mocap, strict=True):
            for slot, (pos, quat) in zip(parts, arm_part_poses(d.mocap_pos[gripper]), strict=True):
                d.mocap_pos[slot] = pos
                d.mocap_quat[slot] = quat
        self._forward_positions()

    def close(self) -> None:
        """Free the renderers' GL contexts."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
