"""Failure detection by confidence bands (Chance et al.): a sample outside the nominal band is a failure.

The robot repeats the nominal trajectory without a garment (the paper: 20 times) and records a sensor (the
gyroscope's angular velocity, the accelerometer's specific force, the end effector's Cartesian force). Per sample
index ``t`` and channel ``c`` the band is ``mean[t, c] +- k std[t, c]`` (``k = 3``: 3 sigma) over the repeats.
While dressing, the same sensor is compared sample by sample; the first sample with any channel outside its
band raises the alarm.

Choices beyond the paper, each a parameter:

- ``window``: every signal (the repeats and the live stream alike) is smoothed by a causal moving average of
  this many samples before it is compared; 1 compares raw samples. The paper does not say how its IMU was
  filtered; raw 100 Hz samples with a per-sample 3 sigma band raise a false alarm by chance about once every
  400 samples per channel.
- ``min_std``: a floor under each channel's ``std`` (20 repeats can estimate a near-zero spread where the
  nominal motion is at rest).
- a live sample past the end of the band is compared with the band's last sample (the robot holds still there).

:meth:`BandDetector.z_score` gives the largest ``|x - mean| / std`` over channels: a run's alarm at any ``k``
is the first sample whose score exceeds ``k``, which is how the evaluation sweeps ``k`` for ROC curves without
re-running anything.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cml.errors import UserError

__all__ = ["BandDetector", "ConfidenceBand", "first_alarm", "smooth"]


def smooth(signal: np.ndarray, window: int) -> np.ndarray:
    """``signal (T, C)`` through a causal moving average of ``window`` samples (shorter at the start)."""
    x = np.asarray(signal, np.float64)
    if window <= 1:
        return x.copy()
    c = np.cumsum(np.concatenate([np.zeros((1, x.shape[1])), x], axis=0), axis=0)
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)[:, None]


@dataclass(frozen=True)
class ConfidenceBand:
    """Per-sample mean and spread of a sensor over nominal repeats.

    Attributes:
        mean: (T, C) per sample index and channel.
        std: (T, C) standard deviation (with the floor applied).
        window: the moving average applied before comparing.
        repeats: how many nominal runs made the band.
    """

    mean: np.ndarray
    std: np.ndarray
    window: int
    repeats: int

    @classmethod
    def fit(cls, runs: Sequence[np.ndarray], window: int = 5, min_std: float | Sequence[float] = 0.0) -> ConfidenceBand:
        """The band of nominal ``runs`` (each (T_i, C)); runs are cut to the shortest.

        Raises:
            UserError: for fewer than 2 runs, runs with different channel counts, or non-finite samples.
        """
        if len(runs) < 2:
            raise UserError(f"a confidence band needs at least 2 nominal runs, got {len(runs)}")
        arrs = [np.asarray(r, np.float64) for r in runs]
        if any(a.ndim != 2 or a.shape[1] != arrs[0].shape[1] or len(a) == 0 for a in arrs):
            raise UserError(f"nominal runs must all be (T, C) with one C; got {[a.shape for a in arrs]}")
        if not all(np.all(np.isfinite(a)) for a in arrs):
            raise UserError("nominal runs contain NaN or inf samples")
        t = min(len(a) for a in arrs)
        stack = np.stack([smooth(a[:t], window) for a in arrs])
        std = np.maximum(stack.std(axis=0, ddof=1), np.broadcast_to(np.asarray(min_std, np.float64), stack.shape[2:]))
        return cls(stack.mean(axis=0), std, int(window), len(arrs))

    @property
    def channels(self) -> int:
        return int(self.mean.shape[1])

    def z_scores(self, signal: np.ndarray) -> np.ndarray:
        """``signal (T, C)`` (raw; smoothed here) -> (T,) largest ``|x - mean| / std`` over channels per sample."""
        x = smooth(np.asarray(signal, np.float64), self.window)
        if x.ndim != 2 or x.shape[1] != self.channels:
            raise UserError(f"signal must be (T, {self.channels}), got {np.shape(signal)}")
        idx = np.minimum(np.arange(len(x)), len(self.mean) - 1)
        z = np.abs(x - self.mean[idx]) / self.std[idx]
        return np.where(np.all(np.isfinite(x), axis=1), z.max(axis=1), np.inf)


def first_alarm(z: np.ndarray, k: float) -> int:
    """Index of the first score above ``k`` in ``z (T,)``, -1 when none."""
    hit = np.flatnonzero(np.asarray(z) > k)
    return int(hit[0]) if hit.size else -1


class BandDetector:
    """The live detector: one sample at a time against a :class:`ConfidenceBand`.

    Args:
        band: the nominal band.
        k: band half-width in standard deviations (3 = the paper's 3 sigma).
    """

    def __init__(self, band: ConfidenceBand, k: float = 3.0) -> None:
        if not k > 0:
            raise UserError(f"k must be positive, got {k}")
        self.band = band
        self.k = float(k)
        self._buffer = np.zeros((max(band.window, 1), band.channels))
        self._sum = np.zeros(band.channels)
        self.index = 0

    def reset(self) -> None:
        self._buffer[:] = 0.0
        self._sum[:] = 0.0
        self.index = 0

    def z_score(self, sample: np.ndarray) -> float:
        """Feed one raw sample ``(C,)``; its smoothed largest ``|x - mean| / std`` (inf for a NaN sample)."""
        x = np.asarray(sample, np.float64)
        if x.shape != (self.band.channels,):
            raise UserError(f"sample must have {self.band.channels} channels, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            self.index += 1
            return float("inf")
        slot = self.index % len(self._buffer)
        self._sum += x - self._buffer[slot]
        self._buffer[slot] = x
        self.index += 1
        mean = self._sum / min(self.index, len(self._buffer))
        t = min(self.index - 1, len(self.band.mean) - 1)
        return float(np.max(np.abs(mean - self.band.mean[t]) / self.band.std[t]))

    def update(self, sample: np.ndarray) -> bool:
        """Feed one sample; ``True`` when it is outside the band (a failure)."""
        return self.z_score(sample) > self.k
