"""Oriented convolutions: Active Rotating Filters (ARF), averaged ORConv (A-ORConv), and S-ORAlign.

Plain PyTorch (no CUDA extension), so the same code runs on CPU, GPU, and exports to ONNX.

Layout conventions
    * An oriented feature map with ``G`` groups and ``N`` orientations is an ordinary ``(B, G·N, H, W)`` tensor whose
      channel ``g·N + r`` holds orientation ``r`` of group ``g`` (group-major).
    * The learnable weight of an ARF is ``(out, in, N_in, k, k)``; ``N_in`` is 1 for a layer that reads plain images
      and ``N`` otherwise.
    * Rotation ``r`` of the filter bank turns every ``k×k`` kernel by ``r·360/N`` degrees **clockwise** (as in ORN)
      and cyclically shifts the input-orientation axis by ``r``:
      ``bank[o·N + r, i·N_in + n] = rot_r(weight[o, i, (n - r) mod N_in])``.
      With this bank, rotating the input image by 90° clockwise rotates every output map by 90° clockwise and moves
      orientation ``r`` to ``r + N/4`` (tested in float64).

Rotating a ``k×k`` kernel
    * Multiples of 90°: ``torch.rot90`` (an exact permutation).
    * 45° steps (``N = 8``) on a 3×3 kernel: the eight border taps move one place clockwise around the ring, the
      centre stays. This is the nearest-neighbour 45° rotation of the 3×3 grid (the table ORN uses); it is an exact
      permutation, so two 45° steps equal ``torch.rot90`` exactly and the eight rotations form a cyclic group, which
      bilinear interpolation would not (it blurs, and blur does not compose back to a permutation).
    * 1×1 kernels are unchanged by any rotation. Other (k, N) pairs raise ``ValueError``.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

# Clockwise order of the eight border taps of a 3×3 kernel, as (row, col).
_RING_3X3: tuple[tuple[int, int], ...] = ((0, 0), (0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (1, 0))


def kernel_rotation_index(kernel_size: int, orientations: int) -> Tensor:
    """Spatial gather tables for the ``N`` clockwise rotations of a ``k×k`` kernel.

    Args:
        kernel_size: ``k``.
        orientations: ``N``; rotation ``r`` turns the kernel by ``r·360/N`` degrees clockwise.

    Returns:
        (N, k·k) int64: ``rotated.flatten()[j] = kernel.flatten()[index[r, j]]``.

    Raises:
        ValueError: for a rotation that is not an exact permutation of the ``k×k`` grid (see the module docstring).
    """
    k, n = int(kernel_size), int(orientations)
    if k < 1 or n < 1:
        raise ValueError(f"kernel_size and orientations must be >= 1, got {kernel_size}, {orientations}")
    base = torch.arange(k * k).reshape(k, k)
    rows = []
    for r in range(n):
        if (4 * r) % n == 0:  # a multiple of 90 degrees
            rotated = torch.rot90(base, k=-(4 * r) // n, dims=(0, 1))  # negative k = clockwise
        elif k == 1:
            rotated = base
        elif k == 3 and n == 8:
            rotated = base.clone()
            for j, (row, col) in enumerate(_RING_3X3):  # the tap at ring position j moves to j + r
                dst = _RING_3X3[(j + r) % 8]
                rotated[dst] = base[row, col]
        else:
            raise ValueError(
                f"orientations={n} with kernel_size={k}: only multiples of 90 degrees, 1x1 kernels, or 3x3 kernels "
                "with 8 orientations are exact rotations"
            )
        rows.append(rotated.reshape(-1))
    return torch.stack(rows)


def filter_bank_index(kernel_size: int, orientations: int, in_orientations: int) -> Tensor:
    """Gather table that turns a flattened ARF weight into the rotated filter bank.

    Args:
        kernel_size: ``k``.
        orientations: ``N`` output orientations.
        in_orientations: ``N_in``, 1 (plain input) or ``N``.

    Returns:
        (N, N_in·k·k) int64: ``bank[o, r, i, :] = weight.reshape(out, in, N_in·k·k)[o, i, index[r]]``.
    """
    if in_orientations not in (1, orientations):
        raise ValueError(f"in_orientations must be 1 or orientations={orientations}, got {in_orientations}")
    kk = kernel_size * kernel_size
    spatial = kernel_rotation_index(kernel_size, orientations)  # (N, kk)
    r = torch.arange(orientations)[:, None]
    n = torch.arange(in_orientations)[None, :]
    source_orientation = (n - r) % in_orientations  # (N, N_in): cyclic shift of the orientation axis by r
    index = source_orientation[:, :, None] * kk + spatial[:, None, :]  # (N, N_in, kk)
    return index.reshape(orientations, in_orientations * kk)


class _MeanOfCopiesGrad(torch.autograd.Function):
    """Identity forward; backward divides the gradient by ``N`` (sum over N rotated copies -> their mean)."""

    @staticmethod
    def forward(ctx: Any, weight: Tensor, copies: int) -> Tensor:
        ctx.copies = copies
        return weight.view_as(weight)

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[Tensor, None]:
        return grad / ctx.copies, None


class ORConv2d(nn.Module):
    """Active Rotating Filter convolution; ``averaged=True`` (default) makes it an A-ORConv.

    ``x (B, in·N_in, H, W) -> (B, out·N, H', W')``. The weight is ``(out, in, N_in, k, k)``: a quarter of the
    parameters of an ordinary convolution with the same channel widths when ``N = 4``. The bias is one value per
    output group, shared by its ``N`` orientations (a per-orientation bias would break equivariance).

    With ``averaged=True`` the gradient that reaches the shared weight is the **mean** of the gradients of its ``N``
    rotated copies in the filter bank (a custom autograd function divides the summed gradient by ``N``); with
    ``averaged=False`` it is their sum, as in the original ORConv.

    Args:
        in_groups: input groups ``in`` (for a plain RGB input: 3 with ``in_orientations=1``).
        out_groups: output groups ``out``; the layer emits ``out·N`` channels.
        kernel_size: ``k``.
        orientations: ``N``.
        in_orientations: ``N_in``; 1 for the first layer, else ``N`` (the default).
        stride, padding: as in :class:`torch.nn.Conv2d`; padding defaults to ``k // 2``.
        bias: learn a per-group bias.
        averaged: A-ORConv gradient averaging.
    """

    def __init__(
        self,
        in_groups: int,
        out_groups: int,
        kernel_size: int = 3,
        *,
        orientations: int = 4,
        in_orientations: int | None = None,
        stride: int = 1,
        padding: int | None = None,
        bias: bool = True,
        averaged: bool = True,
    ) -> None:
        super().__init__()
        if in_groups < 1 or out_groups < 1:
            raise ValueError(f"ORConv2d: in_groups and out_groups must be >= 1, got {in_groups}, {out_groups}")
        n_in = orientations if in_orientations is None else in_orientations
        self.in_groups, self.out_groups = int(in_groups), int(out_groups)
        self.kernel_size, self.orientations, self.in_orientations = int(kernel_size), int(orientations), int(n_in)
        self.stride = int(stride)
        self.padding = int(kernel_size // 2 if padding is None else padding)
        self.averaged = bool(averaged)
        self.register_buffer("bank_index", filter_bank_index(kernel_size, orientations, n_in), persistent=False)
        self.weight = nn.Parameter(torch.empty(out_groups, in_groups, n_in, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.zeros(out_groups)) if bias else None
        self.reset_parameters()

    bank_index: Tensor

    @property
    def in_channels(self) -> int:
        return self.in_groups * self.in_orientations

    @property
    def out_channels(self) -> int:
        return self.out_groups * self.orientations

    def reset_parameters(self) -> None:
        # fan_in of a (out, in, N_in, k, k) tensor is in·N_in·k·k: the fan-in of every filter of the bank.
        nn.init.kaiming_normal_(self.weight, mode="fan_in", nonlinearity="relu")
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def filter_bank(self) -> Tensor:
        """Returns the rotated bank ``(out·N, in·N_in, k, k)`` built from the shared weight."""
        w = self.weight
        if self.averaged and torch.is_grad_enabled() and w.requires_grad:
            w = _MeanOfCopiesGrad.apply(w, self.orientations)
        o, i, n_in, k, _ = self.weight.shape
        flat = w.reshape(o, i, n_in * k * k)
        bank = flat[:, :, self.bank_index]  # (out, in, N, N_in·k·k)
        bank = bank.reshape(o, i, self.orientations, n_in, k, k).permute(0, 2, 1, 3, 4, 5)
        return bank.reshape(o * self.orientations, i * n_in, k, k)

    def expanded_bias(self) -> Tensor | None:
        """Returns the per-channel bias ``(out·N,)`` (each group's bias repeated over its orientations)."""
        return None if self.bias is None else self.bias.repeat_interleave(self.orientations)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f"ORConv2d expects (B, {self.in_channels}, H, W) = {self.in_groups} groups x {self.in_orientations} "
                f"orientations, got {tuple(x.shape)}"
            )
        return F.conv2d(x, self.filter_bank(), self.expanded_bias(), stride=self.stride, padding=self.padding)

    def to_conv2d(self) -> nn.Conv2d:
        """An ordinary :class:`torch.nn.Conv2d` holding the current bank (same outputs; for export/inference)."""
        k = self.kernel_size
        conv = nn.Conv2d(
            self.in_channels,
            self.out_channels,
            k,
            stride=self.stride,
            padding=self.padding,
            bias=self.bias is not None,
            device=self.weight.device,
            dtype=self.weight.dtype,
        )
        with torch.no_grad():
            conv.weight.copy_(self.filter_bank())
            bias = self.expanded_bias()
            if bias is not None and conv.bias is not None:
                conv.bias.copy_(bias)
        return conv

    def extra_repr(self) -> str:
        return (
            f"{self.in_groups}x{self.in_orientations} -> {self.out_groups}x{self.orientations}, k={self.kernel_size}, "
            f"stride={self.stride}, padding={self.padding}, averaged={self.averaged}, bias={self.bias is not None}"
        )


class ORBatchNorm2d(nn.Module):
    """Batch normalisation with one set of statistics and affine parameters per oriented group.

    ``x (B, G·N, H, W) -> (B, G·N, H, W)``: the ``N`` orientation maps of a group are normalised together (as if
    they were extra spatial positions), so the layer commutes with rotating the input and cycling orientations, in
    training and in eval mode. Parameters: ``2·G`` (a quarter of a ``BatchNorm2d(G·N)`` when ``N = 4``).

    Args:
        groups: ``G``.
        orientations: ``N``.
        eps, momentum: as in :class:`torch.nn.BatchNorm2d`.
    """

    def __init__(self, groups: int, orientations: int, eps: float = 1e-5, momentum: float = 0.1) -> None:
        super().__init__()
        self.groups, self.orientations = int(groups), int(orientations)
        self.bn = nn.BatchNorm2d(groups, eps=eps, momentum=momentum)

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        if c != self.groups * self.orientations:
            raise ValueError(f"ORBatchNorm2d expects {self.groups}x{self.orientations} channels, got {c}")
        y = self.bn(x.reshape(b, self.groups, self.orientations * h, w))
        return y.reshape(b, c, h, w)

    def to_batchnorm2d(self) -> nn.BatchNorm2d:
        """An ordinary ``BatchNorm2d(G·N)`` equal to this layer in eval mode (statistics repeated per orientation)."""
        n, src = self.orientations, self.bn
        bn = nn.BatchNorm2d(
            self.groups * n, eps=src.eps, momentum=src.momentum, device=src.weight.device, dtype=src.weight.dtype
        )
        with torch.no_grad():
            for name in ("weight", "bias", "running_mean", "running_var"):
                getattr(bn, name).copy_(getattr(src, name).repeat_interleave(n))
        return bn.eval()

    def extra_repr(self) -> str:
        return f"groups={self.groups}, orientations={self.orientations}"


def s_oralign(x: Tensor, orientations: int) -> Tensor:
    """S-ORAlign: per sample and per group, cycle the ``N`` orientation maps so the strongest comes first.

    The main orientation of a group is the one whose map has the largest spatial sum (ties: the lowest index, as
    ``argmax``). The shift is a ``gather``, so gradients flow to the selected maps unchanged.

    Args:
        x: (B, G·N, H, W) oriented features.
        orientations: ``N``.

    Returns:
        (B, G·N, H, W) with ``out[:, g·N + j] = x[:, g·N + (main_g + j) mod N]``.
    """
    if x.ndim != 4 or x.shape[1] % orientations != 0:
        raise ValueError(f"s_oralign: x must be (B, G*{orientations}, H, W), got {tuple(x.shape)}")
    b, c, h, w = x.shape
    g = c // orientations
    grouped = x.reshape(b, g, orientations, h, w)
    main = grouped.sum(dim=(3, 4)).argmax(dim=2)  # (B, G)
    shift = torch.arange(orientations, device=x.device)
    index = (main.unsqueeze(-1) + shift) % orientations  # (B, G, N)
    index = index[:, :, :, None, None].expand(b, g, orientations, h, w)
    return grouped.gather(2, index).reshape(b, c, h, w)


class SORAlign(nn.Module):
    """Module form of :func:`s_oralign`: ``(B, G·N, H, W) -> (B, G·N, H, W)``."""

    def __init__(self, orientations: int) -> None:
        super().__init__()
        self.orientations = int(orientations)

    def forward(self, x: Tensor) -> Tensor:
        return s_oralign(x, self.orientations)

    def extra_repr(self) -> str:
        return f"orientations={self.orientations}"


def to_plain_modules(model: nn.Module) -> nn.Module:
    """A deep copy of ``model`` in eval mode with every :class:`ORConv2d` / :class:`ORBatchNorm2d` replaced by the
    ordinary :class:`~torch.nn.Conv2d` / :class:`~torch.nn.BatchNorm2d` it equals at inference.

    Used for ONNX export: the exported graph holds precomputed filter banks (no gather on weights, no custom
    autograd function), and onnxruntime can fuse each convolution with its batch norm.
    """
    plain = copy.deepcopy(model).eval()

    def replace(parent: nn.Module) -> None:
        for name, child in parent.named_children():
            if isinstance(child, ORConv2d):
                setattr(parent, name, child.to_conv2d())
            elif isinstance(child, ORBatchNorm2d):
                setattr(parent, name, child.to_batchnorm2d())
            else:
                replace(child)

    replace(plain)
    return plain
