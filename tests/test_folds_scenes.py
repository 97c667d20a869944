"""Ground-truth scene generator: determinism, sensor model, and consistency of the ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds import SCENE_TYPES, RenderConfig, generate_scene
from cml.classic.folds.evaluate import score_detection, simulate_unfold
from cml.classic.folds.scenes import AXIS_FOLDS
from cml.metrics import iou


def test_same_seed_same_scene_and_seeds_differ() -> None:
    a = generate_scene("tee_single", 4, seed=7)
    b = generate_scene("tee_single", 4, seed=7)
    c = generate_scene("tee_single", 4, seed=8)
    assert np.array_equal(a.depth_mm, b.depth_mm) and np.array_equal(a.rgb, b.rgb)
    assert np.array_equal(a.flap, b.flap)
    assert not np.array_equal(a.depth_mm, c.depth_mm)


def test_unknown_scene_type_is_named() -> None:
    with pytest.raises(ValueError, match="hat_single"):
        generate_scene("hat_single", 0)


@pytest.mark.parametrize("scene_type", sorted(SCENE_TYPES))
def test_ground_truth_is_consistent(scene_type: str) -> None:
    s = generate_scene(scene_type, 1, seed=0)
    assert s.depth_mm.shape == (480, 640) and s.depth_mm.dtype == np.uint16
    assert s.rgb.shape == (480, 640, 3) and s.rgb.dtype == np.uint8
    assert s.thickness_m == pytest.approx(0.002)
    assert s.flap.any() and not (s.flap & ~s.garment).any()
    assert s.unfolded.sum() > s.garment.sum()
    # The garment and its unfolded state are entirely in view.
    for m in (s.garment, s.unfolded):
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())
    # Undoing the fold exactly (pick a flap point, place it at its mirror image) restores the unfolded shape.
    ys, xs = np.nonzero(s.flap)
    k = len(xs) // 2
    pick = np.array([xs[k], ys[k]], np.float64)
    p_m = s.pixel_to_table(pick[None])[0]
    n = s.unfold_dir_m
    target_m = p_m - 2 * float((p_m - s.fold_point_m) @ n) * n
    place = _table_to_pixel(s, target_m)
    assert iou(simulate_unfold(s, pick, place), s.count_unfolded > 0) > 0.97
    m = score_detection(s, pick, place)
    assert m["success"] == 1 and m["angle_deg"] < 1.0 and m["place_error_mm"] < 2.0
    if SCENE_TYPES[scene_type].oblique:
        assert 15.0 <= s.tilt_deg <= 30.0
    else:
        assert s.tilt_deg <= 3.0


def _table_to_pixel(s: object, xy: np.ndarray) -> np.ndarray:
    from cml.classic.folds.scenes import _project

    return _project(xy[None], s.camera_k, s.camera_r, s.camera_c)[0]  # type: ignore[attr-defined]


def test_sensor_model_quantises_and_drops_pixels() -> None:
    s = generate_scene("towel_single", 0, seed=0)
    valid = s.depth_mm[s.depth_mm > 0]
    assert np.all(valid % 3 == 0)  # 3 mm steps
    assert 0.005 < (s.depth_mm == 0).mean() < 0.05
    assert 600 < np.median(valid) < 1100
    clean = generate_scene("towel_single", 0, seed=0, config=RenderConfig(quant_step_m=0.0, dropout_frac=0.0,
                                                                          dropout_blobs=0))  # fmt: skip
    assert (clean.depth_mm == 0).mean() == 0.0 and np.any(clean.depth_mm % 3 != 0)


def test_oblique_view_tilts_the_table_in_depth() -> None:
    s = generate_scene("oblique_single", 0, seed=0)
    d = s.depth_mm.astype(np.float64)
    d[d == 0] = np.nan
    spread = np.nanpercentile(d, 95) - np.nanpercentile(d, 5)
    assert spread > 150  # millimetres across the view
    straight = generate_scene("towel_single", 0, seed=0).depth_mm.astype(np.float64)
    straight[straight == 0] = np.nan
    assert np.nanpercentile(straight, 95) - np.nanpercentile(straight, 5) < 60


def test_rgb_is_white_table_and_coloured_cloth() -> None:
    s = generate_scene("tee_single", 0, seed=0)
    table = s.rgb[~s.garment & (s.rgb.min(axis=2) > 150)]
    assert table.mean() > 220
    cloth = s.rgb[s.garment].astype(np.float64)
    assert np.mean(cloth.max(axis=1) - cloth.min(axis=1)) > 30 or cloth.mean() < 120


@pytest.mark.parametrize("scene_type", [t for t, spec in SCENE_TYPES.items() if spec.axis])
def test_axis_folds_run_along_a_garment_axis(scene_type: str) -> None:
    names = set()
    for index in range(8):
        s = generate_scene(scene_type, index, seed=0)
        names.add(s.extras["fold"])
        angle = float(s.extras["garment_angle_rad"])  # type: ignore[arg-type]
        axis = np.array([np.cos(angle), np.sin(angle)])  # the outline's x axis on the table
        deviation = np.degrees(np.arccos(min(1.0, abs(float(axis @ s.unfold_dir_m)))))
        assert min(deviation, 90.0 - deviation) < 1e-6  # the fold line is parallel to one of the garment's axes
        assert 0.05 < s.flap.sum() / s.unfolded.sum() < 0.55
    garment = SCENE_TYPES[scene_type].garments[0]
    assert names <= {f.name for f in AXIS_FOLDS[garment]} and len(names) >= 2


def test_new_scene_types_leave_the_existing_scenes_unchanged() -> None:
    # Each type draws from its own fixed stream, so adding types cannot reshuffle the others' scenes.
    assert sorted(spec.stream for spec in SCENE_TYPES.values()) == list(range(len(SCENE_TYPES)))
    assert SCENE_TYPES["towel_single"].stream == 5 and SCENE_TYPES["garment_double"].stream == 0
