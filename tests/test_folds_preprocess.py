"""Fold detection stages shared by both detectors: depth units, table plane, polygon, line sampling, plane mirror."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.folds.config import FoldConfig
from cml.classic.folds.preprocess import (
    contour_polygon,
    depth_to_metres,
    fit_table_plane,
    height_above_plane,
    polygon_edges,
    reflect_across_line_on_plane,
    sample_line,
)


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


def test_plane_reflection_is_a_mirror_on_a_fronto_parallel_table() -> None:
    coef = np.array([0.0, 0.0, 1.0 / 0.8])
    out = reflect_across_line_on_plane(
        np.array([300.0, 200.0]), np.array([320.0, 0.0]), np.array([320.0, 479.0]), coef, 525.0, (480, 640)
    )
    assert out == pytest.approx([340.0, 200.0], abs=1e-3)
