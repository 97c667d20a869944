"""The landmark branch (Liu & Lu) and the category/attribute head.

Layer lists are module-level data; widths scale with the network's width multiplier.
"""

from __future__ import annotations

from typing import Final

import torch
from torch import Tensor, nn

from cml.data.tables import NUM_LANDMARKS
from cml.models.backbone import VGG16_CONV5, ConvBNReLU, scaled_width

#: Landmark branch before upsampling: a 1×1 then 3×3 convolutions, as (kernel, output channels).
LANDMARK_STEM: Final[tuple[tuple[int, int], ...]] = ((1, 64), (3, 64), (3, 64), (3, 128))
#: Three ×2 upsampling stages: a 4×4 stride-2 transposed convolution to the first width, then 3×3 convolutions.
LANDMARK_UP_STAGES: Final[tuple[tuple[int, ...], ...]] = ((64, 64, 64), (32, 32, 32), (16, 16, 16))
#: Width of the fully connected layer shared by the category and attribute outputs.
FC_WIDTH: Final[int] = 1024


def _up2(c_in: int, c_out: int, *, batch_norm: bool) -> nn.Sequential:
    """4×4 stride-2 transposed convolution ``(B, c_in, H, W) -> (B, c_out, 2H, 2W)`` → [BN] → ReLU."""
    layers: list[nn.Module] = [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1, bias=not batch_norm)]
    if batch_norm:
        layers.append(nn.BatchNorm2d(c_out))
    layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class LandmarkBranch(nn.Module):
    """``features (B, C4, H/8, W/8) -> heatmaps (B, 8, H, W)`` (linear output, trained against Gaussian targets).

    1×1 C4→64, 3×3 convs (64, 64, 128), then three stages of a 4×4 stride-2 transposed convolution
    (128→64→32→16) each followed by two 3×3 convolutions, and a 1×1 to the 8 heatmaps. ≈0.45 M parameters at
    ``width_mult=1`` (printed by ``cml-params``).

    Args:
        in_channels: ``C4``.
        width_mult: scales every width (rounded to a multiple of 4, at least 4).
        batch_norm: batch norm after each hidden convolution.
        num_landmarks: heatmaps out.
        up_stages: how many of the three ×2 stages to build (3: heatmaps at the input resolution, as Liu & Lu;
            1: at a quarter of it, ``H/4 x W/4``, the resolution most keypoint networks regress).
        coords: append two channels holding each cell's normalised ``(x, y)`` in [-1, 1] to the features
            (CoordConv): convolutions alone know absolute position only through the zero padding, and a landmark's
            layout prior (the left collar is up and to the left) is about absolute position.
    """

    def __init__(
        self,
        in_channels: int,
        *,
        width_mult: float = 1.0,
        batch_norm: bool = True,
        num_landmarks: int = NUM_LANDMARKS,
        up_stages: int = len(LANDMARK_UP_STAGES),
        coords: bool = False,
    ) -> None:
        super().__init__()
        self.coords = bool(coords)
        if not 0 <= up_stages <= len(LANDMARK_UP_STAGES):
            raise ValueError(f"up_stages must be in [0, {len(LANDMARK_UP_STAGES)}], got {up_stages}")
        layers: list[nn.Module] = []
        c = in_channels + (2 if self.coords else 0)
        for kernel, width in LANDMARK_STEM:
            w = scaled_width(width, width_mult, 4)
            layers.append(ConvBNReLU(c, w, kernel, batch_norm=batch_norm))
            c = w
        for widths in LANDMARK_UP_STAGES[:up_stages]:
            w = scaled_width(widths[0], width_mult, 4)
            layers.append(_up2(c, w, batch_norm=batch_norm))
            c = w
            for width in widths[1:]:
                w = scaled_width(width, width_mult, 4)
                layers.append(ConvBNReLU(c, w, 3, batch_norm=batch_norm))
                c = w
        self.body = nn.Sequential(*layers)
        self.to_heatmaps = nn.Conv2d(c, num_landmarks, 1)
        self.upsampling = 2**up_stages

    def forward(self, features: Tensor) -> Tensor:
        if self.coords:
            b, _, h, w = features.shape
            ys = torch.linspace(-1.0, 1.0, h, dtype=features.dtype, device=features.device)
            xs = torch.linspace(-1.0, 1.0, w, dtype=features.dtype, device=features.device)
            grid = torch.stack([xs[None, :].expand(h, w), ys[:, None].expand(h, w)])  # (2, h, w): x, y
            features = torch.cat([features, grid[None].expand(b, 2, h, w)], dim=1)
        out: Tensor = self.to_heatmaps(self.body(features))
        return out


class CategoryAttributeHead(nn.Module):
    """``attended conv4 features (B, C4, h, w) -> {"category_logits" (B, C), "attribute_logits" (B, A, 2)}``.

    pool4 → conv5_1…conv5_3 (ordinary 3×3) → pool5 → flatten → FC (1024·width_mult) → ReLU → dropout →
    category FC, and (when ``num_attributes > 0``) attribute FC to ``A × 2`` two-way logits.

    Args:
        in_channels: ``C4``.
        pool5_size: side of the pool5 grid at the configured input size (``input_size / 32``); an input of another
            size is average-pooled to this grid before the FC layer.
        num_categories: ``C``.
        num_attributes: ``A`` (0 = no attribute output).
        width_mult: scales conv5 and the FC width.
        batch_norm: batch norm in conv5.
        dropout: dropout probability before the output layers.
    """

    def __init__(
        self,
        in_channels: int,
        *,
        pool5_size: int,
        num_categories: int,
        num_attributes: int = 0,
        width_mult: float = 1.0,
        batch_norm: bool = True,
        dropout: float = 0.5,
    ) -> None:
        super().__init__()
        if num_categories < 1:
            raise ValueError(f"num_categories must be >= 1, got {num_categories}")
        if num_attributes < 0:
            raise ValueError(f"num_attributes must be >= 0, got {num_attributes}")
        layers: list[nn.Module] = [nn.MaxPool2d(2, 2)]  # pool4
        c = in_channels
        for _, width in VGG16_CONV5:
            w = scaled_width(width, width_mult, 8)
            layers.append(ConvBNReLU(c, w, 3, batch_norm=batch_norm))
            c = w
        layers.append(nn.MaxPool2d(2, 2))  # pool5
        self.conv5 = nn.Sequential(*layers)
        self.pool5_size = int(pool5_size)
        fc = scaled_width(FC_WIDTH, width_mult, 8)
        self.fc = nn.Sequential(nn.Linear(c * self.pool5_size**2, fc), nn.ReLU(inplace=True), nn.Dropout(dropout))
        self.category = nn.Linear(fc, num_categories)
        self.num_attributes = int(num_attributes)
        self.attributes = nn.Linear(fc, 2 * num_attributes) if num_attributes > 0 else None

    def forward(self, features: Tensor) -> dict[str, Tensor]:
        x = self.conv5(features)
        if x.shape[-2:] != (self.pool5_size, self.pool5_size):
            x = nn.functional.adaptive_avg_pool2d(x, self.pool5_size)
        hidden = self.fc(x.flatten(1))
        out = {"category_logits": self.category(hidden)}
        if self.attributes is not None:
            out["attribute_logits"] = self.attributes(hidden).reshape(-1, self.num_attributes, 2)
        return out
