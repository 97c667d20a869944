"""Oracle perception: the simulator's true landmarks and category, with configurable noise, dropout and category
errors, so that the policy is measured apart from the network.

It reads the ground truth an :class:`~cml.robot.interface.Observation` from the simulator carries
(``landmarks_px``, ``landmarks_visible``, ``meta["category"]``) and reports it as a perception would: every landmark
in view pixels with a covariance, small for a visible landmark, large for a hidden or dropped one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cml.data.tables import CATEGORY_NAMES, NUM_LANDMARKS
from cml.robot.geometry import apply_homography
from cml.robot.interface import Observation
from cml.robot.manipulation.analysis import NO_CATEGORY_NAME, Percept
from cml.robot.manipulation.config import OracleConfig


def category_name(category: int) -> str:
    """DeepFashion name of a category index, ``none`` for -1."""
    return CATEGORY_NAMES[category] if 0 <= category < len(CATEGORY_NAMES) else NO_CATEGORY_NAME


class OraclePerception:
    """Perception from ground truth.

    Args:
        config: noise, dropout, category errors and the covariances it reports.
        px_per_m: the virtual view's scale (to turn the configured metres into view pixels).
        rng: the oracle's random stream.
        categories: the names a category error may report instead of the true one.
    """

    def __init__(
        self, config: OracleConfig, px_per_m: float, rng: np.random.Generator, categories: Sequence[str] = ()
    ) -> None:
        self.config = config
        self.px_per_m = float(px_per_m)
        self.rng = rng
        self.categories = tuple(categories)

    def perceive(
        self, view_rgb: np.ndarray, bbox_px: np.ndarray, observation: Observation, camera_to_view: np.ndarray
    ) -> Percept:
        if observation.landmarks_px is None or observation.landmarks_visible is None:
            raise ValueError("OraclePerception needs an observation with ground-truth landmarks (a simulator's)")
        c, k = self.config, self.px_per_m
        true_px = apply_homography(camera_to_view, observation.landmarks_px.astype(np.float64))
        seen = observation.landmarks_visible.astype(bool) & np.all(np.isfinite(true_px), axis=1)
        seen &= self.rng.random(NUM_LANDMARKS) >= c.dropout
        sigma_px = np.where(seen, c.noise_m, c.hidden_sigma_m) * k
        lm = np.nan_to_num(true_px) + self.rng.normal(size=(NUM_LANDMARKS, 2)) * sigma_px[:, None]
        reported = np.where(seen, np.hypot(c.visible_sigma_m, c.noise_m), c.hidden_sigma_m) * k
        cov = reported[:, None, None] ** 2 * np.eye(2)[None]
        truth = category_name(int(observation.meta.get("category", -1)))  # type: ignore[call-overload]
        name, prob = truth, c.category_prob
        others = [n for n in self.categories if n != truth]
        if others and self.rng.random() < c.category_error:
            name = others[int(self.rng.integers(len(others)))]
        return Percept(landmarks_px=lm, covariance_px2=cov, category=name, category_prob=float(prob))
