"""Offscreen rendering (set ``MUJOCO_GL=egl``; Mesa renders on the CPU) and per-frame ground truth.

Visibility of a landmark is decided by a ray cast against the cloth, not by a depth-buffer test (unreliable at
grazing angles): a ray from the camera centre towards the landmark vertex is intersected with the flex faces
(``mujoco.mj_rayFlex``, which also reports the vertex nearest to the hit). The landmark is visible when

* nothing is hit before the landmark (the hit lies within ``tol_m`` of the landmark's distance), or
* the first hit lies on the landmark's own neighbourhood of the surface: the reported vertex is within two
  mesh edges of the landmark vertex (the ray grazes the triangles around the landmark itself);

and it is hidden when the first hit is a flex element that is not adjacent to the landmark, or any visible
(drawn) geom is hit first (``mujoco.mj_ray``; the grippers live in a geom group that is not drawn).
"""

from __future__ import annotations

import mujoco
import numpy as np

from cml.robot.sim.scene import GRIPPER_GROUP

#: 1 for geom groups the renderer draws (mjvOption default: groups 0-2), as ``mj_ray`` wants it.
DRAWN_GROUPS = np.array([1 if g < GRIPPER_GROUP else 0 for g in range(6)], np.uint8)


def camera_intrinsics(model: mujoco.MjModel, camera_id: int, width_px: int, height_px: int) -> np.ndarray:
    """(3, 3) ``K`` of a MuJoCo camera rendered at ``width_px x height_px`` (integer coordinates at pixel centres)."""
    f = 0.5 * height_px / np.tan(np.deg2rad(float(model.cam_fovy[camera_id])) / 2)
    return np.array([[f, 0, (width_px - 1) / 2], [0, f, (height_px - 1) / 2], [0, 0, 1]], np.float64)


def camera_extrinsics(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """(4, 4) world-to-camera transform in the OpenCV camera frame (x right, y down, z forward)."""
    r_world_cam = data.cam_xmat[camera_id].reshape(3, 3)  # columns: camera x (right), y (up), z (backwards)
    r = np.diag([1.0, -1.0, -1.0]) @ r_world_cam.T
    t = -r @ data.cam_xpos[camera_id]
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, t
    return out


class FrameRenderer:
    """RGB, depth and garment mask of one camera, with one :class:`mujoco.Renderer` per image size."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def _get(self, width_px: int, height_px: int) -> mujoco.Renderer:
        key = (width_px, height_px)
        if key not in self._renderers:
            self._renderers[key] = mujoco.Renderer(self.model, height_px, width_px)
        return self._renderers[key]

    def render(
        self, data: mujoco.MjData, camera: str, width_px: int, height_px: int, depth: bool = True, mask: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Render one camera.

        Returns:
            ``(rgb (H, W, 3) uint8, depth (H, W) float32 metres or None, mask (H, W) bool or None)``; depth is 0
            where nothing was drawn.
        """
        r = self._get(width_px, height_px)
        r.update_scene(data, camera=camera)
        rgb = r.render().copy()
        depth_m = mask_px = None
        if depth:
            r.enable_depth_rendering()
            r.update_scene(data, camera=camera)
            depth_m = r.render().astype(np.float32)
            r.disable_depth_rendering()
            far = float(self.model.vis.map.zfar * self.model.stat.extent)
            depth_m[depth_m >= 0.999 * far] = 0.0
        if mask:
            r.enable_segmentation_rendering()
            r.update_scene(data, camera=camera)
            seg = r.render()
            r.disable_segmentation_rendering()
            mask_px = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_FLEX)
        return rgb, depth_m, mask_px

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()


def landmark_visibility(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera_xyz: np.ndarray,
    vertex_ids: np.ndarray,
    neighbours: list[set[int]],
    flex_id: int = 0,
    tol_m: float = 2e-3,
) -> np.ndarray:
    """Whether each landmark vertex is seen from ``camera_xyz`` (see the module docstring for the rule).

    Args:
        model: the compiled world.
        data: its current state (after ``mj_forward``).
        camera_xyz: (3,) camera centre, world metres.
        vertex_ids: (K,) flex vertex index per landmark, -1 for an absent landmark (reported not visible).
        neighbours: per flex vertex, the vertex ids of its own surface patch (e.g. its 2-ring).
        flex_id: the cloth's flex index.
        tol_m: how far before the landmark a hit still counts as the landmark itself.

    Returns:
        (K,) bool.
    """
    cam = np.asarray(camera_xyz, np.float64)
    out = np.zeros(len(vertex_ids), bool)
    hit_vertex = np.zeros(1, np.int32)
    geom = np.zeros(1, np.int32)
    adr = int(model.flex_vertadr[flex_id])
    for k, vid in enumerate(np.asarray(vertex_ids).tolist()):
        if vid < 0:
            continue
        target = data.flexvert_xpos[adr + vid]
        vec = target - cam
        dist = float(np.linalg.norm(vec))
        unit = vec / dist
        t_geom = mujoco.mj_ray(model, data, cam, unit, DRAWN_GROUPS, 1, -1, geom)
        if t_geom >= 0 and geom[0] >= 0 and t_geom < dist - tol_m:
            continue  # a drawn geom (table, obstacle) is in front
        t_flex = mujoco.mj_rayFlex(model, data, 0, 0, 0, 1, 0, flex_id, cam, unit, hit_vertex)
        if t_flex < 0 or t_flex >= dist - tol_m:
            out[k] = True
        else:
            out[k] = int(hit_vertex[0]) in neighbours[vid]
    return out
