"""Throughput probes used by the demo report: data loading alone versus training steps alone."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import torch
from torch import nn


def loader_throughput(loader: Iterable[dict[str, Any]], max_batches: int) -> float:
    """Images per second delivered by ``loader`` (decoding, crop, augmentation, heatmaps, collation)."""
    n = 0
    start = time.perf_counter()
    for i, batch in enumerate(loader):
        n += len(batch.get("index", []))
        if i + 1 >= max_batches:
            break
    return n / max(time.perf_counter() - start, 1e-9)


def train_step_throughput(
    model: nn.Module, loss_fn: nn.Module, batch: dict[str, torch.Tensor], steps: int, warmup: int = 1
) -> float:
    """Images per second of forward + backward + Adam step on one fixed batch (no data loading)."""
    targets = {k: v for k, v in batch.items() if isinstance(v, torch.Tensor)}
    model.train()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4)

    def step() -> None:
        loss = loss_fn(model(targets["image"]), targets)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(warmup):
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps * len(targets["image"]) / max(time.perf_counter() - start, 1e-9)
