"""A resumable, distributed-aware sampler: the order of epoch ``e`` depends only on ``(seed, e)``."""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch.utils.data import Sampler


class EpochSampler(Sampler[int]):
    """Shuffled (or ordered) indices, sharded over ranks, that can start part-way through an epoch.

    Rank ``r`` of ``world_size`` takes ``perm[r::world_size]`` of a permutation padded (by wrapping) to a multiple
    of ``world_size``, like ``DistributedSampler``, so every rank sees the same number of samples.

    Args:
        length: dataset size.
        shuffle: permute with a generator seeded by ``seed + epoch``.
        seed: base seed, shared by all ranks.
        rank, world_size: this process's shard.
    """

    def __init__(self, length: int, *, shuffle: bool = True, seed: int = 0, rank: int = 0, world_size: int = 1) -> None:
        if length <= 0:
            raise ValueError("EpochSampler: the dataset is empty")
        self.length = length
        self.shuffle = shuffle
        self.seed = seed
        self.rank = rank
        self.world_size = world_size
        self.epoch = 0
        self.start = 0
        self.per_rank = -(-length // world_size)

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        """Select the epoch and skip the first ``start`` samples of this rank's shard (resume mid-epoch)."""
        self.epoch = epoch
        self.start = start

    def order(self) -> list[int]:
        if self.shuffle:
            g = torch.Generator().manual_seed(self.seed + self.epoch)
            perm = torch.randperm(self.length, generator=g).tolist()
        else:
            perm = list(range(self.length))
        total = self.per_rank * self.world_size
        perm = (perm * (-(-total // self.length)))[:total]
        return perm[self.rank :: self.world_size]

    def __iter__(self) -> Iterator[int]:
        return iter(self.order()[self.start :])

    def __len__(self) -> int:
        return self.per_rank - self.start
