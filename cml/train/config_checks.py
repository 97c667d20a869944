"""Checks of a composed config before anything is built: every bad value is a UserError naming its key.

``train.max_steps=abc`` or ``data.on_error=ignore`` fail at once with ``<key> must be ..., got <value>``, instead of
deep inside the loop (or never, when the loop takes no step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from cml.errors import MissingPathError, UserError

__all__ = ["STAGES", "check_eval_config", "check_train_config"]

#: The training stages, in the paper's order.
STAGES = ("landmarks", "whole", "all")
ON_ERROR = ("skip", "raise")


def _get(cfg: DictConfig, key: str) -> Any:
    return OmegaConf.select(cfg, key, throw_on_missing=False)


def _whole(cfg: DictConfig, key: str, minimum: int, *, nullable: bool = False) -> None:
    value = _get(cfg, key)
    if value is None and nullable:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        null = " or null" if nullable else ""
        raise UserError(f"{key} must be a whole number >= {minimum}{null}, got {value!r}")


def _positive(cfg: DictConfig, key: str, *, nullable: bool = False, maximum: float | None = None) -> None:
    value = _get(cfg, key)
    if value is None and nullable:
        return
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value) and value > 0
    if ok and maximum is not None and value > maximum:
        ok = False
    if not ok:
        bound = f" and <= {maximum}" if maximum is not None else ""
        raise UserError(f"{key} must be a number > 0{bound}{' or null' if nullable else ''}, got {value!r}")


def _fraction(cfg: DictConfig, key: str) -> None:
    value = _get(cfg, key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
        raise UserError(f"{key} must be a fraction between 0 and 1, got {value!r}")


def _choice(cfg: DictConfig, key: str, choices: tuple[str, ...]) -> None:
    value = _get(cfg, key)
    if value not in choices:
        raise UserError(f"{key} must be one of {', '.join(map(repr, choices))}, got {value!r}")


def _device(cfg: DictConfig) -> None:
    name = _get(cfg, "device")
    if name == "auto":
        return
    try:
        device = torch.device(str(name))
    except RuntimeError as err:
        raise UserError(f"device must be auto, cpu, cuda or cuda:N, got {name!r}") from err
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"device={name} but no CUDA device is available here (use device=auto or device=cpu)")
    if device.type not in ("cpu", "cuda"):
        raise UserError(f"device must be auto, cpu, cuda or cuda:N, got {name!r}")


def _existing_file(key: str, value: Any) -> Path:
    path = Path(str(value)).expanduser()
    if not path.exists():
        raise MissingPathError(f"{key}={value}: no such file")
    if path.is_dir():
        raise UserError(f"{key}={value} is a folder; give the file itself")
    return path


def check_train_config(cfg: DictConfig) -> None:
    """Raise :class:`~cml.errors.UserError` for the first value of a ``cml-train`` config that cannot work."""
    _whole(cfg, "seed", 0)
    _device(cfg)
    _whole(cfg, "train.batch_size", 1)
    _whole(cfg, "train.num_workers", 0)
    _whole(cfg, "train.max_epochs", 1)
    _whole(cfg, "train.early_stopping_patience", 0)
    _whole(cfg, "train.max_steps", 1, nullable=True)
    _positive(cfg, "train.max_time_s", nullable=True)
    _whole(cfg, "train.checkpoint_every_steps", 0, nullable=True)
    _whole(cfg, "train.keep_epochs", 0, nullable=True)
    _whole(cfg, "train.log_every_steps", 1)
    _positive(cfg, "train.grad_clip_norm", nullable=True)
    _whole(cfg, "train.val_images", 0)
    stages = _get(cfg, "train.stages")
    if not isinstance(stages, ListConfig | list) or not stages or any(s not in STAGES for s in stages):
        raise UserError(f"train.stages must be a non-empty list of {list(STAGES)}, got {stages!r}")
    shares = _get(cfg, "train.stage_time_share")
    if shares is not None:
        if not isinstance(shares, DictConfig | Mapping) or sorted(shares) != sorted(stages):
            raise UserError(f"train.stage_time_share must give every stage of train.stages {list(stages)} a share, "
                            f"e.g. {{{', '.join(f'{s}: 1' for s in stages)}}}, got {shares!r}")  # fmt: skip
        for stage in shares:
            _positive(cfg, f"train.stage_time_share.{stage}")
        if _get(cfg, "train.max_time_s") is None:
            raise UserError("train.stage_time_share divides train.max_time_s among the stages: set train.max_time_s")
    stage_epochs = _get(cfg, "train.stage_epochs")
    if stage_epochs is not None:
        if not isinstance(stage_epochs, DictConfig | Mapping):
            example = "{landmarks: 25, whole: 10}"
            raise UserError(f"train.stage_epochs must map stages to epochs, e.g. {example}, got {stage_epochs!r}")
        for stage in stage_epochs:
            if stage not in STAGES:
                raise UserError(f"train.stage_epochs: unknown stage {stage!r}; stages are {list(STAGES)}")
            _whole(cfg, f"train.stage_epochs.{stage}", 0)
    _choice(cfg, "data.on_error", ON_ERROR)
    resume = _get(cfg, "resume")
    if resume not in (None, "auto"):
        _existing_file("resume", resume)


def check_eval_config(cfg: DictConfig) -> None:
    """Raise :class:`~cml.errors.UserError` for the first value of a ``cml-eval`` config that cannot work."""
    checkpoint, onnx = _get(cfg, "checkpoint"), _get(cfg, "onnx")
    if bool(checkpoint) == bool(onnx):
        raise UserError("give exactly one of checkpoint=PATH (a cml checkpoint) or onnx=PATH (an exported model)")
    if checkpoint:
        if str(checkpoint).endswith(".onnx"):
            raise UserError(f"checkpoint={checkpoint} is an ONNX model; evaluate it with onnx={checkpoint}")
        _existing_file("checkpoint", checkpoint)
    if onnx:
        _existing_file("onnx", onnx)
    _device(cfg)
    _whole(cfg, "batch_size", 1)
    _whole(cfg, "gallery_size", 0)
    _fraction(cfg, "max_skipped")
    _choice(cfg, "data.on_error", ON_ERROR)
