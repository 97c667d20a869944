"""The end effector's speed by its distance to the user (Chance et al.'s speed law).

The fractional speed reduction at distance ``d`` (metres) from the user's body is::

    alpha(d) = 1                                   d <  d_stop   (stop)
    alpha(d) = 1 - beta (d - d_stop) ** gamma      d_stop <= d <= d_slow
    alpha(d) = 0                                   d >  d_slow   (full speed)

and the commanded speed is ``(1 - alpha(d)) v_max``; the paper uses ``beta = 0.9`` and ``gamma = 0.4``.

**Continuity choice.** As printed, the law jumps at ``d_slow`` unless ``alpha(d_slow) = 0``, i.e. unless
``d_slow - d_stop = beta ** (-1 / gamma)`` (1.301 m for the paper's ``beta`` and ``gamma``). We keep the
paper's ``beta`` and ``gamma`` and, by default (``d_slow_m=None``), put ``d_slow`` exactly there, so the speed
rises continuously from 0 at ``d_stop`` to ``v_max`` at ``d_slow``. An explicit ``d_slow_m`` is honoured as
printed (a jump to full speed at ``d_slow``); where the formula would go below zero before that (``d_slow``
beyond the continuous value) ``alpha`` is clipped to ``[0, 1]``. Either way the speed never decreases as the
distance grows.

``d`` is the distance from the end effector to the nearest body part the sleeve does not enclose (head and
torso, from motion capture): the dressed arm is inside the sleeve by design, so it cannot be the reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cml.errors import UserError

__all__ = ["PAPER_BETA", "PAPER_GAMMA", "SpeedLaw"]

PAPER_BETA = 0.9
PAPER_GAMMA = 0.4


@dataclass(frozen=True)
class SpeedLaw:
    """The speed law (see the module docstring).

    Attributes:
        d_stop_m: below this distance the end effector stops.
        beta: the law's scale (paper: 0.9).
        gamma: the law's exponent (paper: 0.4).
        d_slow_m: beyond this distance, full speed; ``None`` (default) picks ``d_stop + beta ** (-1/gamma)``,
            the only value that makes the law continuous.
        v_max_mps: the speed at ``alpha = 0``.
    """

    d_stop_m: float = 0.05
    beta: float = PAPER_BETA
    gamma: float = PAPER_GAMMA
    d_slow_m: float | None = None
    v_max_mps: float = 0.12

    def __post_init__(self) -> None:
        if not (math.isfinite(self.d_stop_m) and self.d_stop_m >= 0):
            raise UserError(f"d_stop_m must be a finite distance >= 0, got {self.d_stop_m}")
        if not (self.beta > 0 and self.gamma > 0):
            raise UserError(f"beta and gamma must be positive, got beta={self.beta}, gamma={self.gamma}")
        if self.d_slow_m is not None and not self.d_slow_m > self.d_stop_m:
            raise UserError(f"d_slow_m={self.d_slow_m} must exceed d_stop_m={self.d_stop_m}")
        if not self.v_max_mps > 0:
            raise UserError(f"v_max_mps must be positive, got {self.v_max_mps}")

    @property
    def slow_m(self) -> float:
        """The ``d_slow`` in force."""
        if self.d_slow_m is not None:
            return self.d_slow_m
        return self.d_stop_m + self.beta ** (-1.0 / self.gamma)

    def reduction(self, d_m: float | np.ndarray) -> np.ndarray:
        """``alpha(d)``, the fractional speed reduction in ``[0, 1]`` (NaN distances give 1: stop)."""
        d = np.asarray(d_m, np.float64)
        inside = np.clip(d - self.d_stop_m, 0.0, None)
        alpha = np.clip(1.0 - self.beta * inside**self.gamma, 0.0, 1.0)
        alpha = np.where(d < self.d_stop_m, 1.0, alpha)
        alpha = np.where(d > self.slow_m, 0.0, alpha)
        return np.where(np.isfinite(d), alpha, 1.0)

    def speed(self, d_m: float | np.ndarray) -> np.ndarray:
        """The commanded speed ``(1 - alpha(d)) v_max`` in m/s."""
        return (1.0 - self.reduction(d_m)) * self.v_max_mps
