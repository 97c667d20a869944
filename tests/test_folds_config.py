"""Fold detector parameters: validation and the two presets."""

from __future__ import annotations

import pytest

from cml.classic.folds.config import FoldConfig, improved_config, paper_config


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="smooth_px"):
        FoldConfig(smooth_px=10)
    with pytest.raises(ValueError, match="background"):
        FoldConfig(background="lidar")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="watershed_markers"):
        FoldConfig(watershed_markers="levels")  # type: ignore[arg-type]
    assert paper_config().height_source == "raw" and improved_config().height_source == "plane"


def test_paper_preset_is_the_authors_method() -> None:
    cfg = paper_config()
    assert cfg.min_edge_px == 0.0  # every polygon edge is a candidate; the 12 px skip is only an option
    assert cfg.watershed_markers == "low_gradient"
