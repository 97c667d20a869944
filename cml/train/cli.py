"""Console entry points: thin ``@hydra.main`` wrappers over the typed functions."""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

CONFIG_PATH = "pkg://cml.configs"


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="train")
def _train_app(cfg: DictConfig) -> None:
    from cml.train.train import train

    metrics = train(cfg)
    print({k: round(v, 5) for k, v in metrics.items()})


def train_main() -> None:
    """``cml-train [overrides...]`` (also under ``torchrun --nproc_per_node=N``)."""
    _train_app()


def eval_main() -> None:
    """``cml-eval checkpoint=... data=inlab`` or ``cml-eval --compare run1 run2 ...``."""
    from cml.train.eval_cli import main

    sys.exit(main(sys.argv[1:]))
