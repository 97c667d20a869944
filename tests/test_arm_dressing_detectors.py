"""Confidence-band failure detectors: bands from nominal repeats, alarms outside them, the live detector."""

from __future__ import annotations

import numpy as np
import pytest

from cml.classic.arm_dressing.detectors import BandDetector, ConfidenceBand, first_alarm, smooth
from cml.errors import UserError

T = 600


def nominal(rng: np.random.Generator) -> np.ndarray:
    """A gyro-like 3-channel signal: the same motion, different sensor noise each run."""
    t = np.arange(T) / 100.0
    clean = np.stack([np.sin(t), 0.5 * np.cos(2 * t), 0.1 * t], axis=1)
    return clean + rng.normal(0.0, 0.02, clean.shape)


def test_a_disturbance_is_caught_soon_after_it_starts_and_nominal_runs_pass() -> None:
    rng = np.random.default_rng(0)
    band = ConfidenceBand.fit([nominal(rng) for _ in range(20)], window=5)
    fresh = [nominal(rng) for _ in range(10)]
    # 20 repeats estimate each sample's spread only roughly (some estimates fall to half the true spread), so
    # the band is used at a wider k than 3 here.
    false = [first_alarm(band.z_scores(r), 8.0) for r in fresh]
    assert all(f == -1 for f in false)
    snag = nominal(rng)
    snag[400:, 1] += 0.3  # a jolt on one axis
    alarm = first_alarm(band.z_scores(snag), 8.0)
    assert 400 <= alarm <= 405


def test_live_detector_agrees_with_the_batch_scores() -> None:
    rng = np.random.default_rng(1)
    band = ConfidenceBand.fit([nominal(rng) for _ in range(20)], window=5)
    run = nominal(rng)
    run[300:, 0] += 0.5
    live = BandDetector(band, k=3.0)
    z = np.array([live.z_score(x) for x in run])
    np.testing.assert_allclose(z, band.z_scores(run), rtol=1e-9, atol=1e-9)
    live.reset()
    flags = [live.update(x) for x in run]
    assert flags.index(True) == first_alarm(band.z_scores(run), 3.0)


def test_samples_past_the_band_use_its_last_entry_and_nan_alarms() -> None:
    rng = np.random.default_rng(2)
    band = ConfidenceBand.fit([nominal(rng) for _ in range(5)], window=1)
    longer = np.concatenate([nominal(rng), np.full((50, 3), np.nan)])
    z = band.z_scores(longer)
    assert len(z) == T + 50 and np.all(np.isinf(z[T:]))
    live = BandDetector(band)
    assert live.update(np.array([np.nan, 0.0, 0.0]))


def test_smoothing_is_causal() -> None:
    x = np.zeros((10, 1))
    x[5] = 1.0
    y = smooth(x, 3)
    assert np.all(y[:5] == 0) and y[5, 0] == pytest.approx(1 / 3)


def test_bad_nominal_runs_are_refused() -> None:
    with pytest.raises(UserError, match="at least 2"):
        ConfidenceBand.fit([np.zeros((10, 3))])
    with pytest.raises(UserError, match="NaN"):
        ConfidenceBand.fit([np.zeros((10, 3)), np.full((10, 3), np.nan)])
    with pytest.raises(UserError, match="one C"):
        ConfidenceBand.fit([np.zeros((10, 3)), np.zeros((10, 2))])
