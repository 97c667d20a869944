"""The three flow features on hand-made flow fields whose answer is known, and the refusals of bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cml.classic.trousers.config import FeatureConfig, FlowConfig
from cml.classic.trousers.features import extract_features, feature_fl, feature_fm, feature_fr, sample_flow
from cml.classic.trousers.flow import UnknownState

H, W = 120, 160
CFG = FeatureConfig()


def _mask() -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[20:100, 30:130] = True
    return m


def _translation(dx: float, dy: float) -> np.ndarray:
    f = np.zeros((H, W, 2), np.float32)
    f[..., 0], f[..., 1] = dx, dy
    return f


def test_pure_translation_puts_every_pair_at_zero_angle_between_flows() -> None:
    s = sample_flow(_translation(3.0, -2.0), _mask())
    fr = feature_fr(s, CFG).reshape(CFG.fr_bins)
    assert fr.sum() == pytest.approx(1.0)
    assert fr[:, :, 0].sum() == pytest.approx(1.0)  # angle between the two flows: all in the first bin


def test_pure_translation_has_all_magnitudes_at_the_mean() -> None:
    fm = feature_fm(sample_flow(_translation(3.0, -2.0), _mask()), CFG)
    one = int(1.0 / (CFG.fm_max / CFG.fm_bins))  # the bin holding magnitude / mean = 1
    assert fm[one] == pytest.approx(1.0)


def test_fm_is_speed_independent() -> None:
    f = _translation(2.0, 0.0)
    f[:, W // 2:, 0] = 6.0  # the right half moves three times as fast
    mask = _mask()
    slow = feature_fm(sample_flow(f, mask), CFG)
    fast = feature_fm(sample_flow(2.5 * f, mask), CFG)
    np.testing.assert_allclose(slow, fast)
    # Two speeds, 2 and 6 px, mean about 4: two peaks at 0.5 and 1.5 of the mean.
    assert np.count_nonzero(slow > 0.2) == 2


def test_fr_joining_angle_of_a_horizontal_translation_in_a_horizontal_strip() -> None:
    mask = np.zeros((H, W), bool)
    mask[59, :] = True  # one row of samples: every joining vector is horizontal, as is every flow
    s = sample_flow(_translation(4.0, 0.0), mask, FlowConfig(grid_px=8))
    assert np.ptp(s.points[:, 1]) == 0
    fr = feature_fr(s, CFG).reshape(CFG.fr_bins)
    a_bins = CFG.fr_bins[1]
    along = fr[:, 0, :].sum() + fr[:, a_bins - 1, :].sum()  # 0 or pi: parallel or antiparallel to the flow
    assert along == pytest.approx(1.0)


def test_fl_finds_two_regions_moving_towards_each_other() -> None:
    f = _translation(4.0, 0.0)
    f[:, W // 2:, 0] = -4.0
    fl, regions = feature_fl(sample_flow(f, _mask()), CFG)
    assert len(regions) == 2
    bins = CFG.fl_direction_bins
    # Left half: the centre lies to its right (angle 0, bin 0); right half: to its left (angle pi).
    assert fl[0] == pytest.approx(0.5, abs=0.1)
    assert fl[bins // 2] == pytest.approx(0.5, abs=0.1)
    for r in regions:
        assert r["area_ratio"] == pytest.approx(0.5, abs=0.1)


def test_fl_of_a_rotation_holds_several_small_regions_round_the_centre() -> None:
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    cx, cy = 80.0, 60.0
    f = np.stack([-(yy - cy) * 0.08, (xx - cx) * 0.08], -1)  # rigid rotation about the mask's centre
    fl, regions = feature_fl(sample_flow(f, _mask()), CFG)
    dirs = {round(r["direction_rad"] / (2 * math.pi) * CFG.fl_direction_bins) % CFG.fl_direction_bins
            for r in regions}
    assert len(regions) >= 2 and len(dirs) >= 2  # no single region explains a rotation


def test_empty_mask_and_no_flow_are_unknown_not_a_crash() -> None:
    with pytest.raises(UnknownState, match="empty clothing mask"):
        extract_features(_translation(1.0, 0.0), np.zeros((H, W), bool))
    with pytest.raises(UnknownState, match="no flow"):
        extract_features(np.zeros((H, W, 2), np.float32), _mask())
    with pytest.raises(UnknownState, match="no flow"):
        extract_features(np.full((H, W, 2), np.nan, np.float32), _mask())
    with pytest.raises(ValueError, match="flow must be"):
        extract_features(np.zeros((10, 10, 2), np.float32), _mask())


def test_features_are_deterministic() -> None:
    f = _translation(2.0, 1.0)
    f[:, :60] *= 2.0
    a, b = extract_features(f, _mask()), extract_features(f, _mask())
    np.testing.assert_array_equal(a.fr, b.fr)
    np.testing.assert_array_equal(a.fl, b.fl)
