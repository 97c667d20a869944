"""The front end and result assembly both fold detectors share: frame checks, background choice, stage timings."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds import generate_scene, improved_config, paper_config
from cml.classic.folds.front_end import StageTimer, check_rgb, front_end


def test_rgb_must_be_registered_for_hsv() -> None:
    scene = generate_scene("towel_single", 0, seed=0)
    with pytest.raises(ValueError, match="registered"):
        front_end(scene.depth_mm, scene.rgb[:200], paper_config(), StageTimer())
    with pytest.raises(ValueError, match="needs an rgb"):
        front_end(scene.depth_mm, None, paper_config(background="hsv"), StageTimer())
    with pytest.raises(ValueError, match="uint8"):
        check_rgb(scene.rgb.astype(np.float32), scene.depth_mm.shape)


def test_front_end_finds_the_garment_with_either_background_and_takes_an_oracle() -> None:
    scene = generate_scene("tee_single", 2, seed=0)  # 3 mm cloth
    for background, rgb in (("hsv", scene.rgb), ("depth", None)):
        timer = StageTimer()
        frame = front_end(scene.depth_mm, rgb, improved_config(background=background), timer)
        overlap = (frame.garment & scene.garment).sum() / (frame.garment | scene.garment).sum()
        assert overlap > 0.9, background
        assert not (frame.garment & ~frame.table).any()  # the garment lies on the table mask
        assert set(timer.done()) == {"background", "polygon", "total"}
        assert len(frame.polygon) >= 3
    oracle = np.zeros_like(scene.garment)
    oracle[100:200, 100:300] = True
    frame = front_end(scene.depth_mm, scene.rgb, paper_config(), StageTimer(), oracle_garment=oracle)
    assert np.array_equal(frame.garment, oracle)
