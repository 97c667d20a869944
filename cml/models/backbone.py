"""VGG16 feature extractor up to conv4_3: A-ORConv (paper) or plain convolutions (Liu & Lu baseline).

The layer lists are module-level data. ``conv1_1 … conv4_3`` keep the usual VGG16 channel widths; in the oriented
variant a width ``c`` is ``c / N`` groups of ``N`` orientation maps, so each A-ORConv holds a quarter of the plain
layer's parameters at ``N = 4``. S-ORAlign follows conv4_3's ReLU (28×28×512 at a 224 input). ``conv5`` is ordinary
and lives in :mod:`cml.models.heads` (it follows the attention branch and pool4).

Normalisation: every convolution is followed by batch norm (per oriented group in the A-ORConv layers, see
:class:`~cml.models.orconv.ORBatchNorm2d`). The paper's VGG16 had none because it started from ImageNet weights; we
cannot download any and train from scratch on small datasets, where a 13-convolution stack without normalisation
trains poorly. ``batch_norm=False`` gives the original layout (convolutions with biases, no BN).
"""

from __future__ import annotations

from typing import Final

from torch import Tensor, nn

from cml.models.orconv import ORBatchNorm2d, ORConv2d, SORAlign

#: VGG16 conv1_1 … conv4_3 as (name, output channels); "M" is a 2×2 max pool.
VGG16_CONV1_TO_CONV4: Final[tuple[tuple[str, int] | str, ...]] = (
    ("conv1_1", 64), ("conv1_2", 64), "M",
    ("conv2_1", 128), ("conv2_2", 128), "M",
    ("conv3_1", 256), ("conv3_2", 256), ("conv3_3", 256), "M",
    ("conv4_1", 512), ("conv4_2", 512), ("conv4_3", 512),
)  # fmt: skip
#: conv5 block (ordinary convolutions), used by the category head after pool4.
VGG16_CONV5: Final[tuple[tuple[str, int], ...]] = (("conv5_1", 512), ("conv5_2", 512), ("conv5_3", 512))
#: Spatial stride of the conv4_3 features.
CONV4_STRIDE: Final[int] = 8


def scaled_width(channels: int, width_mult: float, divisor: int) -> int:
    """``channels · width_mult`` rounded to a multiple of ``divisor`` (at least ``divisor``)."""
    if width_mult <= 0:
        raise ValueError(f"width_mult must be > 0, got {width_mult}")
    return max(divisor, int(round(channels * width_mult / divisor)) * divisor)


class ConvBNReLU(nn.Sequential):
    """``Conv2d(k, padding k//2) → [BatchNorm2d] → ReLU``: ``(B, c_in, H, W) -> (B, c_out, H, W)``."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int = 3, *, batch_norm: bool = True) -> None:
        layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, kernel_size, padding=kernel_size // 2, bias=not batch_norm)]
        if batch_norm:
            layers.append(nn.BatchNorm2d(c_out))
        layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class ORConvBNReLU(nn.Sequential):
    """``A-ORConv → [ORBatchNorm2d] → ReLU``: ``(B, in·N_in, H, W) -> (B, out·N, H, W)``."""

    def __init__(
        self,
        in_groups: int,
        out_groups: int,
        *,
        orientations: int,
        in_orientations: int,
        batch_norm: bool = True,
        averaged: bool = True,
    ) -> None:
        layers: list[nn.Module] = [
            ORConv2d(
                in_groups,
                out_groups,
                3,
                orientations=orientations,
                in_orientations=in_orientations,
                bias=not batch_norm,
                averaged=averaged,
            )
        ]
        if batch_norm:
            layers.append(ORBatchNorm2d(out_groups, orientations))
        layers.append(nn.ReLU(inplace=True))
        super().__init__(*layers)


class VGGBackbone(nn.Module):
    """conv1_1 … conv4_3 (+ S-ORAlign when oriented): ``image (B, 3, H, W) -> features (B, C4, H/8, W/8)``.

    Args:
        orientations: ``N``; 1 gives the plain VGG16 (Liu & Lu baseline, no alignment).
        width_mult: multiplies every channel width (rounded to a multiple of ``N``, and of 8 for the plain variant).
        batch_norm: batch norm after each convolution (see the module docstring).
        averaged: A-ORConv gradient averaging (``False``: original ORConv's summed gradient).
        align: apply S-ORAlign after conv4_3's ReLU (oriented variant only).
    """

    def __init__(
        self,
        *,
        orientations: int = 4,
        width_mult: float = 1.0,
        batch_norm: bool = True,
        averaged: bool = True,
        align: bool = True,
    ) -> None:
        super().__init__()
        if orientations < 1:
            raise ValueError(f"orientations must be >= 1, got {orientations}")
        self.orientations = int(orientations)
        oriented = self.orientations > 1
        divisor = self.orientations if oriented else 8
        layers: dict[str, nn.Module] = {}
        c_in, n_in = 3, 1
        n_pool = 0
        for item in VGG16_CONV1_TO_CONV4:
            if item == "M":
                n_pool += 1
                layers[f"pool{n_pool}"] = nn.MaxPool2d(2, 2)
                continue
            assert isinstance(item, tuple)
            name, width = item
            c_out = scaled_width(width, width_mult, divisor)
            if oriented:
                layers[name] = ORConvBNReLU(
                    c_in // n_in,
                    c_out // self.orientations,
                    orientations=self.orientations,
                    in_orientations=n_in,
                    batch_norm=batch_norm,
                    averaged=averaged,
                )
                n_in = self.orientations
            else:
                layers[name] = ConvBNReLU(c_in, c_out, batch_norm=batch_norm)
            c_in = c_out
        if oriented and align:
            layers["oralign"] = SORAlign(self.orientations)
        self.layers = nn.Sequential()
        for name, module in layers.items():
            self.layers.add_module(name, module)
        self.out_channels = c_in
        self.stride = CONV4_STRIDE

    def conv_layer_names(self) -> list[str]:
        """Names of conv1_1 … conv4_3 in order."""
        return [item[0] for item in VGG16_CONV1_TO_CONV4 if isinstance(item, tuple)]

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"VGGBackbone expects images (B, 3, H, W), got {tuple(x.shape)}")
        out: Tensor = self.layers(x)
        return out
