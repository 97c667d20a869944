"""The improved fold detector on clean and noisy scenes."""

from __future__ import annotations

import pytest

from cml.classic.folds import RenderConfig, detect_folds, generate_scene
from cml.classic.folds.evaluate import score_detection
from cml.classic.folds.improved import detect_folds_improved

CLEAN = RenderConfig(noise_sigma_m=0.0, correlated_sigma_m=0.0, quant_step_m=0.0, dropout_frac=0.0, dropout_blobs=0)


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
