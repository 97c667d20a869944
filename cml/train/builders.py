"""Build datasets, model and device from a composed Hydra config (shared by ``cml-train`` and ``cml-eval``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cml.data.dataset import LandmarkDataset
from cml.data.errors import ProblemReport
from cml.data.readers import read_dataset
from cml.data.schema import Annotation
from cml.data.transforms import build_augment
from cml.models.network import LandmarkCategoryNet


def resolve_path(path: str | Path) -> Path:
    """Absolute path; relative ones are taken from the directory the command was started in."""
    return Path(path).expanduser().resolve()


def read_all(data_cfg: DictConfig, report: ProblemReport | None = None) -> list[Annotation]:
    """Every annotation record of the configured dataset (read once; bad records go to ``report``)."""
    root = resolve_path(data_cfg.root)
    if not root.exists():
        raise FileNotFoundError(f"dataset root {root} does not exist (data.root={data_cfg.root})")
    return read_dataset(
        root,
        format=data_cfg.format,
        left_right=data_cfg.get("left_right"),
        report=report,
        on_error=data_cfg.get("on_error", "raise"),
    )


def select_split(annotations: list[Annotation], split: str | None) -> list[Annotation]:
    """The records of one split (``None``: all of them)."""
    return list(annotations) if split is None else [a for a in annotations if a.split == split]


def make_dataset(
    cfg: DictConfig, annotations: list[Annotation], *, train: bool, data_cfg: DictConfig | None = None
) -> LandmarkDataset:
    """A :class:`LandmarkDataset` at the model's input size; augmentation only for training."""
    data_cfg = data_cfg if data_cfg is not None else cfg.data
    size = int(cfg.model.input_size)
    hm = int(data_cfg.get("heatmap_size") or size)
    augment = None
    if train:
        aug_cfg: dict[str, Any] = OmegaConf.to_container(cfg.augment, resolve=True)  # type: ignore[assignment]
        if aug_cfg.get("rotation") or aug_cfg.get("elastic"):
            augment = build_augment(rotation=aug_cfg.get("rotation"), elastic=aug_cfg.get("elastic"), seed=cfg.seed)
    return LandmarkDataset(
        annotations,
        input_size=(size, size),
        heatmap_size=(hm, hm),
        sigma=float(data_cfg.sigma),
        bbox_enlarge=float(data_cfg.bbox_enlarge),
        augment=augment,
        seed=int(cfg.seed),
        on_error=data_cfg.get("on_error", "raise"),
    )


def resolve_device(name: str) -> torch.device:
    """``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def build_model(cfg: DictConfig) -> LandmarkCategoryNet:
    model = instantiate(cfg.model)
    if not isinstance(model, LandmarkCategoryNet):
        raise TypeError(f"model config built a {type(model).__name__}, expected LandmarkCategoryNet")
    return model
