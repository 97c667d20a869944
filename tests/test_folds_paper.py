"""The paper's fold detector: watershed, bumpiness, pick and place, oracle segmentation."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds import generate_scene
from cml.classic.folds.config import FoldConfig
from cml.classic.folds.paper import (
    bumpiness_paths,
    detect_folds_paper,
    highest_region,
    paper_pick_place,
    watershed_regions,
)
from cml.classic.folds.preprocess import contour_polygon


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

def test_oracle_segmentation_replaces_steps_one_and_two() -> None:
    scene = generate_scene("tee_single", 1, seed=0)
    det = detect_folds_paper(scene.depth_mm, scene.rgb, oracle_garment=scene.garment, oracle_flap=scene.flap)
    assert det.method == "paper+oracle"
    assert np.array_equal(det.garment, scene.garment) and np.array_equal(det.flap, scene.flap & scene.garment)
    assert scene.flap[int(round(det.pick[1])), int(round(det.pick[0]))]
