"""Classic fold detection for unfolding from a depth image (paper baseline and an improved variant).

See ``docs/folds.md``. Entry points: :func:`detect_folds`, :func:`generate_scene`, ``cml-eval-folds``.
"""

from cml.classic.folds.config import FoldConfig, improved_config, paper_config
from cml.classic.folds.improved import detect_folds_improved
from cml.classic.folds.pipeline import detect_folds, detect_folds_paper
from cml.classic.folds.result import CandidatePath, FoldDetection, draw_detection
from cml.classic.folds.scenes import SCENE_TYPES, FoldScene, RenderConfig, generate_scene

__all__ = [
    "SCENE_TYPES",
    "CandidatePath",
    "FoldConfig",
    "FoldDetection",
    "FoldScene",
    "RenderConfig",
    "detect_folds",
    "detect_folds_improved",
    "detect_folds_paper",
    "draw_detection",
    "generate_scene",
    "improved_config",
    "paper_config",
]
