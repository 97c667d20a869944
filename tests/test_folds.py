"""Fold detectors: depth units, table plane, polygon, watershed, bumpiness, pick/place, both full pipelines."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds import (
    FoldConfig,
    RenderConfig,
    detect_folds,
    detect_folds_improved,
    detect_folds_paper,
    draw_detection,
    generate_scene,
    improved_config,
    paper_config,
)
from cml.classic.folds.evaluate import score_detection
from cml.classic.folds.pipeline import bumpiness_paths, highest_region, paper_pick_place, watershed_regions
from cml.classic.folds.preprocess import (
    contour_polygon,
    depth_to_metres,
    fit_table_plane,
    height_above_plane,
    polygon_edges,
    reflect_across_line_on_plane,
    sample_line,
)

CLEAN = RenderConfig(noise_sigma_m=0.0, correlated_sigma_m=0.0, quant_step_m=0.0, dropout_frac=0.0, dropout_blobs=0)


def test_depth_units_detected_by_dtype() -> None:
    mm = np.full((20, 30), 850, np.uint16)
    mm[0, 0] = 0
    m, valid = depth_to_metres(mm)
    assert m.dtype == np.float32 and m[1, 1] == pytest.approx(0.85)
    assert not valid[0, 0] and m[0, 0] == 0
    f = mm.astype(np.float32) / 1000
    f[0, 1] = np.nan
    m2, valid2 = depth_to_metres(f)
    assert m2[1, 1] == pytest.approx(0.85) and not valid2[0, 1]


def test_depth_bad_input_errors_name_the_problem() -> None:
    with pytest.raises(TypeError, match="int32"):
        depth_to_metres(np.ones((20, 30), np.int32))
    with pytest.raises(ValueError, match="metres"):
        depth_to_metres(np.full((20, 30), 850.0, np.float32))  # millimetres passed as float
    with pytest.raises(ValueError, match="2-D"):
        depth_to_metres(np.ones((2, 20, 30), np.uint16))


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="smooth_px"):
        FoldConfig(smooth_px=10)
    with pytest.raises(ValueError, match="background"):
        FoldConfig(background="lidar")  # type: ignore[arg-type]
    assert paper_config().height_source == "raw" and improved_config().height_source == "plane"


def test_table_plane_recovered_under_tilt_and_a_garment() -> None:
    h, w = 120, 160
    vs, us = np.mgrid[0:h, 0:w]
    inv = 1.0 / 0.9 + 2e-4 * (us - 80) - 1e-4 * (vs - 60)  # a tilted plane is linear in 1/z
    table = 1.0 / inv
    depth = table.copy()
    depth[30:90, 40:120] -= 0.006  # a 6 mm garment on a third of the view
    cfg = FoldConfig()
    coef = fit_table_plane(depth.astype(np.float32), np.ones((h, w), bool), cfg)
    height = height_above_plane(depth.astype(np.float32), np.ones((h, w), bool), coef)
    assert np.abs(height[:20]).max() < 2e-4
    assert np.median(height[40:80, 50:110]) == pytest.approx(0.006, abs=3e-4)


def test_polygon_is_closed_and_follows_the_mask() -> None:
    mask = np.zeros((100, 120), bool)
    mask[20:80, 30:100] = True
    poly = contour_polygon(mask, FoldConfig())
    assert len(poly) == 4
    a, b = polygon_edges(poly)
    assert np.allclose(b[-1], a[0])  # the last edge closes the polygon
    assert set(np.round(poly[:, 0]).astype(int)) == {30, 99}


def test_sample_line_handles_vertical_paths() -> None:
    ramp = np.tile(np.arange(50, dtype=np.float32)[:, None], (1, 10))
    vals = sample_line(ramp, np.array([5.0, 10.0]), np.array([5.0, 40.0]), 2.0)
    assert vals[0] == pytest.approx(10) and vals[-1] == pytest.approx(40)
    assert np.all(np.diff(vals) > 0)


def _two_layer_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Garment 60x100 px with a flap over its left 30 px: (gray heights, garment, flap)."""
    gray = np.zeros((120, 160), np.uint8)
    garment = np.zeros_like(gray, bool)
    garment[30:90, 30:130] = True
    flap = np.zeros_like(garment)
    flap[30:90, 30:60] = True
    gray[garment] = 100
    gray[flap] = 200
    return gray, garment, flap


def test_watershed_highest_region_is_the_flap() -> None:
    gray, garment, flap = _two_layer_scene()
    cfg = FoldConfig()
    labels = watershed_regions(gray, garment, cfg)
    assert labels[~garment].max() == 0 and labels[garment].min() >= 1
    heights, found = highest_region(labels, gray, garment, cfg)
    assert len(heights) == labels.max()
    inter, union = (found & flap).sum(), (found | flap).sum()
    assert inter / union > 0.9


def test_bumpiness_counts_the_step_only_on_paths_that_leave_the_flap() -> None:
    gray, garment, flap = _two_layer_scene()
    poly = contour_polygon(garment, FoldConfig())
    centre = np.array([44.5, 59.5], np.float32)
    paths = bumpiness_paths(centre, poly, gray.astype(np.float32), FoldConfig())
    by_side = {round(float(p.end[0])): p.score for p in paths if abs(p.end[1] - 59.5) < 2}
    assert by_side[30] < 1.0  # towards the crease (left edge): stays on the flap
    assert by_side[129] == pytest.approx(100.0, abs=1.0)  # towards the right edge: one step down of 100


def test_paper_pick_on_free_edge_and_place_reflected_through_the_edge() -> None:
    _, garment, flap = _two_layer_scene()
    centre = np.array([44.5, 59.5], np.float32)
    pick, place, edge = paper_pick_place(centre, np.array([30.0, 59.5], np.float32), flap, garment)
    assert pick[0] == pytest.approx(59, abs=1.5)  # the free edge, away from the garment border
    assert edge[0] == pytest.approx(30, abs=1.0)
    assert place == pytest.approx(2 * edge - pick, abs=1e-3)


def test_plane_reflection_is_a_mirror_on_a_fronto_parallel_table() -> None:
    coef = np.array([0.0, 0.0, 1.0 / 0.8])
    out = reflect_across_line_on_plane(
        np.array([300.0, 200.0]), np.array([320.0, 0.0]), np.array([320.0, 479.0]), coef, 525.0, (480, 640)
    )
    assert out == pytest.approx([340.0, 200.0], abs=1e-3)


@pytest.mark.parametrize("scene_type", ["towel_single", "tee_single", "oblique_single"])
def test_improved_unfolds_clean_scenes(scene_type: str) -> None:
    scene = generate_scene(scene_type, 2, seed=3, config=CLEAN)  # index 2: 3 mm cloth
    det = detect_folds_improved(scene.depth_mm, scene.rgb)
    m = score_detection(scene, det.pick, det.place)
    assert m["angle_deg"] < 5 and m["pick_on_flap"] == 1 and m["success"] == 1


def test_improved_unfolds_a_noisy_quantised_towel() -> None:
    scene = generate_scene("towel_single", 2, seed=0)
    det = detect_folds(scene.depth_mm, scene.rgb, method="improved")
    m = score_detection(scene, det.pick, det.place)
    assert m["success"] == 1 and m["angle_deg"] < 10


def test_oracle_segmentation_replaces_steps_one_and_two() -> None:
    scene = generate_scene("tee_single", 1, seed=0)
    det = detect_folds_paper(scene.depth_mm, scene.rgb, oracle_garment=scene.garment, oracle_flap=scene.flap)
    assert det.method == "paper+oracle"
    assert np.array_equal(det.garment, scene.garment) and np.array_equal(det.flap, scene.flap & scene.garment)
    assert scene.flap[int(round(det.pick[1])), int(round(det.pick[0]))]


def test_both_detectors_answer_in_both_depth_units_with_a_full_result() -> None:
    scene = generate_scene("shirt_single", 0, seed=0)
    metres = scene.depth_mm.astype(np.float32) / 1000.0
    for method in ("paper", "improved"):
        a = detect_folds(scene.depth_mm, None, method=method)  # type: ignore[arg-type]
        b = detect_folds(metres, None, method=method)  # type: ignore[arg-type]
        assert np.allclose(a.pick, b.pick, atol=0.5) and np.allclose(a.place, b.place, atol=0.5)
        assert a.table[int(a.pick[1]), int(a.pick[0])] and a.table[int(a.place[1]), int(a.place[0])]
        assert np.linalg.norm(a.direction) == pytest.approx(1.0, abs=1e-5)
        assert len(a.paths) >= 3 and 0 <= a.chosen < len(a.paths)
        assert {"background", "polygon", "heightmap", "pick_place", "total"} <= set(a.timings_ms)
        fig = draw_detection(a, metres, method)
        assert fig.shape == (*scene.depth_mm.shape, 3) and fig.dtype == np.uint8
        assert np.array_equal(a.figure(metres), fig)
        px, py = np.round(a.pick).astype(int)
        assert tuple(fig[py, px]) == (255, 0, 0)  # the pick is drawn as a red dot


def test_rgb_must_be_registered_for_hsv() -> None:
    scene = generate_scene("towel_single", 0, seed=0)
    with pytest.raises(ValueError, match="registered"):
        detect_folds_paper(scene.depth_mm, scene.rgb[:200])
    with pytest.raises(ValueError, match="needs an rgb"):
        detect_folds_paper(scene.depth_mm, None, paper_config(background="hsv"))
    with pytest.raises(ValueError, match="method"):
        detect_folds(scene.depth_mm, method="magic")  # type: ignore[arg-type]
