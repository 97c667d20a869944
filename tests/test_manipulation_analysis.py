"""The analysis step: homographies between the camera, the virtual top-down view and the table; the garment's
contour; the landmark uncertainty; table-plane landmarks against the simulator's ground truth."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from cml.data.codec import HeatmapCodec
from cml.robot.geometry import apply_homography, invert_homography, project_points
from cml.robot.interface import Observation
from cml.robot.manipulation.analysis import (
    GivenCategory,
    Percept,
    analyse,
    garment_contour,
    landmark_uncertainty,
    make_view,
    segment_garment,
)
from cml.robot.manipulation.config import OracleConfig, StretchConfig, load_config
from cml.robot.manipulation.oracle import OraclePerception


@pytest.fixture(scope="module")
def config() -> StretchConfig:
    return load_config()[0]


def camera(pos: tuple[float, float, float], look: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """K and world-to-camera extrinsics (OpenCV frame) of a 640x480 camera at ``pos`` looking at ``look``."""
    f = 0.5 * 480 / np.tan(np.deg2rad(22.5))
    k = np.array([[f, 0, 319.5], [0, f, 239.5], [0, 0, 1]])
    z = np.asarray(look, float) - pos
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    ext = np.eye(4)
    ext[:3, :3], ext[:3, 3] = r, -r @ np.asarray(pos, float)
    return k, ext


def test_view_table_round_trip(config: StretchConfig) -> None:
    view = make_view(config)
    pts = np.random.default_rng(0).uniform(-0.5, 0.5, size=(50, 2))
    back = view.to_table_m(view.to_view_px(pts))
    assert np.allclose(back[:, :2], pts, atol=1e-12)
    assert np.allclose(back[:, 2], config.plane_z_m)
    # the view's bottom edge runs along +x, +y points up the image
    a, b = view.to_view_px(np.array([[0.0, 0.0], [0.1, 0.0]])), view.to_view_px(np.array([[0.0, 0.1]]))
    assert b[0, 1] < a[0, 1] and a[1, 0] > a[0, 0] and abs(a[1, 1] - a[0, 1]) < 1e-9


@pytest.mark.parametrize("pos", [(0.0, 0.0, 1.45), (0.05, -0.95, 1.0), (0.3, 0.2, 1.2)])
def test_camera_view_homography_round_trip(config: StretchConfig, pos: tuple[float, float, float]) -> None:
    k, ext = camera(pos, (0.0, 0.0, 0.0))
    view = make_view(config)
    h = view.from_camera(k, ext)
    table = np.random.default_rng(1).uniform(-0.3, 0.3, size=(40, 2))
    cam_px, _ = project_points(np.c_[table, np.full(len(table), config.plane_z_m)], k, ext)
    # camera pixels of table points land where the view puts those points, and back
    assert np.allclose(apply_homography(h, cam_px), view.to_view_px(table), atol=1e-6)
    assert np.allclose(apply_homography(invert_homography(h), view.to_view_px(table)), cam_px, atol=1e-6)


def test_sharp_heatmap_is_more_certain_than_a_blurred_one(config: StretchConfig) -> None:
    point = np.array([[30.3, 25.7]])
    weights = np.ones(1)
    u = {}
    for sigma in (1.5, 4.0):
        codec = HeatmapCodec((64, 64), (64, 64), sigma=sigma)
        decoded = HeatmapCodec((64, 64), (64, 64), sigma=2.0, cov_radius=12).decode(codec.encode(point, [1]))
        u[sigma] = landmark_uncertainty(decoded.covariance, weights, config.view_px_per_m)[0]
    assert u[4.0] > 3 * u[1.5] > 0
    # weights scale U_i, and a non-finite covariance is infinitely uncertain
    cov = np.stack([np.eye(2), np.full((2, 2), np.nan)])
    assert landmark_uncertainty(cov, np.array([2.0, 1.0]), 1.0).tolist() == [2.0, np.inf]


def test_segmentation_and_contour_find_the_garment() -> None:
    img = np.full((200, 300, 3), (140, 140, 150), np.uint8)
    img[50:120, 80:220] = (190, 50, 50)
    mask = segment_garment(img, 60.0)
    contour = garment_contour(mask)
    assert contour[:, 0].min() == 80 and contour[:, 0].max() == 219
    assert contour[:, 1].min() == 50 and contour[:, 1].max() == 119
    assert len(garment_contour(np.zeros((10, 10), bool))) == 0


class FixedPerception:
    """Reports fixed view pixels with a covariance per landmark."""

    def __init__(self, px: np.ndarray, sigma_px: np.ndarray) -> None:
        self.px, self.sigma_px = px, sigma_px

    def perceive(self, view_rgb: np.ndarray, bbox_px: np.ndarray, observation: Observation,
                 camera_to_view: np.ndarray) -> Percept:  # fmt: skip
        cov = self.sigma_px[:, None, None] ** 2 * np.eye(2)[None]
        return Percept(self.px, cov, "Tee", 0.9)


def test_analysis_maps_landmarks_to_the_table_and_thresholds_uncertainty(config: StretchConfig) -> None:
    k, ext = camera((0.0, 0.0, 1.45), (0.0, 0.0, 0.0))
    view = make_view(config)
    h = view.from_camera(k, ext)
    # a red square garment seen by the camera
    square = np.array([[-0.15, -0.1], [0.15, -0.1], [0.15, 0.1], [-0.15, 0.1]])
    img = np.full((480, 640, 3), (140, 140, 150), np.uint8)
    corners = apply_homography(invert_homography(h), view.to_view_px(square))
    cv2.fillPoly(img, [corners.round().astype(np.int32)], (190, 50, 50))
    obs = Observation(img, np.zeros((480, 640), np.float32), k, ext)
    table = np.random.default_rng(2).uniform(-0.1, 0.1, size=(8, 2))
    sigma = np.array([1.0, 2.0, 3.0, 20.0, 1.0, 1.0, 50.0, 1.0])
    a = analyse(obs, FixedPerception(view.to_view_px(table), sigma), config)
    assert np.allclose(a.landmarks_xy_m, table, atol=1e-9)
    assert np.allclose(a.uncertainty_m2, sigma**2 / config.view_px_per_m**2)
    assert a.certain.tolist() == (sigma**2 / config.view_px_per_m**2 < config.landmark_limit_m2).tolist()
    assert a.area_m2 == pytest.approx(0.06, rel=0.05)
    assert np.allclose(a.centre_xy_m, 0.0, atol=0.005)
    assert a.category == "Tee" and a.category_certain
    # a landmark beside the cloth is not certain when off_cloth_m asks (a landmark is a point of the cloth)
    beside = table.copy()
    beside[0] = (0.15 + 0.05, 0.0)  # 5 cm right of the square's edge
    b = analyse(obs, FixedPerception(view.to_view_px(beside), np.ones(8)), replace(config, off_cloth_m=0.03))
    assert not b.certain[0] and b.certain[1:].all()
    assert analyse(obs, FixedPerception(view.to_view_px(beside), np.ones(8)), config).certain.all()


def test_a_given_category_replaces_the_classification_and_keeps_the_landmarks() -> None:
    inner = FixedPerception(np.arange(16, dtype=np.float64).reshape(8, 2), np.full(8, 2.0))
    args = (np.zeros((4, 4, 3), np.uint8), np.zeros(4), Observation(np.zeros((4, 4, 3), np.uint8),
            np.zeros((4, 4), np.float32), np.eye(3), np.eye(4)), np.eye(3))  # fmt: skip
    want = inner.perceive(*args)
    got = GivenCategory(inner, "none").perceive(*args)
    assert (got.category, got.category_prob) == ("none", 1.0) and want.category == "Tee"
    assert np.array_equal(got.landmarks_px, want.landmarks_px) and np.array_equal(got.covariance_px2,
                                                                                   want.covariance_px2)
    with pytest.raises(ValueError, match="unknown category 'towel'"):
        GivenCategory(inner, "towel")


class _SpotDetector:
    """Finds each landmark as the centroid of its coloured spot (turns with the image), or, ``fixed``, always at
    the same pixels (does not)."""

    def __init__(self, colours: np.ndarray, fixed: np.ndarray | None = None) -> None:
        self.colours, self.fixed = colours, fixed

    def detect(self, image: np.ndarray, bbox: np.ndarray) -> SimpleNamespace:
        if self.fixed is not None:
            lm = self.fixed
        else:
            lm = np.array([np.argwhere(np.abs(image.astype(int) - c).sum(-1) < 60)[:, ::-1].mean(0)
                           for c in self.colours])  # fmt: skip
        return SimpleNamespace(landmarks=lm.astype(np.float32), covariance=np.tile(np.eye(2, dtype=np.float32),
                               (8, 1, 1)), category_name="Tee", category_probs=np.array([1.0]), category=0)  # fmt: skip


def test_turned_views_add_the_spread_of_landmarks_that_do_not_turn_with_the_garment() -> None:
    from cml.robot.manipulation.analysis import OnnxPerception

    img = np.full((200, 240, 3), 120, np.uint8)
    colours = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 0], [255, 0, 255], [0, 255, 255],
                        [255, 255, 255], [0, 0, 0]])  # fmt: skip
    centres = np.array([[70, 70], [100, 62], [131, 75], [64, 101], [137, 98], [72, 131], [99, 138], [128, 126]], float)
    for c, (x, y) in zip(colours, centres, strict=True):
        cv2.circle(img, (int(x), int(y)), 5, tuple(int(v) for v in c), -1)
    box = np.array([50.0, 50.0, 150.0, 150.0])
    obs = Observation(img, np.zeros((200, 240), np.float32), np.eye(3), np.eye(4))
    perception = OnnxPerception.__new__(OnnxPerception)
    perception.rotations_deg = (-10.0, 10.0)
    perception.detector = _SpotDetector(colours)
    turning = perception.perceive(img, box, obs, np.eye(3))
    assert np.allclose(turning.covariance_px2, np.eye(2), atol=0.3)  # estimates agree: covariance barely grows
    perception.detector = _SpotDetector(colours, fixed=centres)
    fixed = perception.perceive(img, box, obs, np.eye(3))
    # a landmark r px from the box's centre, turned by 10 degrees and back, lands 2 r sin(5 deg) away
    r = np.linalg.norm(centres - (box[:2] + box[2:]) / 2 + 0.5, axis=1)
    spread = np.linalg.eigvalsh(fixed.covariance_px2 - np.eye(2))[:, -1]
    assert np.allclose(spread, (2 * r * np.sin(np.radians(5))) ** 2, rtol=0.05)
    assert np.array_equal(fixed.landmarks_px, centres.astype(np.float32).astype(np.float64))
    with pytest.raises(ValueError, match="network_rotations_deg"):
        StretchConfig(network_rotations_deg=(0.0,))


@pytest.mark.parametrize("state", ["flat", "folded_hem"])
def test_table_plane_landmarks_match_the_simulator_within_5mm(config: StretchConfig, state: str) -> None:
    from cml.robot.manipulation.evaluate import build_world

    world = build_world("tee", spacing_m=0.05)
    try:
        world.reset(state, seed=0)
        obs = world.observe("top")
        perception = OraclePerception(OracleConfig(), config.view_px_per_m, np.random.default_rng(0))
        a = analyse(obs, perception, config)
        truth = world.landmarks_xyz()
        seen = obs.landmarks_visible.astype(bool)
        err = np.linalg.norm(a.landmarks_xy_m[seen] - truth[seen, :2], axis=1)
        assert seen.sum() >= 4 and err.max() < 0.005, err
        assert a.certain.tolist() == seen.tolist()  # hidden hem landmarks are uncertain, the seen ones certain
        # the contour found in the warped image encloses the garment's vertices
        outline = a.contour_px.astype(np.float32).reshape(-1, 1, 2)
        vertices_px = a.view.to_view_px(world.vertices()[:, :2])
        inside = [cv2.pointPolygonTest(outline, (float(u), float(v)), True) for u, v in vertices_px]
        assert min(inside) > -3.0  # within 3 px (9 mm) of the outline
    finally:
        world.close()

