"""Classic trousers dressing (Yamazaki et al.): clothing state from optical flow, legs from depth, a fitted
trajectory, failure detection and recovery, on the simulated seated mannequin.

See ``docs/trousers.md``. Modules: :mod:`~cml.classic.trousers.flow` (flow, clothing region),
:mod:`~cml.classic.trousers.features` (Fm, Fr, Fl), :mod:`~cml.classic.trousers.estimator` (database, similarity,
transition model, estimator), :mod:`~cml.classic.trousers.legs` (legs from depth),
:mod:`~cml.classic.trousers.trajectory` (the fitted trajectory), :mod:`~cml.classic.trousers.trials` (simulated
streams and closed-loop dressing) and :mod:`~cml.classic.trousers.evaluate` (``cml-eval-dressing``).
"""

from __future__ import annotations

from cml.classic.trousers.config import TrousersConfig
from cml.classic.trousers.estimator import FeatureDatabase, StateEstimate, StateEstimator, successors
from cml.classic.trousers.features import FlowFeatures, extract_features
from cml.classic.trousers.flow import UnknownState
from cml.classic.trousers.legs import LegModel, fit_legs

__all__ = [
    "FeatureDatabase",
    "FlowFeatures",
    "LegModel",
    "StateEstimate",
    "StateEstimator",
    "TrousersConfig",
    "UnknownState",
    "extract_features",
    "fit_legs",
    "successors",
]
