"""Camera geometry: intrinsics, projection and back-projection against the simulator's renderer, homographies."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import cv2
import numpy as np
import pytest

from cml.robot.geometry import (
    TopDownView,
    apply_homography,
    fit_homography,
    fovy_from_focal,
    in_image,
    intrinsics_from_fovy,
    invert_homography,
    pixel_rays,
    pixels_to_table,
    project_points,
    table_to_image_homography,
)
from cml.robot.sim.garments import make_garment


def look_at(centre_m: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """(4, 4) world-to-camera (OpenCV frame) of a camera at ``centre_m`` looking at ``target_m``, image up ~ +z."""
    z = (target_m - centre_m) / np.linalg.norm(target_m - centre_m)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, -r @ centre_m
    return out


# ------------------------------------------------------------------------------------------------ no simulator
def test_intrinsics_from_the_field_of_view() -> None:
    k = intrinsics_from_fovy(np.pi / 2, 640, 480)  # tan(45 deg) = 1: f is half the height
    np.testing.assert_allclose(k, [[240, 0, 319.5], [0, 240, 239.5], [0, 0, 1]], atol=1e-12)
    assert fovy_from_focal(240.0, 480) == pytest.approx(np.pi / 2, abs=1e-15)
    assert intrinsics_from_fovy(fovy_from_focal(612.5, 300), 400, 300)[0, 0] == pytest.approx(612.5, rel=1e-12)
    with pytest.raises(ValueError, match="fovy_rad"):
        intrinsics_from_fovy(np.pi, 640, 480)
    with pytest.raises(ValueError, match="focal_px"):
        fovy_from_focal(0.0, 480)


def test_projection_and_back_projection_are_inverse_on_the_plane() -> None:
    k = intrinsics_from_fovy(np.deg2rad(50), 320, 240)
    ext = look_at(np.array([0.2, -0.9, 0.8]), np.array([0.0, 0.1, 0.0]))
    rng = np.random.default_rng(0)
    table = np.c_[rng.uniform(-0.4, 0.4, (50, 2)), np.full(50, 0.003)]
    uv, depth = project_points(table, k, ext)
    assert np.all(depth > 0)
    np.testing.assert_allclose(pixels_to_table(uv, k, ext, plane_z_m=0.003), table, atol=1e-9)
    # the principal point looks along the optical axis; a point behind the camera has no pixel
    origin, dirs = pixel_rays(np.array([[159.5, 119.5]]), k, ext)
    np.testing.assert_allclose(origin, [0.2, -0.9, 0.8], atol=1e-12)
    np.testing.assert_allclose(dirs[0], ext[2, :3], atol=1e-12)
    behind = project_points(origin - dirs[0], k, ext)[0]
    assert np.all(np.isnan(behind))
    # a ray above the horizon never meets the table
    assert np.all(np.isnan(pixels_to_table(np.array([[159.5, -5000.0]]), k, ext)))
    assert in_image(np.array([[-0.5, -0.5], [319.5, 239.5], [319.6, 0.0], [np.nan, 0.0]]), 320, 240).tolist() == [
        True, True, False, False]  # fmt: skip


def test_homography_round_trips() -> None:
    rng = np.random.default_rng(1)
    h = np.array([[1.2, 0.1, 30.0], [-0.05, 0.9, -12.0], [2e-4, -1e-4, 1.0]])
    pts = rng.uniform(0, 640, (100, 2))
    back = apply_homography(invert_homography(h), apply_homography(h, pts))
    np.testing.assert_allclose(back, pts, atol=1e-9)
    np.testing.assert_allclose(invert_homography(invert_homography(h)), h, atol=1e-12)
    # four exact correspondences fix it; more are fitted in the least-squares sense
    for n in (4, 25):
        np.testing.assert_allclose(fit_homography(pts[:n], apply_homography(h, pts[:n])), h, rtol=0, atol=1e-7)
    noisy = apply_homography(h, pts) + rng.normal(0, 0.05, pts.shape)
    assert np.abs(apply_homography(fit_homography(pts, noisy), pts) - apply_homography(h, pts)).max() < 0.1
    with pytest.raises(ValueError, match="degenerate"):
        fit_homography(np.array([[0, 0], [1, 1], [2, 2], [3, 3.0]]), pts[:4])
    with pytest.raises(ValueError, match="N >= 4"):
        fit_homography(pts[:3], pts[:3])
    with pytest.raises(ValueError, match="singular"):
        invert_homography(np.diag([1.0, 1.0, 0.0]))


def test_table_homography_agrees_with_the_projection() -> None:
    k = intrinsics_from_fovy(np.deg2rad(45), 640, 480)
    ext = look_at(np.array([-0.3, -0.8, 1.1]), np.array([0.05, 0.0, 0.0]))
    xy = np.random.default_rng(2).uniform(-0.3, 0.3, (40, 2))
    uv, _ = project_points(np.c_[xy, np.full(40, 0.002)], k, ext)
    h = table_to_image_homography(k, ext, plane_z_m=0.002)
    np.testing.assert_allclose(apply_homography(h, xy), uv, atol=1e-8)
    np.testing.assert_allclose(apply_homography(invert_homography(h), uv), xy, atol=1e-10)


def test_the_virtual_camera_maps_table_points_to_the_expected_pixels() -> None:
    view = TopDownView(centre_xy_m=(0.1, -0.05), width_px=401, height_px=301, px_per_m=400.0)
    table = np.array([[0.1, -0.05], [0.2, -0.05], [0.1, 0.05], [0.0, -0.3]])
    # centre at the image centre (200, 150); +x to the right, +y up, 400 px per metre
    np.testing.assert_allclose(view.to_view_px(table), [[200, 150], [240, 150], [200, 110], [160, 250]], atol=1e-9)
    # the image's bottom edge along the table's +y axis: +y to the right, +x down
    turned = TopDownView(centre_xy_m=(0.1, -0.05), width_px=401, height_px=301, px_per_m=400.0,
                         bottom_axis_rad=np.pi / 2)  # fmt: skip
    np.testing.assert_allclose(turned.to_view_px(table), [[200, 150], [200, 190], [240, 150], [100, 110]], atol=1e-9)
    # a table edge along the chosen axis is a row of the view (parallel to the bottom edge)
    a = 0.3
    edge = np.array([[0.0, 0.0], [np.cos(a), np.sin(a)]]) * 0.2
    px = TopDownView(bottom_axis_rad=a).to_view_px(edge)
    assert px[1, 1] == pytest.approx(px[0, 1], abs=1e-9) and px[1, 0] > px[0, 0]
    back = view.to_table_m(view.to_view_px(table))
    np.testing.assert_allclose(back, np.c_[table, np.zeros(4)], atol=1e-12)
    with pytest.raises(ValueError, match="px_per_m"):
        TopDownView(px_per_m=0.0)


def test_geometry_imports_numpy_only() -> None:
    code = ("import sys, cml.robot.geometry; bad = {'torch', 'mujoco', 'cv2'} & set(sys.modules); "
            "assert not bad, bad")  # fmt: skip
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------------------- the simulator's truth
@pytest.fixture(scope="module")
def flat_world():  # type: ignore[no-untyped-def]
    from cml.robot.sim.world import GarmentWorld

    w = GarmentWorld(make_garment("tee", spacing_m=0.05))
    w.reset("flat", settle_s=0.0)
    yield w
    w.close()


@pytest.mark.parametrize("camera", ["top", "oblique", "front"])
def test_back_projection_agrees_with_the_rendered_depth(flat_world, camera: str) -> None:  # type: ignore[no-untyped-def]
    """Table pixels back-projected onto z = 0 land where the renderer's depth buffer puts them (within 1 mm), and
    garment pixels onto the cloth's top surface (vertex height + the sheet's collision radius)."""
    w = flat_world
    obs = w.observe(camera)
    assert obs.mask is not None
    h, wd = obs.depth.shape
    vs, us = (a.ravel() for a in np.mgrid[0:h:5, 0:wd:5])
    uv = np.c_[us, vs].astype(np.float64)
    depth, mask = obs.depth[vs, us], obs.mask[vs, us]
    origin, dirs = pixel_rays(uv, obs.intrinsics, obs.extrinsics)
    rendered = origin + (depth / (dirs @ obs.extrinsics[2, :3]))[:, None] * dirs  # the depth buffer's 3D points
    table = ~mask & (depth > 0)
    got = obs.pixels_to_table(uv[table])
    assert table.sum() > 1000 and np.linalg.norm(got - rendered[table], axis=1).max() < 1e-3
    surface_z = float(w.vertices()[:, 2].mean()) + w.physics.radius_m
    cloth = obs.pixels_to_table(uv[mask], plane_z_m=surface_z)
    err = np.linalg.norm(cloth - rendered[mask], axis=1)
    assert mask.sum() > 100 and np.quantile(err, 0.9) < 1e-3  # the rest are the sheet's rounded rim


@pytest.mark.parametrize("camera", ["top", "oblique"])
def test_a_projected_garment_vertex_back_projects_onto_the_table(flat_world, camera: str) -> None:  # type: ignore[no-untyped-def]
    w = flat_world
    obs = w.observe(camera, depth=False, mask=False)
    v = w.vertices()
    lying = np.abs(v[:, 2] - v[:, 2].mean()) < 1e-9
    assert lying.all()  # the flat state lies at one height
    uv, _ = obs.project(v)
    assert np.all(in_image(uv, obs.rgb.shape[1], obs.rgb.shape[0]))
    back = obs.pixels_to_table(uv, plane_z_m=float(v[0, 2]))
    assert np.linalg.norm(back - v, axis=1).max() < 1e-3
    # ... and the landmarks the simulator reports in pixels do too
    assert obs.landmarks_px is not None and obs.landmarks_xyz is not None
    has = w.garment.has_landmark
    lm = obs.pixels_to_table(obs.landmarks_px[has].astype(np.float64), plane_z_m=float(v[0, 2]))
    assert np.linalg.norm(lm - obs.landmarks_xyz[has], axis=1).max() < 1e-3  # float32 pixels: ~1e-5 m


def test_the_virtual_view_of_two_cameras_is_the_same_picture(flat_world) -> None:  # type: ignore[no-untyped-def]
    """The garment mask of the top and the oblique camera, each warped to one virtual top-down view, coincide."""
    w = flat_world
    surface_z = float(w.vertices()[:, 2].mean()) + w.physics.radius_m
    view = TopDownView(width_px=320, height_px=240, px_per_m=300.0, plane_z_m=surface_z)
    warped = {}
    for camera in ("top", "oblique"):
        obs = w.observe(camera, depth=False)
        assert obs.mask is not None
        h = view.from_camera(obs.intrinsics, obs.extrinsics)
        warped[camera] = cv2.warpPerspective(obs.mask.astype(np.uint8), h, view.size_px, flags=cv2.INTER_NEAREST) > 0
        # vertices seen by this camera map through H (of their own plane) to where the view puts them on the table
        at_vertices = replace(view, plane_z_m=float(w.vertices()[0, 2]))
        uv, _ = obs.project(w.vertices())
        h_v = at_vertices.from_camera(obs.intrinsics, obs.extrinsics)
        np.testing.assert_allclose(apply_homography(h_v, uv), at_vertices.to_view_px(w.vertices()), atol=1e-6)
    a, b = warped["top"], warped["oblique"]
    iou = (a & b).sum() / (a | b).sum()
    assert a.sum() > 20000 and iou > 0.98, iou  # a view 3 cm off the cloth plane scores 0.87
    # the top camera looks straight down at the table centre: its view is the camera image rescaled
    ys, xs = np.nonzero(a)
    assert abs(xs.mean() - 159.5) < 3 and abs(ys.mean() - 119.5) < 8  # a tee: more cloth in the sleeves' half
