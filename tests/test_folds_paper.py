"""The paper's fold detector: watershed, bumpiness (as its authors ran it), pick and place, oracle segmentation."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds import RenderConfig, generate_scene
from cml.classic.folds.config import FoldConfig, paper_config
from cml.classic.folds.evaluate import chosen_edge, edge_on_crease
from cml.classic.folds.front_end import StageTimer, front_end
from cml.classic.folds.paper import (
    bumpiness_paths,
    choose_path,
    detect_folds_paper,
    grayscale_height,
    highest_region,
    paper_pick_place,
    region_mean_image,
    watershed_regions,
)
from cml.classic.folds.preprocess import contour_polygon, polygon_edges, sample_line
from cml.metrics import iou

CLEAN = RenderConfig(noise_sigma_m=0.0, correlated_sigma_m=0.0, quant_step_m=0.0, dropout_frac=0.0, dropout_blobs=0)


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


def _region_mean(gray: np.ndarray, garment: np.ndarray, flap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(regions {0, 1 flap, 2 rest}, region-mean image)`` of a true flap, as the paper+oracle row builds it."""
    regions = np.where(garment, np.where(flap, 1, 2), 0).astype(np.int32)
    heights = np.array([gray[flap].mean(), gray[garment & ~flap].mean()], np.float32)
    return regions, region_mean_image(regions, heights)


def _chosen_edge(
    gray: np.ndarray, garment: np.ndarray, flap: np.ndarray, config: FoldConfig, polygon: np.ndarray | None = None
) -> np.ndarray:
    """(2, 2) end points of the edge the paper's step 3 chooses from the flap centroid, on the true regions."""
    poly = contour_polygon(garment, config) if polygon is None else polygon
    ys, xs = np.nonzero(flap)
    centre = np.array([xs.mean(), ys.mean()], np.float32)
    paths = bumpiness_paths(centre, poly, _region_mean(gray, garment, flap)[1], garment, config)
    a, b = polygon_edges(poly)
    edge = paths[choose_path(paths, poly)].edge
    return np.stack([a[edge], b[edge]])


def _vertical_edge_at(edge: np.ndarray, x: float) -> bool:
    return bool(np.allclose(edge[:, 0], x, atol=1.0))


def test_bumpiness_counts_the_step_only_on_paths_that_leave_the_flap() -> None:
    gray, garment, flap = _two_layer_scene()
    poly = contour_polygon(garment, FoldConfig())
    centre = np.array([44.5, 59.5], np.float32)
    paths = bumpiness_paths(centre, poly, _region_mean(gray, garment, flap)[1], garment, FoldConfig())
    by_side = {round(float(p.end[0])): p.score for p in paths if abs(p.end[1] - 59.5) < 2}
    assert by_side[30] == 0.0  # towards the crease (left edge): stays on the flap
    assert by_side[129] == pytest.approx(100.0, abs=1e-3)  # towards the right edge: one step down of 100


def test_profile_on_the_region_mean_image_lets_the_crease_path_win() -> None:
    # Departure 1, on a noise-free scene with the true flap. The old profile sampled the per-pixel grey map with the
    # background at 0: at the crease the garment's border pixels blend with the table, so the crease path's last
    # samples dropped by about the flap's height and it lost. On the region-mean image, background samples dropped,
    # the crease path has B = 0 and wins.
    scene = generate_scene("towel_single", 2, seed=3, config=CLEAN)
    cfg = paper_config()
    det = detect_folds_paper(scene.depth_mm, scene.rgb, cfg, oracle_garment=scene.garment, oracle_flap=scene.flap)
    assert edge_on_crease(scene, chosen_edge(det)) and det.paths[det.chosen].score == 0.0
    frame = front_end(scene.depth_mm, scene.rgb, cfg, StageTimer(), scene.garment)
    gray = grayscale_height(frame, cfg).astype(np.float32)
    centre = det.paths[0].start
    a, b = polygon_edges(frame.polygon)
    old = [np.abs(np.diff(sample_line(gray, centre, (0.5 * (a[k] + b[k])).astype(np.float32), 2.0))).sum()
           for k in range(len(a))]  # fmt: skip
    crease = det.paths[det.chosen].edge
    assert old[crease] > min(old) + 50.0  # the old profile: the crease path lost by more than 50 grey levels


def test_paths_that_cross_the_contour_twice_are_no_candidates() -> None:
    # A U-shaped garment (two legs): from the left leg, the path to the right leg's outer edge crosses the gap.
    garment = np.zeros((120, 160), bool)
    garment[10:40, 20:140] = True  # waist band
    garment[10:110, 20:60] = True  # left leg
    garment[10:110, 100:140] = True  # right leg
    flap = np.zeros_like(garment)
    flap[60:110, 20:60] = True  # the lower left leg, folded up
    gray = np.where(garment, np.where(flap, 200, 100), 0).astype(np.uint8)
    poly = contour_polygon(garment, FoldConfig())
    ys, xs = np.nonzero(flap)
    centre = np.array([xs.mean(), ys.mean()], np.float32)
    paths = bumpiness_paths(centre, poly, _region_mean(gray, garment, flap)[1], garment, FoldConfig())
    a, b = polygon_edges(poly)
    ends = {p.edge for p in paths}
    right_outer = [i for i in range(len(a)) if abs(a[i][0] - 139) < 1.5 and abs(b[i][0] - 139) < 1.5]
    assert right_outer and not set(right_outer) & ends  # across the gap: dropped
    assert len(ends) < len(a)


def test_tie_rule_takes_the_crease_whatever_the_vertex_order() -> None:
    # Departure 2. The flap covers the midpoints of the garment's top and bottom edges, so the paths to them never
    # leave the flap and tie with the crease path (B = 0 for all three); the crease, the full width of the fold,
    # is the longest of the tied edges. The old argmin took the lowest edge index, i.e. whatever came first.
    garment = np.zeros((140, 120), bool)
    garment[10:130, 20:80] = True  # 60 wide, 120 tall
    flap = np.zeros_like(garment)
    flap[10:130, 20:60] = True  # folded over from the left: the crease is the left edge (x = 20)
    gray = np.where(garment, np.where(flap, 200, 100), 0).astype(np.uint8)
    poly = contour_polygon(garment, FoldConfig())
    ys, xs = np.nonzero(flap)
    centre = np.array([xs.mean(), ys.mean()], np.float32)
    paths = bumpiness_paths(centre, poly, _region_mean(gray, garment, flap)[1], garment, FoldConfig())
    assert sum(p.score == 0.0 for p in paths) == 3
    first_zero = []
    for order in [poly, poly[::-1], *(np.roll(poly, k, axis=0) for k in range(1, len(poly)))]:
        edge = _chosen_edge(gray, garment, flap, FoldConfig(), polygon=order)
        assert _vertical_edge_at(edge, 20.0)
        scored = bumpiness_paths(centre, order, _region_mean(gray, garment, flap)[1], garment, FoldConfig())
        a, b = polygon_edges(order)
        k = next(p.edge for p in scored if p.score == 0.0)
        first_zero.append(_vertical_edge_at(np.stack([a[k], b[k]]), 20.0))
    assert not all(first_zero)  # the lowest-index rule depended on where the polygon starts


def test_low_gradient_markers_keep_a_sloped_flap_whole() -> None:
    # Departure 3. A flap whose height drifts across it (a ramp of 2 grey levels per pixel, flat by the gradient
    # rule) spans several grey bands: band markers cut it into slivers, low-gradient markers keep it one region.
    gray, garment, flap = _two_layer_scene()
    ramp = np.clip(120 + 2.0 * (np.arange(gray.shape[1]) - 30), 0, 255)[None, :]
    gray = np.where(flap, ramp, np.where(garment, 40, 0)).astype(np.uint8)
    found = {}
    for rule in ("low_gradient", "bands"):
        cfg = FoldConfig(watershed_markers=rule)  # type: ignore[arg-type]
        labels = watershed_regions(gray, garment, cfg)
        heights, region = highest_region(labels, gray, garment, cfg)
        found[rule] = iou(region, flap)
        if rule == "low_gradient":
            polygon = contour_polygon(garment, cfg)
            centre = np.array([44.5, 59.5], np.float32)
            paths = bumpiness_paths(centre, polygon, region_mean_image(labels, heights), garment, cfg)
            a, b = polygon_edges(polygon)
            edge = paths[choose_path(paths, polygon)].edge
            assert _vertical_edge_at(np.stack([a[edge], b[edge]]), 30.0)  # the crease path wins
    assert found["low_gradient"] > 0.9 > 0.5 > found["bands"]


def test_short_edges_are_candidates_unless_the_option_skips_them() -> None:
    # Departure 4. The 12 px edge skip is not in the paper: by default a short crease is a candidate, and wins.
    garment = np.zeros((130, 60), bool)
    garment[10:120, 25:35] = True  # a 10 px wide strip
    flap = np.zeros_like(garment)
    flap[10:40, 25:35] = True  # its top end folded down: the crease is the 10 px top edge
    gray = np.where(garment, np.where(flap, 200, 100), 0).astype(np.uint8)
    top = _chosen_edge(gray, garment, flap, FoldConfig())
    assert np.allclose(top[:, 1], 10.0, atol=1.0)
    skipped = _chosen_edge(gray, garment, flap, FoldConfig(min_edge_px=12.0))
    assert not np.allclose(skipped[:, 1], 10.0, atol=1.0)


def test_paper_pick_on_free_edge_and_place_reflected_through_the_edge() -> None:
    _, garment, flap = _two_layer_scene()
    centre = np.array([44.5, 59.5], np.float32)
    pick, place, edge = paper_pick_place(centre, np.array([30.0, 59.5], np.float32), flap, garment)
    assert pick[0] == pytest.approx(59, abs=1.5)  # the free edge, away from the garment border
    assert edge[0] == pytest.approx(30, abs=1.0)
    assert place == pytest.approx(2 * edge - pick, abs=1e-3)


def test_oracle_segmentation_replaces_steps_one_and_two() -> None:
    scene = generate_scene("tee_single", 1, seed=0)
    det = detect_folds_paper(scene.depth_mm, scene.rgb, oracle_garment=scene.garment, oracle_flap=scene.flap)
    assert det.method == "paper+oracle"
    assert np.array_equal(det.garment, scene.garment) and np.array_equal(det.flap, scene.flap & scene.garment)
    assert scene.flap[int(round(det.pick[1])), int(round(det.pick[0]))]
