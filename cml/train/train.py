"""``train(cfg)``: the typed training function behind ``cml-train``, and the loop it runs.

Stages follow the paper: ``landmarks`` (backbone + landmark branch) then ``whole`` (landmark branch frozen); ``all``
trains everything on the whole loss at once (landmarks keep their supervision while the category head learns). Each
stage gets a fresh optimizer and scheduler, up to ``train.max_epochs`` epochs and early stopping on the validation
metric (NE for ``landmarks`` and ``all``, 1 − top-1 for ``whole`` when the data has categories, else NE).

:func:`train_one_epoch` (optimizer steps over a loader) and :func:`validate` (predictions over a dataset) take
explicit objects, so a test can drive them with a tiny model; :func:`train` wires them to the config, the
checkpoints and the logs.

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
from collections.abc import Callable, Iterator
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

from cml.data.dataset import LandmarkDataset, collate_skip, item_image, record_problems
from cml.data.errors import ProblemReport
from cml.data.tables import LANDMARK_SHORT, NO_CATEGORY
from cml.errors import UserError
from cml.metrics import NEResult
from cml.models.losses import LandmarkCategoryLoss
from cml.models.network import LandmarkCategoryNet
from cml.train import checkpoint as ckpt
from cml.train.builders import (
    build_model,
    dataset_label,
    make_dataset,
    read_all,
    render_command,
    render_if_missing,
    resolve_device,
    select_split,
)
from cml.train.config_checks import check_train_config
from cml.train.distributed import (
    DistInfo,
    all_reduce_sum,
    broadcast_flag,
    broadcast_object,
    cleanup_distributed,
    init_distributed,
)
from cml.train.evaluate import Predictions, denormalize, make_loader, predict, score, torch_forward
from cml.train.metrics_file import build_metrics, write_metrics_json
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


@dataclass(frozen=True)
class LoopSettings:
    """What :func:`train_one_epoch` does at each step, from ``cfg.train`` and ``cfg.amp`` (:meth:`from_config`).

    Attributes:
        amp: float16 autocast and gradient scaling (CUDA only; ignored on CPU).
        grad_clip_norm: clip the gradient's global norm to this (``None``: no clipping).
        log_every_steps: TensorBoard scalars every N steps.
        checkpoint_every_steps: also save ``last.pt`` every N steps (0: only at epoch ends and stops).
        max_steps: stop after this many optimizer steps in total.
        deadline: stop at this ``time.monotonic()`` value.
        dump_grads: save the first step's gradients here (DDP / one-process parity checks).
    """

    amp: bool = False
    grad_clip_norm: float | None = None
    log_every_steps: int = 10
    checkpoint_every_steps: int = 0
    max_steps: int | None = None
    deadline: float | None = None
    dump_grads: Path | None = None

    @classmethod
    def from_config(cls, cfg: DictConfig, device: torch.device, start_time: float) -> LoopSettings:
        t = cfg.train
        return cls(
            amp=bool(cfg.amp) and device.type == "cuda",
            grad_clip_norm=float(t.grad_clip_norm) if t.grad_clip_norm else None,
            log_every_steps=max(1, int(t.log_every_steps)),
            checkpoint_every_steps=int(t.checkpoint_every_steps or 0),
            max_steps=None if t.max_steps is None else int(t.max_steps),
            deadline=None if t.max_time_s is None else start_time + float(t.max_time_s),
            dump_grads=Path(t.dump_grads) if t.get("dump_grads") else None,
        )


@dataclass
class EpochHooks:
    """What :func:`train_one_epoch` reports to, besides the model and state it updates.

    Attributes:
        info: this process's place under ``torchrun`` (single process by default).
        writer: TensorBoard writer (rank 0), or ``None``.
        report: collects the samples a batch skipped.
        save_last: writes ``last.pt`` (called on every rank: gathering the RNG states is collective under DDP).
        desc: progress-bar label.
    """

    info: DistInfo = field(default_factory=DistInfo)
    writer: Any = None
    report: ProblemReport | None = None
    save_last: Callable[[], None] | None = None
    desc: str = ""


@dataclass(frozen=True)
class EpochResult:
    """How a call of :func:`train_one_epoch` ended.

    Attributes:
        finished: the epoch's last step was taken (the scheduler steps and the epoch is validated).
        stop_reason: why training stops now (``"max_steps"``, ``"max_time_s"``, ...), ``""`` to go on.
        steps: optimizer steps taken by this call.
    """

    finished: bool
    stop_reason: str
    steps: int


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - seeds the legacy global state third-party code uses
    torch.manual_seed(seed)


def train(cfg: DictConfig) -> dict[str, float]:
    """Train the configured model; returns the final validation metrics of the last stage.

    Writes under ``cfg.out_dir``: ``checkpoints/`` (``last.pt``, ``best.pt``, ``best_<stage>.pt`` and the newest
    ``train.keep_epochs`` ``epoch_NNN.pt``), ``metrics.json`` (the validation of ``best.pt``, for
    ``cml-eval --compare``), ``tb/`` (TensorBoard events), ``history.json``, ``data_report.json``, ``config.yaml``.

    Raises:
        UserError: before the first epoch, for a config value that cannot work, missing data, or a training set
            too small for a single optimizer step; later, for an epoch in which every batch was skipped.
    """
    check_train_config(cfg)
    device = resolve_device(cfg.device)
    info = init_distributed(device)
    if device.type == "cuda" and info.enabled:
        device = torch.device("cuda", info.local_rank)
        torch.cuda.set_device(device)
    try:
        # each rank resolved its own timestamped default; rank 0's is the run's
        out_dir = broadcast_object(Path(cfg.out_dir).expanduser().resolve(), info)
        return _train(cfg, out_dir, device, info)
    finally:
        cleanup_distributed()


@dataclass
class _Run:
    """The objects one training run holds from start to end."""

    cfg: DictConfig
    out_dir: Path
    device: torch.device
    info: DistInfo
    model: LandmarkCategoryNet
    loss_fn: LandmarkCategoryLoss
    train_ds: LandmarkDataset
    val_ds: LandmarkDataset
    report: ProblemReport
    state: TrainState
    loop: LoopSettings
    start_time: float
    writer: Any = None

    @property
    def ckpt_dir(self) -> Path:
        return self.out_dir / "checkpoints"

    @property
    def has_categories(self) -> bool:
        return any(a.category != NO_CATEGORY for a in self.train_ds.annotations)


def _train(cfg: DictConfig, out_dir: Path, device: torch.device, info: DistInfo) -> dict[str, float]:
    _configure_determinism(cfg, device, info)
    if cfg.data.get("render_if_missing") and render_command(cfg.data) is not None:
        if info.enabled:
            raise UserError("data.render_if_missing does not run under torchrun: render the data first")
        render_if_missing(cfg.data)
    report = ProblemReport()
    train_ds, val_ds = _datasets(cfg, report)
    steps_per_epoch = _check_steps_per_epoch(cfg, train_ds, info)
    if info.is_main:  # nothing is written before the data is known to train
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
        keep = cfg.train.keep_epochs
        epochs = "every epoch_NNN.pt" if keep is None else f"the newest {keep} epoch_NNN.pt"
        print(f"training {len(train_ds)} samples, {steps_per_epoch} steps per epoch; checkpoints in "
              f"{out_dir / 'checkpoints'}: last.pt, best.pt, best_<stage>.pt and {epochs} (train.keep_epochs)")
    model = build_model(cfg).to(device)
    loss_fn: LandmarkCategoryLoss = instantiate(cfg.loss).to(device)
    state = TrainState()
    resume_blob = _find_resume(cfg.resume, out_dir / "checkpoints") if cfg.resume else None
    if resume_blob is not None:
        model.load_state_dict(resume_blob["model"])
        state = TrainState(**resume_blob["state"])
    elif cfg.get("init_checkpoint"):
        _load_init_weights(model, Path(str(cfg.init_checkpoint)))
        if info.is_main:  # which file the run started from, as it was then (it may be overwritten later)
            init = Path(str(cfg.init_checkpoint))
            (out_dir / "init.json").write_text(json.dumps({
                "path": str(init), "sha256": ckpt.file_sha256(init),
                "weights_sha256": ckpt.weights_fingerprint(model),
            }, indent=2))  # fmt: skip
    start = time.monotonic()
    run = _Run(cfg, out_dir, device, info, model, loss_fn, train_ds, val_ds, report, state,
               LoopSettings.from_config(cfg, device, start), start)  # fmt: skip
    if info.is_main:
        from torch.utils.tensorboard import SummaryWriter

        run.writer = SummaryWriter(str(out_dir / "tb"))
    try:
        last_metrics, stop_reason = _run_stages(run, resume_blob)
    finally:
        if run.writer is not None:
            run.writer.close()
    if info.is_main:
        (out_dir / "data_report.json").write_text(json.dumps(report.as_dict(), indent=2))
        _write_history(out_dir, state)
        if report.problems:
            print(f"data report: {report.summary()}")
        print(_summary(run, stop_reason))
    result = dict(last_metrics)
    result.update({"global_step": float(state.global_step), "skipped_samples": float(len(report.errors))})
    if stop_reason:
        result["stopped"] = 1.0
    return result


def _load_init_weights(model: nn.Module, path: Path) -> None:
    """Start from another run's weights (fine-tuning): the model only, not its optimizer or position."""
    blob = ckpt.read_checkpoint_file(path)
    state = blob.get("model") if isinstance(blob, dict) else None
    if not isinstance(state, dict):
        raise UserError(f"init_checkpoint={path}: not a cml checkpoint (no 'model' weights)")
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0]
        raise UserError(f"init_checkpoint={path}: its weights do not fit the configured model ({first})") from err


def _configure_determinism(cfg: DictConfig, device: torch.device, info: DistInfo) -> None:
    seed_everything(int(cfg.seed) + info.rank)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=device.type == "cuda")
        torch.backends.cudnn.benchmark = False
        if device.type == "cuda":
            os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")


def _datasets(cfg: DictConfig, report: ProblemReport) -> tuple[LandmarkDataset, LandmarkDataset]:
    """The training (augmented) and validation datasets of the configured splits."""
    annotations = read_all(cfg.data, report)
    train_anns = select_split(annotations, cfg.data.get("train_split"))
    val_anns = select_split(annotations, cfg.data.get("val_split"))
    if not train_anns or not val_anns:
        raise UserError(
            f"{cfg.data.root}: {len(train_anns)} training and {len(val_anns)} validation samples "
            f"(splits {cfg.data.get('train_split')!r} / {cfg.data.get('val_split')!r}); both must be non-empty"
        )
    return make_dataset(cfg, train_anns, train=True), make_dataset(cfg, val_anns, train=False)


def _check_steps_per_epoch(cfg: DictConfig, train_ds: LandmarkDataset, info: DistInfo) -> int:
    """Optimizer steps in one epoch; a UserError when there would be none (the last partial batch is dropped)."""
    bs = int(cfg.train.batch_size)
    if bs % info.world_size:
        raise UserError(f"train.batch_size={bs} must be divisible by the number of processes ({info.world_size})")
    per_rank = bs // info.world_size
    steps = -(-len(train_ds) // info.world_size) // per_rank
    if steps == 0:
        n, split = len(train_ds), cfg.data.get("train_split")
        ranks = f" over {info.world_size} processes" if info.enabled else ""
        cmd = render_command(cfg.data)
        more = f" (render more: {' '.join(cmd)} with a larger --count)" if cmd else ""
        raise UserError(
            f"{cfg.data.root}: {n} training sample(s) (split {split!r}) but train.batch_size={bs}{ranks}: the last "
            f"partial batch is dropped, so no epoch would take an optimizer step. Use at least {bs} training "
            f"samples{more}, or train.batch_size={max(info.world_size, n - n % info.world_size)} or lower"
        )
    return steps


def _run_stages(run: _Run, resume_blob: dict[str, Any] | None) -> tuple[dict[str, float], str]:
    """Every stage from ``run.state`` on; returns the last validation metrics and why training stopped early."""
    cfg, state = run.cfg, run.state
    stages = list(cfg.train.stages)
    last_metrics: dict[str, float] = {}
    while state.stage_index < len(stages):
        stage = stages[state.stage_index]
        run.model.set_stage(stage)
        optimizer, scheduler = _stage_optimizer(cfg, run.model)
        if resume_blob is not None:
            optimizer.load_state_dict(resume_blob["optimizer"])
            scheduler.load_state_dict(resume_blob["scheduler"])
            ckpt.set_rng_state(resume_blob["rng"][min(run.info.rank, len(resume_blob["rng"]) - 1)])
            resume_blob = None
        net = _distributed_model(run.model, cfg, run.info, run.device)
        max_epochs = int((cfg.train.get("stage_epochs") or {}).get(stage, cfg.train.max_epochs))

        def save_last(optimizer: torch.optim.Optimizer = optimizer, scheduler: Any = scheduler) -> None:
            blob = _checkpoint_blob(cfg, run.model, optimizer, scheduler, state, run.info)  # collective under DDP
            if run.info.is_main:
                ckpt.save_checkpoint(run.ckpt_dir / "last.pt", blob)

        hooks = EpochHooks(run.info, run.writer, run.report, save_last)
        result = EpochResult(finished=True, stop_reason="", steps=0)
        while not state.stage_done and state.epoch < max_epochs:
            loader = _train_loader(cfg, run.train_ds, state, run.info)
            hooks.desc = f"{stage} epoch {state.epoch}"
            result = train_one_epoch(net, loader, optimizer, loss_fn=run.loss_fn, device=run.device, state=state,
                                     loop=run.loop, hooks=hooks)  # fmt: skip
            if result.finished and state.step_in_epoch == 0:
                raise UserError(
                    f"{stage} epoch {state.epoch} took no optimizer step: every batch was skipped. "
                    f"{run.report.summary(max_lines=5)}"
                )
            if result.finished:
                scheduler.step()
                last_metrics = _end_epoch(run, optimizer, scheduler, stage)
            if result.stop_reason:
                break
        if result.stop_reason:
            if not result.finished:  # stopped mid-epoch: report (and keep, when best) the model as it was left
                last_metrics = _stopped_mid_epoch(run, optimizer, scheduler, stage)
            return last_metrics, result.stop_reason
        state.stage_index += 1
        state.epoch = 0
        state.best = math.inf
        state.bad_epochs = 0
        state.stage_done = False
    return last_metrics, ""


def _stage_optimizer(cfg: DictConfig, model: nn.Module) -> tuple[torch.optim.Optimizer, Any]:
    """A fresh optimizer over the stage's trainable parameters, and its scheduler."""
    optimizer = instantiate(cfg.optim.optimizer)([p for p in model.parameters() if p.requires_grad])
    return optimizer, instantiate(cfg.optim.scheduler)(optimizer)


def _distributed_model(model: nn.Module, cfg: DictConfig, info: DistInfo, device: torch.device) -> nn.Module:
    """``model`` as the loop runs it: wrapped in DDP under ``torchrun`` (SyncBatchNorm on GPU), else itself."""
    if not info.enabled:
        return model
    net = model
    if device.type == "cuda" and cfg.train.get("sync_batchnorm", True):
        # SyncBatchNorm is GPU-only; on CPU (gloo) batch statistics stay per rank.
        net = nn.SyncBatchNorm.convert_sync_batchnorm(model)
    return DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)


def _unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, DistributedDataParallel) else model


def train_one_epoch(
    model: nn.Module,
    loader: DataLoader,
    optimizer: torch.optim.Optimizer,
    *,
    loss_fn: LandmarkCategoryLoss,
    device: torch.device,
    state: TrainState,
    loop: LoopSettings,
    hooks: EpochHooks | None = None,
) -> EpochResult:
    """Optimizer steps over ``loader``: the rest of an epoch, from ``state.step_in_epoch`` on.

    Args:
        model: the network, DDP-wrapped under ``torchrun``; put in training mode.
        loader: batches of this epoch still to run (the sampler already skips the steps taken).
        optimizer: steps once per batch.
        loss_fn: the landmark + category loss.
        device: where the batches go.
        state: ``global_step``, ``step_in_epoch`` and the loss history are advanced in place.
        loop: amp, clipping, logging, mid-epoch checkpoints and the stop conditions.
        hooks: distributed info, TensorBoard writer, skipped-sample report, the ``last.pt`` writer.

    Returns:
        Whether the epoch finished, why training stops (``""``: it goes on), and the steps taken.
    """
    hooks = hooks or EpochHooks()
    info = hooks.info
    steps_per_epoch = state.step_in_epoch + len(loader)
    model.train()
    scaler = torch.amp.GradScaler("cuda", enabled=loop.amp)
    steps = 0
    bar = _progress(loader, info, desc=hooks.desc)
    for batch in bar:
        if hooks.report is not None:
            record_problems(batch, hooks.report)
        if "image" not in batch:
            continue
        logged = _optimizer_step(model, batch, optimizer, scaler, loss_fn, device, state, loop, info)
        state.global_step += 1
        state.step_in_epoch += 1
        steps += 1
        _log_step(hooks.writer, state, logged, optimizer, loop)
        if hasattr(bar, "set_postfix"):
            bar.set_postfix(loss=f"{logged['loss']:.4f}")
        reason = _stop_reason(state, loop, info, device)
        every = loop.checkpoint_every_steps
        if hooks.save_last is not None and (reason or (every and state.global_step % every == 0)):
            hooks.save_last()
        if reason:
            # a stop on the epoch's last step finishes the epoch normally
            return EpochResult(state.step_in_epoch >= steps_per_epoch, reason, steps)
    return EpochResult(True, "", steps)


def _optimizer_step(
    model: nn.Module, batch: dict[str, Any], optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler,
    loss_fn: LandmarkCategoryLoss, device: torch.device, state: TrainState, loop: LoopSettings, info: DistInfo,
) -> dict[str, float]:  # fmt: skip
    """Forward, loss, backward and one optimizer step on ``batch``; returns the loss terms as floats."""
    targets = {k: v.to(device) for k, v in batch.items() if isinstance(v, torch.Tensor)}
    with torch.autocast(device_type=device.type, dtype=torch.float16, enabled=loop.amp):
        outputs = model(targets["image"])
    losses = loss_fn({k: v.float() for k, v in outputs.items()}, targets)
    logged = {k: float(v.detach()) for k, v in losses.items()}
    loss = _distributed_loss(losses, loss_fn, targets, info) if info.enabled else losses["loss"]
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    if loop.dump_grads is not None and state.global_step == 0 and info.is_main:
        # gradient parity checks (DDP vs one process): the first step's (all-reduced) gradients
        named = _unwrap(model).named_parameters()
        torch.save({n: p.grad.detach().cpu().clone() for n, p in named if p.grad is not None}, loop.dump_grads)
    if loop.grad_clip_norm:
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_(model.parameters(), loop.grad_clip_norm)
    scaler.step(optimizer)
    scaler.update()
    return logged


def _log_step(
    writer: Any, state: TrainState, logged: dict[str, float], optimizer: torch.optim.Optimizer, loop: LoopSettings
) -> None:
    if writer is not None and state.global_step % loop.log_every_steps == 0:
        for k, v in logged.items():
            writer.add_scalar(f"train/{k}", v, state.global_step)
        writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], state.global_step)
    _append_history(state, "train_loss", state.global_step, logged["loss"])


def _stop_reason(state: TrainState, loop: LoopSettings, info: DistInfo, device: torch.device) -> str:
    """``"max_steps"`` / ``"max_time_s"`` when a limit is reached, else ``""``; rank 0 decides under DDP."""
    reason = ""
    if loop.max_steps is not None and state.global_step >= loop.max_steps:
        reason = "max_steps"
    elif loop.deadline is not None and time.monotonic() >= loop.deadline:
        reason = "max_time_s"
    if info.enabled:  # rank 0 decides, so every rank stops at the same step
        stop = broadcast_flag(bool(reason), info, device)
        reason = (reason or "stopped by rank 0") if stop else ""
    return reason


def validate(
    model: nn.Module, dataset: LandmarkDataset, batch_size: int, device: torch.device, flip_test: bool = False
) -> Predictions:
    """Predictions of ``model`` over every item of ``dataset`` (eval mode; the previous mode is restored), with the
    test-time flip when ``flip_test`` (config ``flip_test``, what evaluation and the exported model will do)."""
    was_training = model.training
    pred = predict(torch_forward(model, device, flip_test), make_loader(dataset, batch_size, 0), dataset.codec)
    model.train(was_training)
    return pred


def _val_metrics(run: _Run) -> tuple[dict[str, float], tuple[Predictions, NEResult, dict[int, float] | None]]:
    pred = validate(run.model, run.val_ds, int(run.cfg.train.batch_size), run.device,
                    bool(run.cfg.get("flip_test", False)))
    ne, topk, _ = score(pred, swap_if_better=False)
    metrics = {"val_ne": float(ne.average), "stage": float(run.state.stage_index)}
    if topk is not None:
        metrics.update({f"val_top{k}": float(v) for k, v in topk.items()})
    return metrics, (pred, ne, topk)


def _end_epoch(run: _Run, optimizer: torch.optim.Optimizer, scheduler: Any, stage: str) -> dict[str, float]:
    """Validate, log, update early stopping, and checkpoint (epoch file, last, best)."""
    cfg, state, info = run.cfg, run.state, run.info
    metrics, (pred, ne, topk) = _val_metrics(run)
    monitored = _monitored(run, stage, ne, topk)
    improved = monitored < state.best - 1e-9
    state.best = min(state.best, monitored)
    state.bad_epochs = 0 if improved else state.bad_epochs + 1
    _log_epoch(run.writer, state, ne, topk, optimizer, pred, run.model, run.val_ds, cfg)
    _append_history(state, "val_ne", state.global_epoch + 1, float(ne.average))
    if topk is not None:
        _append_history(state, "val_top1", state.global_epoch + 1, float(topk[1]))
    state.epoch += 1
    state.global_epoch += 1
    state.step_in_epoch = 0
    patience = int(cfg.train.early_stopping_patience)
    out_of_time = _stage_time_used(run)
    state.stage_done = broadcast_flag(bool(patience and state.bad_epochs >= patience) or out_of_time, info, run.device)
    if out_of_time and info.is_main:
        print(f"stage {stage} ends after epoch {state.epoch}: its share of train.max_time_s is used "
              f"(train.stage_time_share)")
    blob = _checkpoint_blob(cfg, run.model, optimizer, scheduler, state, info)  # collective under DDP
    if info.is_main:
        ckpt.save_checkpoint(run.ckpt_dir / f"epoch_{state.global_epoch:03d}.pt", blob)
        ckpt.save_checkpoint(run.ckpt_dir / "last.pt", blob)
        ckpt.prune_epoch_checkpoints(run.ckpt_dir, cfg.train.keep_epochs)
        if improved:
            _save_best(run, blob, stage, ne, topk)
        _write_history(run.out_dir, state)
    return metrics


def _stage_time_used(run: _Run) -> bool:
    """With ``train.stage_time_share``, whether the current stage (not the last) has used its share of
    ``train.max_time_s``: stage ``i`` may train until ``max_time_s * (share_0 + ... + share_i) / sum(shares)`` after
    the start, so time an earlier stage left unused goes to the later ones, and on a slow machine every stage is cut
    in proportion instead of the cap cutting the last stage alone. Checked at epoch ends."""
    shares = run.cfg.train.get("stage_time_share")
    max_time = run.cfg.train.max_time_s
    stages = list(run.cfg.train.stages)
    if not shares or max_time is None or run.state.stage_index >= len(stages) - 1:
        return False
    weights = [float(shares[stage]) for stage in stages]
    until = float(max_time) * sum(weights[: run.state.stage_index + 1]) / sum(weights)
    return time.monotonic() - run.start_time >= until


def _monitored(run: _Run, stage: str, ne: NEResult, topk: dict[int, float] | None) -> float:
    """The early-stopping metric (lower is better): NE, or 1 − top-1 in the ``whole`` stage of labelled data."""
    if stage == "whole" and run.has_categories and topk is not None:
        return 1.0 - float(topk[1])
    return float(ne.average)


def _save_best(run: _Run, blob: dict[str, Any], stage: str, ne: NEResult, topk: dict[int, float] | None) -> None:
    """``best_<stage>.pt``, ``best.pt`` and the ``metrics.json`` of their validation (rank 0 only)."""
    ckpt.save_checkpoint(run.ckpt_dir / f"best_{stage}.pt", blob)
    best = ckpt.save_checkpoint(run.ckpt_dir / "best.pt", blob)
    state = run.state
    metrics = build_metrics(
        dataset_label(run.cfg), ne=ne, swap_if_better=False, topk=topk, split=run.cfg.data.get("val_split"),
        model=str(best), num_samples=ne.num_samples,
        extra={"source": "cml-train validation of best.pt", "stage": stage, "epoch": state.global_epoch,
               "global_step": state.global_step},
    )  # fmt: skip
    write_metrics_json(run.out_dir / "metrics.json", metrics)


def _stopped_mid_epoch(run: _Run, optimizer: torch.optim.Optimizer, scheduler: Any, stage: str) -> dict[str, float]:
    """Validate the model as a mid-epoch stop left it; it becomes ``best.pt`` when it beats the stage's best.

    The early-stopping state is left as ``last.pt`` holds it, so a resumed run continues exactly.
    """
    metrics, (_, ne, topk) = _val_metrics(run)
    better = not (run.ckpt_dir / "best.pt").exists() or _monitored(run, stage, ne, topk) < run.state.best - 1e-9
    if broadcast_flag(better, run.info, run.device):  # rank 0 decides: the blob is collective
        blob = _checkpoint_blob(run.cfg, run.model, optimizer, scheduler, run.state, run.info)  # collective
        if run.info.is_main:
            _save_best(run, blob, stage, ne, topk)
    return metrics


def _summary(run: _Run, stop_reason: str) -> str:
    """What the run trained: steps, samples, the best validation and where its checkpoint is."""
    state, cfg = run.state, run.cfg
    bs = int(cfg.train.batch_size)
    stopped = f"; stopped by {stop_reason}" if stop_reason else ""
    lines = [
        f"trained {state.global_step} optimizer steps x batch {bs} = {state.global_step * bs} samples "
        f"({len(run.train_ds)} training samples, {state.global_epoch} epochs, stages {list(cfg.train.stages)}) "
        f"in {time.monotonic() - run.start_time:.1f} s{stopped}"
    ]
    metrics_path = run.out_dir / "metrics.json"
    best = run.ckpt_dir / "best.pt"
    if metrics_path.is_file() and best.is_file():
        m = json.loads(metrics_path.read_text())
        extra = m.get("extra", {})
        top1 = m.get("topk", {}).get("1")
        acc = f", top-1 {100 * top1:.1f}%" if top1 is not None else ""
        ne_avg = m.get("ne", {}).get("average")
        ne_txt = f"{ne_avg:.4f}" if ne_avg is not None else "n/a"
        lines.append(
            f"best validation ({m.get('split')} split, {m.get('num_samples')} samples): NE {ne_txt}{acc} "
            f"(stage {extra.get('stage')}, step {extra.get('global_step')}) -> {best}"
        )
        lines.append(f"its metrics: {metrics_path} (cml-eval --compare {run.out_dir} ...)")
    lines.append(f"last checkpoint: {run.ckpt_dir / 'last.pt'}")
    return "\n".join(lines)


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
    """This rank's batches of epoch ``state.global_epoch``, from step ``state.step_in_epoch`` on."""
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
    writer: Any, state: TrainState, ne: NEResult, topk: dict[int, float] | None, optimizer: torch.optim.Optimizer,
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
