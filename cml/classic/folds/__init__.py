"""Classic fold detection for unfolding from a depth image (paper baseline and an improved variant).

See ``docs/folds.md``. Modules: :mod:`~cml.classic.folds.front_end` (step 1 and the result assembly both
detectors share), :mod:`~cml.classic.folds.paper` and :mod:`~cml.classic.folds.improved` (the two detectors,
each importing only the front end), :mod:`~cml.classic.folds.scenes` (ground-truth scenes) and
:mod:`~cml.classic.folds.evaluate` (``cml-eval-folds``). Entry points: :func:`detect_folds`,
:func:`generate_scene`, ``cml-eval-folds``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from cml.classic.folds.config import FoldConfig, improved_config, paper_config
from cml.classic.folds.improved import detect_folds_improved
from cml.classic.folds.paper import detect_folds_paper
from cml.classic.folds.result import CandidatePath, FoldDetection, draw_detection
from cml.classic.folds.scenes import SCENE_TYPES, FoldScene, RenderConfig, generate_scene

__all__ = [
    "SCENE_TYPES",
    "CandidatePath",
    "FoldConfig",
    "FoldDetection",
    "FoldScene",
    "Method",
    "RenderConfig",
    "detect_folds",
    "detect_folds_improved",
    "detect_folds_paper",
    "draw_detection",
    "generate_scene",
    "improved_config",
    "paper_config",
]

Method = Literal["paper", "improved"]


def detect_folds(
    depth: np.ndarray,
    rgb: np.ndarray | None = None,
    config: FoldConfig | None = None,
    method: Method = "improved",
    *,
    oracle_garment: np.ndarray | None = None,
    oracle_flap: np.ndarray | None = None,
) -> FoldDetection:
    """Detect the top fold and an unfold move with the chosen method (same arguments as the detectors).

    Usage::

        det = detect_folds(depth_uint16_mm, rgb=None, method="improved")
        det.pick, det.place, det.direction   # pixels (x, y); unit vector
    """
    if method == "paper":
        return detect_folds_paper(depth, rgb, config, oracle_garment=oracle_garment, oracle_flap=oracle_flap)
    if method == "improved":
        return detect_folds_improved(
            depth, rgb, config or improved_config(), oracle_garment=oracle_garment, oracle_flap=oracle_flap
        )
    raise ValueError(f"detect_folds: method must be 'paper' or 'improved', got {method!r}")
