"""``train(cfg)``: the typed training function behind ``cml-train``.

Stages follow the paper: ``landmarks`` (backbone + landmark branch) then ``whole`` (landmark branch frozen); each
stage gets a fresh optimizer and scheduler, up to ``train.max_epochs`` epochs and early stopping on the validation
metric (NE for ``landmarks``, 1 − top-1 for ``whole`` when the data has categories, else NE).

Exact resume: a checkpoint holds the model, optimizer, scheduler, stage, epoch, position inside the epoch, every RNG
state and the early-stopping state. The sample order of an epoch depends only on ``(seed, epoch)``
(:class:`~cml.train.sampler.EpochSampler`), each sample's augmentation only on ``(seed, epoch, index)``, and the
DataLoader draws its worker seeds from its own generator, so a run resumed from any checkpoint repeats the
uninterrupted run bit for bit on the same machine (``deterministic: true``).
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader

from cml.data.dataset import LandmarkDataset, collate_skip, item_image, record_skipped
from cml.data.errors import ProblemReport
from cml.data.tables import LANDMARK_SHORT, NO_CATEGORY
from cml.models.losses import LandmarkCategoryLoss
from cml.models.network import LandmarkCategoryNet
from cml.train import checkpoint as ckpt
from cml.train.builders import build_model, make_dataset, read_all, resolve_device, select_split
from cml.train.distributed import DistInfo, all_reduce_sum, broadcast_flag, cleanup_distributed, init_distributed
from cml.train.evaluate import Predictions, denormalize, make_loader, predict, score, torch_forward
from cml.train.sampler import EpochSampler


@dataclass
class TrainState:
    """Counters that a checkpoint restores."""

    stage_index: int = 0
    epoch: int = 0  # epoch within the stage
    global_epoch: int = 0  # epochs finished over all stages (seeds the sample order)
    global_step: int = 0
    step_in_epoch: int = 0  # optimizer steps already taken in the current epoch
    best: float = math.inf
    bad_epochs: int = 0
    stage_done: bool = False
    history: dict[str, list[list[float]]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - seeds the legacy global state third-party code uses
    torch.manual_seed(seed)


def train(cfg: DictConfig) -> dict[str, float]:
    """Train the configured model; returns the final validation metrics of the last stage.

    Writes under ``cfg.out_dir``: ``checkpoints/{epoch_NNN,last,best}.pt``, ``tb/`` (TensorBoard events),
    ``history.json``, ``data_report.json``, ``config.yaml``.
    """
    out_dir = Path(cfg.out_dir).expanduser().resolve()
    device = resolve_device(cfg.device)
    info = init_distributed(device)
    if device.type == "cuda" and info.enabled:
        device = torch.device("cuda", info.local_rank)
        torch.cuda.set_device(device)
    try:
        return _train(cfg, out_dir, device, info)
    finally:
        cleanup_distributed()


def _train(cfg: DictConfig, out_dir: Path, device: torch.device, info: DistInfo) -> dict[str, float]:
    seed_everything(int(cfg.seed) + info.rank)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=device.type == "cuda")
        torch.backends.cudnn.benchmark = False
        if device.type == "cuda":
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    ckpt_dir = out_dir / "checkpoints"
    if info.is_main:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))

    report = ProblemReport()
    annotations = read_all(cfg.data, report)
    train_anns = select_split(annotations, cfg.data.get("train_split"))
    val_anns = select_split(annotations, cfg.data.get("val_split"))
    if not train_anns or not val_anns:
        raise ValueError(
            f"{cfg.data.root}: {len(train_anns)} training and {len(val_anns)} validation samples "
            f"(splits {cfg.data.get('train_split')!r} / {cfg.data.get('val_split')!r}); both must be non-empty"
        )
    train_ds = make_dataset(cfg, train_anns, train=True)
    val_ds = make_dataset(cfg, val_anns, train=False)
    model = build_model(cfg).to(device)
    loss_fn: LandmarkCategoryLoss = instantiate(cfg.loss).to(device)
    has_categories = any(a.category != NO_CATEGORY for a in train_ds.annotations)

    state = TrainState()
    resume_blob: dict[str, Any] | None = None
    if cfg.resume:
        resume_blob = _find_resume(cfg.resume, ckpt_dir)
        if resume_blob is not None:
            model.load_state_dict(resume_blob["model"])
            state = TrainState(**resume_blob["state"])

    writer = None
    if info.is_main:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out_dir / "tb"))
    stages = list(cfg.train.stages)
    start_time = time.monotonic()
    stopped_early_reason = ""
    last_metrics: dict[str, float] = {}
    try:
        while state.stage_index < len(stages):
            stage = stages[state.stage_index]
            model.set_stage(stage)
            optimizer = instantiate(cfg.optim.optimizer)([p for p in model.parameters() if p.requires_grad])
            scheduler = instantiate(cfg.optim.scheduler)(optimizer)
            if resume_blob is not None:
                optimizer.load_state_dict(resume_blob["optimizer"])
                scheduler.load_state_dict(resume_blob["scheduler"])
                ckpt.set_rng_state(resume_blob["rng"][min(info.rank, len(resume_blob["rng"]) - 1)])
                resume_blob = None
            net: nn.Module = model
            if info.enabled and device.type == "cuda" and cfg.train.get("sync_batchnorm", True):
                # SyncBatchNorm is GPU-only; on CPU (gloo) batch statistics stay per rank.
                net = nn.SyncBatchNorm.convert_sync_batchnorm(model)
            if info.enabled:
                net = DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)
            max_epochs = int((cfg.train.get("stage_epochs") or {}).get(stage, cfg.train.max_epochs))
            finished, reason = True, ""
            while not state.stage_done and state.epoch < max_epochs:
                finished, reason = _run_epoch(
                    cfg, net, model, loss_fn, optimizer, scheduler, train_ds, state, info, device, ckpt_dir, writer,
                    stage, start_time, report,
                )  # fmt: skip
                if finished:
                    last_metrics = _end_epoch(
                        cfg, model, optimizer, scheduler, val_ds, state, info, device, ckpt_dir, out_dir, writer,
                        stage, has_categories,
                    )  # fmt: skip
                if reason:
                    break
            if reason:
                stopped_early_reason = reason
                if not finished:  # stopped mid-epoch: report the model as it was left
                    last_metrics, _ = _val_metrics(model, val_ds, cfg, device, state)
                break
            state.stage_index += 1
            state.epoch = 0
            state.best = math.inf
            state.bad_epochs = 0
            state.stage_done = False
    finally:
        if writer is not None:
            writer.close()
    if info.is_main:
        data_report = report.as_dict()
        (out_dir / "data_report.json").write_text(json.dumps(data_report, indent=2))
        _write_history(out_dir, state)
        if report.problems:
            print(f"data report: {report.summary()}")
    result = dict(last_metrics)
    result.update({"global_step": float(state.global_step), "skipped_samples": float(len(report.errors))})
    if stopped_early_reason:
        result["stopped"] = 1.0
    return result


def _val_metrics(
    model: LandmarkCategoryNet, val_ds: LandmarkDataset, cfg: DictConfig, device: torch.device, state: TrainState
) -> tuple[dict[str, float], tuple[Predictions, Any, dict[int, float] | None]]:
    pred = _validate(model, val_ds, cfg, device)
    ne, topk, _ = score(pred, swap_if_better=False)
    metrics = {"val_ne": float(ne.average), "stage": float(state.stage_index)}
    if topk is not None:
        metrics.update({f"val_top{k}": float(v) for k, v in topk.items()})
    return metrics, (pred, ne, topk)


def _end_epoch(
    cfg: DictConfig, model: LandmarkCategoryNet, optimizer: torch.optim.Optimizer, scheduler: Any,
    val_ds: LandmarkDataset, state: TrainState, info: DistInfo, device: torch.device, ckpt_dir: Path, out_dir: Path,
    writer: Any, stage: str, has_categories: bool,
) -> dict[str, float]:  # fmt: skip
    """Validate, log, update early stopping, and checkpoint (epoch file, last, best)."""
    metrics, (pred, ne, topk) = _val_metrics(model, val_ds, cfg, device, state)
    monitored = float(ne.average)
    if stage == "whole" and has_categories and topk is not None:
        monitored = 1.0 - float(topk[1])
    improved = monitored < state.best - 1e-9
    state.best = min(state.best, monitored)
    state.bad_epochs = 0 if improved else state.bad_epochs + 1
    _log_epoch(writer, state, ne, topk, optimizer, pred, model, val_ds, cfg)
    _append_history(state, "val_ne", state.global_epoch + 1, float(ne.average))
    if topk is not None:
        _append_history(state, "val_top1", state.global_epoch + 1, float(topk[1]))
    state.epoch += 1
    state.global_epoch += 1
    state.step_in_epoch = 0
    patience = int(cfg.train.early_stopping_patience)
    state.stage_done = broadcast_flag(bool(patience and state.bad_epochs >= patience), info, device)
    blob = _checkpoint_blob(cfg, model, optimizer, scheduler, state, info)  # collective under DDP
    if info.is_main:
        ckpt.save_checkpoint(ckpt_dir / f"epoch_{state.global_epoch:03d}.pt", blob)
        ckpt.save_checkpoint(ckpt_dir / "last.pt", blob)
        if improved:
            ckpt.save_checkpoint(ckpt_dir / f"best_{stage}.pt", blob)
            ckpt.save_checkpoint(ckpt_dir / "best.pt", blob)
        _write_history(out_dir, state)
    return metrics


def _find_resume(resume: str, ckpt_dir: Path) -> dict[str, Any] | None:
    if resume == "auto":
        found = ckpt.latest_checkpoint(ckpt_dir)
        if found is None:
            print(f"resume=auto: no loadable checkpoint in {ckpt_dir}, starting fresh")
            return None
        print(f"resuming from {found[0]}")
        return found[1]
    return ckpt.load_checkpoint(resume)


def _checkpoint_blob(
    cfg: DictConfig, model: LandmarkCategoryNet, optimizer: torch.optim.Optimizer, scheduler: Any,
    state: TrainState, info: DistInfo,
) -> dict[str, Any]:  # fmt: skip
    rng = [ckpt.rng_state()]
    if info.enabled:  # every rank's RNG state, gathered to rank 0
        import torch.distributed as dist

        gathered: list[Any] = [None] * info.world_size
        dist.all_gather_object(gathered, rng[0])
        rng = gathered
    return {
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "state": state.as_dict(),
        "rng": rng,
        "config": OmegaConf.to_container(cfg, resolve=True),
        "global_step": state.global_step,
    }


def _train_loader(cfg: DictConfig, ds: LandmarkDataset, state: TrainState, info: DistInfo) -> DataLoader:
    bs = int(cfg.train.batch_size)
    if bs % info.world_size:
        raise ValueError(f"train.batch_size {bs} must be divisible by the number of processes {info.world_size}")
    per_rank = bs // info.world_size
    sampler = EpochSampler(len(ds), shuffle=True, seed=int(cfg.seed), rank=info.rank, world_size=info.world_size)
    sampler.set_epoch(state.global_epoch, start=state.step_in_epoch * per_rank)
    ds.set_epoch(state.global_epoch)
    workers = int(cfg.train.num_workers)
    return DataLoader(
        ds, batch_size=per_rank, sampler=sampler, num_workers=workers, collate_fn=collate_skip, drop_last=True,
        generator=torch.Generator().manual_seed(int(cfg.seed) * 1000 + state.global_epoch),
        persistent_workers=False, pin_memory=False,
    )  # fmt: skip


def _run_epoch(
    cfg: DictConfig, net: nn.Module, model: LandmarkCategoryNet, loss_fn: LandmarkCategoryLoss,
    optimizer: torch.optim.Optimizer,
    scheduler: Any, ds: LandmarkDataset, state: TrainState, info: DistInfo, device: torch.device, ckpt_dir: Path,
    writer: Any, stage: str, start_time: float, report: ProblemReport,
) -> tuple[bool, str]:  # fmt: skip
    """One epoch (from ``state.step_in_epoch``). Returns ``(finished, reason it stopped early)``."""
    loader = _train_loader(cfg, ds, state, info)
    steps_per_epoch = -(-len(ds) // info.world_size) // max(1, int(cfg.train.batch_size) // info.world_size)
    net.train()
    amp = bool(cfg.amp) and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=amp)
    every = int(cfg.train.checkpoint_every_steps or 0)
    max_steps = cfg.train.max_steps
    max_time = cfg.train.max_time_s
    bar = _progress(loader, info, desc=f"{stage} epoch {state.epoch}")
    for batch in bar:
        record_skipped(batch, report)
        if "image" not in batch:
            continue
        targets = {k: v.to(device) for k, v in batch.items() if isinstance(v, torch.Tensor)}
        with torch.autocast(device_type=device.type, dtype=torch.float16, enabled=amp):
            outputs = net(targets["image"])
        losses = loss_fn({k: v.float() for k, v in outputs.items()}, targets)
        logged = {k: float(v.detach()) for k, v in losses.items()}
        loss = _distributed_loss(losses, loss_fn, targets, info) if info.enabled else losses["loss"]
        optimizer.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        if cfg.train.get("dump_grads") and state.global_step == 0 and info.is_main:
            # gradient parity checks (DDP vs one process): the first step's (all-reduced) gradients
            grads = {n: p.grad.detach().cpu().clone() for n, p in model.named_parameters() if p.grad is not None}
            torch.save(grads, Path(cfg.train.dump_grads))
        if cfg.train.grad_clip_norm:
            scaler.unscale_(optimizer)
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(cfg.train.grad_clip_norm))
        scaler.step(optimizer)
        scaler.update()
        state.global_step += 1
        state.step_in_epoch += 1
        if writer is not None and state.global_step % max(1, int(cfg.train.log_every_steps)) == 0:
            for k, v in logged.items():
                writer.add_scalar(f"train/{k}", v, state.global_step)
            writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], state.global_step)
        _append_history(state, "train_loss", state.global_step, logged["loss"])
        if hasattr(bar, "set_postfix"):
            bar.set_postfix(loss=f"{logged['loss']:.4f}")
        reason = ""
        if max_steps is not None and state.global_step >= int(max_steps):
            reason = "max_steps"
        elif max_time is not None and time.monotonic() - start_time >= float(max_time):
            reason = "max_time_s"
        if info.enabled:  # rank 0 decides, so every rank stops at the same step
            stop = broadcast_flag(bool(reason), info, device)
            reason = (reason or "stopped by rank 0") if stop else ""
        if reason or (every and state.global_step % every == 0):
            blob = _checkpoint_blob(cfg, model, optimizer, scheduler, state, info)  # collective under DDP
            if info.is_main:
                ckpt.save_checkpoint(ckpt_dir / "last.pt", blob)
        if reason:
            if state.step_in_epoch >= steps_per_epoch:
                break  # the stop fell on the epoch's last step: finish the epoch normally
            return False, reason
    else:
        reason = ""
    scheduler.step()
    return True, reason


def _distributed_loss(
    losses: dict[str, torch.Tensor], loss_fn: LandmarkCategoryLoss, targets: dict[str, torch.Tensor], info: DistInfo
) -> torch.Tensor:
    """Rescale each term so that DDP's gradient average equals the gradient of the global-batch loss.

    Each term is a mean over its own count (visible landmarks, labelled categories, weighted attributes); the mean
    of per-rank means differs from the global mean when counts differ between ranks. Term ``t`` on rank ``r`` is
    scaled by ``n_r · world / n_total``.
    """
    counts = [targets["visible"].sum(), (targets["category"] != -1).sum().float()]
    attr = targets.get("attributes")
    if attr is not None:
        w = loss_fn.attribute_class_weights.to(attr.device)
        counts.append(torch.where(attr >= 0, w[attr.clamp_min(0)], torch.zeros_like(w[0])).sum())
    else:
        counts.append(torch.zeros((), device=targets["visible"].device))
    local = torch.stack([c.float() for c in counts])
    total = all_reduce_sum(local.detach(), info)
    scale = torch.where(total > 0, local * info.world_size / total.clamp_min(1e-12), torch.zeros_like(local))
    return (
        loss_fn.heatmap_weight * losses["heatmaps"] * scale[0]
        + loss_fn.category_weight * losses["category"] * scale[1]
        + loss_fn.attribute_weight * losses["attributes"] * scale[2]
    )


def _validate(model: LandmarkCategoryNet, ds: LandmarkDataset, cfg: DictConfig, device: torch.device) -> Predictions:
    loader = make_loader(ds, int(cfg.train.batch_size), 0)
    was_training = model.training
    pred = predict(torch_forward(model, device), loader, ds.codec)
    model.train(was_training)
    return pred


def _progress(loader: DataLoader, info: DistInfo, desc: str) -> Iterator[Any]:
    if not info.is_main or os.environ.get("CML_NO_PROGRESS"):
        return iter(loader)
    from tqdm import tqdm

    return tqdm(loader, desc=desc, leave=False, dynamic_ncols=True)  # type: ignore[no-any-return]


def _append_history(state: TrainState, key: str, x: int, y: float) -> None:
    state.history.setdefault(key, []).append([float(x), y])


def _write_history(out_dir: Path, state: TrainState) -> None:
    (out_dir / "history.json").write_text(json.dumps(state.history))


def _log_epoch(
    writer: Any, state: TrainState, ne: Any, topk: dict[int, float] | None, optimizer: torch.optim.Optimizer,
    pred: Predictions, model: LandmarkCategoryNet, val_ds: LandmarkDataset, cfg: DictConfig,
) -> None:  # fmt: skip
    if writer is None:
        return
    step = state.global_step
    writer.add_scalar("val/ne_avg", float(ne.average), step)
    for name, v in zip(LANDMARK_SHORT, ne.per_landmark, strict=True):
        if np.isfinite(v):
            writer.add_scalar(f"val/ne/{name}", float(v), step)
    if topk is not None:
        for k, v in topk.items():
            writer.add_scalar(f"val/top{k}", float(v), step)
    writer.add_scalar("train/epoch_lr", optimizer.param_groups[0]["lr"], step)
    n = min(int(cfg.train.val_images), len(pred.index))
    if n:
        from cml.train.figures import overlay_gallery

        images = [denormalize(item_image(val_ds, int(i))) for i in pred.index[:n]]
        path = Path(cfg.out_dir) / "val_latest.png"
        grid = overlay_gallery(images, pred.landmarks[:n], pred.true[:n], pred.visible[:n], path, cols=4)
        writer.add_image("val/landmarks", grid, step, dataformats="HWC")
        writer.add_image("val/heatmaps", _heatmap_grid(model, val_ds, pred, n), step, dataformats="HW")
    writer.flush()


def _heatmap_grid(model: LandmarkCategoryNet, ds: LandmarkDataset, pred: Predictions, n: int) -> np.ndarray:
    """Top row: true heatmaps (max over the 8); bottom row: predicted, for the first ``n`` validation images."""
    items = [item for item in (ds[int(i)] for i in pred.index[:n]) if item is not None and "image" in item]
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    with torch.no_grad():
        out = model(torch.stack([it["image"] for it in items]).to(device))["heatmaps"].float().cpu().numpy()
    model.train(was_training)
    true = np.concatenate([it["heatmaps"].numpy().max(0) for it in items], axis=1)
    predicted = np.concatenate(list(out.max(1)), axis=1)
    return np.concatenate([true, predicted], axis=0).clip(0, 1)
