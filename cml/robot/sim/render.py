"""Offscreen rendering (set ``MUJOCO_GL=egl``; Mesa renders on the CPU) and per-frame ground truth.

Visibility of a landmark is decided by a ray cast against the cloth, not by a depth-buffer test (unreliable at
grazing angles): a ray from the camera centre towards the landmark vertex is intersected with the flex faces
(``mujoco.mj_rayFlex``, which hits the sheet's mid-surface) and with the drawn geoms (``mujoco.mj_ray``). The
landmark is visible when

* nothing is hit before the landmark (the first hit lies within ``tol_m`` of the landmark's distance), or
* the first hit lies on a flex element adjacent to the landmark vertex (a triangle that contains it). A ray aimed at
  a vertex meets the vertex's own (planar) triangles only at the vertex or when it runs within a triangle's plane,
  so this guard only decides grazing, edge-on rays and numerical ties, but it keeps the rule exact there;

and it is hidden when the first hit is a flex element not adjacent to the landmark (another part or layer of the
cloth) or a drawn geom (the grippers live in a geom group that is not drawn).
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np

from cml.robot.geometry import intrinsics_from_fovy
from cml.robot.sim.scene import GRIPPER_GROUP

#: 1 for geom groups the renderer draws (mjvOption default: groups 0-2), as ``mj_ray`` wants it.
DRAWN_GROUPS = np.array([1 if g < GRIPPER_GROUP else 0 for g in range(6)], np.uint8)


def camera_intrinsics(model: mujoco.MjModel, camera_id: int, width_px: int, height_px: int) -> np.ndarray:
    """(3, 3) ``K`` of a MuJoCo camera rendered at ``width_px x height_px`` (integer coordinates at pixel centres):
    reads the camera's ``fovy`` (degrees) and leaves the math to :func:`cml.robot.geometry.intrinsics_from_fovy`."""
    return intrinsics_from_fovy(np.deg2rad(float(model.cam_fovy[camera_id])), width_px, height_px)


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
    vertex_triangles: Mapping[int, np.ndarray],
    flex_id: int = 0,
    tol_m: float = 2e-3,
) -> np.ndarray:
    """Whether each landmark vertex is seen from ``camera_xyz`` (see the module docstring for the rule).

    Args:
        model: the compiled world.
        data: its current state (after ``mj_forward``).
        camera_xyz: (3,) camera centre, world metres.
        vertex_ids: (K,) flex vertex index per landmark, -1 for an absent landmark (reported not visible).
        vertex_triangles: for each landmark vertex, (T_v, 3) the vertex ids of the triangles that contain it.
        flex_id: the cloth's flex index.
        tol_m: how far before the landmark a hit still counts as the landmark itself.

    Returns:
        (K,) bool.
    """
    cam = np.asarray(camera_xyz, np.float64)
    out = np.zeros(len(vertex_ids), bool)
    hit_vertex = np.zeros(1, np.int32)
    adr = int(model.flex_vertadr[flex_id])
    xpos = data.flexvert_xpos[adr : adr + int(model.flex_vertnum[flex_id])]
    geom = np.zeros(1, np.int32)
    for k, vid in enumerate(np.asarray(vertex_ids).tolist()):
        if vid < 0:
            continue
        target = xpos[vid]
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
            out[k] = point_on_triangles(cam + t_flex * unit, xpos[vertex_triangles[vid]])
    return out


def point_on_triangles(point: np.ndarray, triangles: np.ndarray, tol_m: float = 1e-6) -> bool:
    """Whether ``point`` (3,) lies on one of ``triangles`` (T, 3, 3) world metres (within ``tol_m``)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac, ap = b - a, c - a, point - a
    n = np.cross(ab, ac)
    area2 = np.linalg.norm(n, axis=1)
    ok = area2 > 1e-12
    n_unit = n[ok] / area2[ok, None]
    off_plane = np.abs(np.sum(ap[ok] * n_unit, axis=1))
    # Barycentric coordinates of the projection onto each triangle's plane.
    w_c = np.sum(np.cross(ab[ok], ap[ok]) * n_unit, axis=1) / area2[ok]
    w_b = np.sum(np.cross(ap[ok], ac[ok]) * n_unit, axis=1) / area2[ok]
    eps = tol_m / np.sqrt(area2[ok])
    inside = (w_b >= -eps) & (w_c >= -eps) & (w_b + w_c <= 1 + eps) & (off_plane <= tol_m)
    return bool(np.any(inside))
