"""Landmark-driven attention: landmark attention, a small U-Net (category attention), squeeze-and-excitation.

``A = tanh(conv1×1((U-Net(F) + landmark attention) ⊙ SE(F)))`` and ``F ← (1 + A) ⊙ F``.
"""

from __future__ import annotations

from typing import Final

import torch
from torch import Tensor, nn

from cml.models.backbone import scaled_width

#: U-Net widths: the 1×1 entry width, then the outputs of the two 4×4 stride-2 down convolutions.
UNET_WIDTHS: Final[tuple[int, int, int]] = (32, 64, 128)
#: Squeeze-and-excitation reduction ratio.
SE_REDUCTION: Final[int] = 16


def _conv_bn_relu(c_in: int, c_out: int, kernel: int, stride: int, padding: int, batch_norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=padding, bias=not batch_norm)]
    if batch_norm:
        layers.append(nn.BatchNorm2d(c_out))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def _deconv_bn_relu(c_in: int, c_out: int, batch_norm: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=not batch_norm)]
    if batch_norm:
        layers.append(nn.BatchNorm2d(c_out))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class CategoryUNet(nn.Module):
    """Category attention: ``F (B, C, h, w) -> (B, C, h, w)``, ``h`` and ``w`` multiples of 4.

    1×1 C→32; two 4×4 stride-2 convolutions down (32→64→128); a 3×3 128→128 at the bottom; mirrored up with 4×4
    stride-2 transposed convolutions (128→64, then 64+64 skip → 32); a 1×1 from 32+32 skip back to C (linear).

    Args:
        channels: ``C``.
        width_mult: scales the inner widths (multiples of 4, at least 4).
        batch_norm: batch norm after each hidden convolution.
    """

    def __init__(self, channels: int, *, width_mult: float = 1.0, batch_norm: bool = True) -> None:
        super().__init__()
        w0, w1, w2 = (scaled_width(w, width_mult, 4) for w in UNET_WIDTHS)
        self.enter = _conv_bn_relu(channels, w0, 1, 1, 0, batch_norm)
        self.down1 = _conv_bn_relu(w0, w1, 4, 2, 1, batch_norm)
        self.down2 = _conv_bn_relu(w1, w2, 4, 2, 1, batch_norm)
        self.bottom = _conv_bn_relu(w2, w2, 3, 1, 1, batch_norm)
        self.up2 = _deconv_bn_relu(w2, w1, batch_norm)
        self.up1 = _deconv_bn_relu(2 * w1, w0, batch_norm)
        self.leave = nn.Conv2d(2 * w0, channels, 1)

    def forward(self, x: Tensor) -> Tensor:
        if x.shape[-1] % 4 or x.shape[-2] % 4:
            raise ValueError(f"CategoryUNet needs a feature size divisible by 4, got {tuple(x.shape[-2:])}")
        e = self.enter(x)
        d1 = self.down1(e)
        d2 = self.bottom(self.down2(d1))
        u1 = self.up2(d2)
        u0 = self.up1(torch.cat([u1, d1], dim=1))
        out: Tensor = self.leave(torch.cat([u0, e], dim=1))
        return out


class SqueezeExcitation(nn.Module):
    """Channel attention ``F (B, C, h, w) -> weights (B, C, 1, 1)`` in (0, 1): pool → FC C/r → ReLU → FC C → sigmoid.

    Args:
        channels: ``C``.
        reduction: ``r`` (16).
    """

    def __init__(self, channels: int, reduction: int = SE_REDUCTION) -> None:
        super().__init__()
        hidden = max(1, channels // reduction)
        self.fc1 = nn.Conv2d(channels, hidden, 1)
        self.fc2 = nn.Conv2d(hidden, channels, 1)

    def forward(self, x: Tensor) -> Tensor:
        s = x.mean(dim=(2, 3), keepdim=True)
        return torch.sigmoid(self.fc2(torch.relu(self.fc1(s))))


def landmark_attention(heatmaps: Tensor, stride: int) -> Tensor:
    """Max over the landmark heatmaps, resized to the feature grid.

    Args:
        heatmaps: (B, K, H, W) at input resolution.
        stride: ``H / h`` of the feature grid ``(h, w)`` (8 for conv4 features); a Python constant so that the
            exported graph has a static pooling kernel.

    Returns:
        (B, 1, H/stride, W/stride): area (mean) resize of ``max_k heatmaps[:, k]`` (what ``cv2.INTER_AREA`` gives
        for an integer ratio).
    """
    peak = heatmaps.amax(dim=1, keepdim=True)
    return nn.functional.avg_pool2d(peak, kernel_size=stride, stride=stride)


class AttentionBranch(nn.Module):
    """``(F (B, C, h, w), heatmaps (B, K, H, W)) -> (1 + A) ⊙ F`` with
    ``A = tanh(conv1×1((U-Net(F) + landmark attention) ⊙ SE(F)))``.

    Args:
        channels: ``C``.
        heatmap_stride: input-resolution heatmaps per feature cell (8 for conv4 features).
        width_mult: scales the U-Net widths.
        batch_norm: batch norm inside the U-Net.
    """

    def __init__(
        self, channels: int, *, heatmap_stride: int = 8, width_mult: float = 1.0, batch_norm: bool = True
    ) -> None:
        super().__init__()
        self.heatmap_stride = int(heatmap_stride)
        self.unet = CategoryUNet(channels, width_mult=width_mult, batch_norm=batch_norm)
        self.se = SqueezeExcitation(channels)
        self.combine = nn.Conv2d(channels, channels, 1)

    def forward(self, features: Tensor, heatmaps: Tensor) -> Tensor:
        lm = landmark_attention(heatmaps, self.heatmap_stride)
        if lm.shape[-2:] != features.shape[-2:]:
            raise ValueError(
                f"heatmaps {tuple(heatmaps.shape[-2:])} are not {self.heatmap_stride}x the features "
                f"{tuple(features.shape[-2:])}"
            )
        a = torch.tanh(self.combine((self.unet(features) + lm) * self.se(features)))
        return (1.0 + a) * features
