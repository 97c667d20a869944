"""The fold-detection package entry point: the dispatcher and the full result of both detectors."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds import detect_folds, draw_detection, generate_scene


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


def test_unknown_method_is_named() -> None:
    scene = generate_scene("towel_single", 0, seed=0)
    with pytest.raises(ValueError, match="method must be 'paper' or 'improved', got 'magic'"):
        detect_folds(scene.depth_mm, method="magic")  # type: ignore[arg-type]
