"""The assembled landmark + category network and :func:`build_model`.

``image (B, 3, H, W)`` (ImageNet-normalised, ``H`` and ``W`` multiples of 32) →
``{"heatmaps" (B, 8, H/s, W/s), "category_logits" (B, C)[, "attribute_logits" (B, A, 2)]}`` with ``s`` the heatmap
stride (1 for the paper networks, 4 for the CPU-size one).

Data flow: VGG16 conv1–conv4 (A-ORConv + S-ORAlign, or plain) → aligned features ``F`` →
landmark branch → heatmaps; attention branch ``(F, heatmaps) → (1 + A) ⊙ F`` → pool4 → conv5 → pool5 → FC → logits.

Training stages (:meth:`LandmarkCategoryNet.set_stage`)
    ``"all"`` (default): everything trains.
    ``"landmarks"``: backbone + landmark branch train; the attention branch and the head are frozen, and the
    features/heatmaps they read are detached, so *whatever loss the caller uses* only the landmark (heatmap) term
    reaches trainable weights.
    ``"whole"``: the landmark branch is frozen (parameters ``requires_grad=False``, its batch norms kept in eval
    mode); backbone, attention and head train. Gradients still flow *through* the frozen branch into the backbone.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Final, Literal

from torch import Tensor, nn

from cml.data.tables import IMAGE_MEAN, IMAGE_STD, NUM_CATEGORIES, NUM_LANDMARKS
from cml.models.attention import AttentionBranch
from cml.models.backbone import VGGBackbone
from cml.models.heads import CategoryAttributeHead, LandmarkBranch

#: ImageNet statistics the network input is normalised with (the one definition lives in cml.data.tables).
IMAGENET_MEAN: Final[tuple[float, float, float]] = IMAGE_MEAN
IMAGENET_STD: Final[tuple[float, float, float]] = IMAGE_STD
#: Input sides must be multiples of this (five 2×2 pools).
INPUT_MULTIPLE: Final[int] = 32

#: Named configurations for :func:`build_model`.
#: ``small`` is the CPU-size network: the same code at a quarter of the width and a 128 px input (about 1/50 of
#: the paper network's multiply-adds), so that a training step at batch 16 takes well under a second on one core
#: of this machine (measured by ``benchmarks/bench_network.py``).
MODEL_CONFIGS: Final[dict[str, dict[str, Any]]] = {
    "cml_vgg16_orn": {"orientations": 4, "width_mult": 1.0, "input_size": 224},
    "liu_lu_vgg16": {"orientations": 1, "width_mult": 1.0, "input_size": 224},
    "small": {
        "orientations": 4, "width_mult": 0.25, "input_size": 128, "landmark_width_mult": 1.0, "heatmap_stride": 4,
        "landmark_coords": True,
    },
}

#: What the landmark branch's maps are (see :class:`LandmarkCategoryNet`).
HEATMAP_OUTPUTS: Final[tuple[str, ...]] = ("spatial_softmax", "gaussian")

Stage = Literal["all", "landmarks", "whole"]
STAGES: Final[tuple[str, ...]] = ("all", "landmarks", "whole")


class LandmarkCategoryNet(nn.Module):
    """Fashion landmark + category (+ attribute) network.

    Args:
        num_categories: category logits ``C``.
        num_attributes: attribute outputs ``A`` (two-way logits each); 0 disables them.
        width_mult: channel width multiplier of every part.
        input_size: the square input side the FC layer is sized for (a multiple of 32).
        orientations: ``N`` for A-ORConv conv1–conv4 (+ S-ORAlign); 1 = plain VGG16 (Liu & Lu).
        batch_norm: batch norm after the convolutions (see :mod:`cml.models.backbone`).
        averaged: A-ORConv gradient averaging (``False`` = ORConv's summed gradient).
        dropout: dropout before the output FC layers.
        landmark_width_mult: width multiplier of the landmark branch (None: ``width_mult``). At a quarter width
            the branch ends in 4 channels feeding 8 maps, a rank-4 output that cannot place 8 independent peaks;
            the CPU-size network keeps the branch at full width (28 k -> 450 k parameters, still cheap).
        heatmap_output: ``"spatial_softmax"`` (default): each map holds logits of a distribution over its pixels,
            trained by cross-entropy against the normalised Gaussian target and decoded after a spatial softmax
            (:class:`cml.data.codec.HeatmapCodec`); ``"gaussian"``: Liu & Lu's maps regressed onto Gaussians of
            peak 1 by MSE. The attention branch reads peak-1 maps in both cases (``exp(l - max l)`` for logits).
        name: the configuration name (stored in :attr:`config`, written into exported models).
    """

    def __init__(
        self,
        *,
        num_categories: int = NUM_CATEGORIES,
        num_attributes: int = 0,
        width_mult: float = 1.0,
        input_size: int = 224,
        orientations: int = 4,
        batch_norm: bool = True,
        averaged: bool = True,
        dropout: float = 0.5,
        landmark_width_mult: float | None = None,
        heatmap_output: str = "spatial_softmax",
        heatmap_stride: int = 1,
        landmark_coords: bool = False,
        name: str = "custom",
    ) -> None:
        super().__init__()
        if input_size < INPUT_MULTIPLE or input_size % INPUT_MULTIPLE:
            raise ValueError(f"input_size must be a positive multiple of {INPUT_MULTIPLE}, got {input_size}")
        if heatmap_output not in HEATMAP_OUTPUTS:
            raise ValueError(f"heatmap_output must be one of {HEATMAP_OUTPUTS}, got {heatmap_output!r}")
        landmark_width = float(width_mult if landmark_width_mult is None else landmark_width_mult)
        if heatmap_stride not in (1, 2, 4):
            raise ValueError(f"heatmap_stride must be 1, 2 or 4, got {heatmap_stride}")
        self.config: dict[str, Any] = {
            "name": name,
            "num_categories": int(num_categories),
            "num_attributes": int(num_attributes),
            "width_mult": float(width_mult),
            "input_size": int(input_size),
            "orientations": int(orientations),
            "batch_norm": bool(batch_norm),
            "averaged": bool(averaged),
            "dropout": float(dropout),
            "landmark_width_mult": landmark_width,
            "heatmap_output": heatmap_output,
            "heatmap_stride": int(heatmap_stride),
            "landmark_coords": bool(landmark_coords),
        }
        self.heatmap_output = heatmap_output
        self.input_size = int(input_size)
        self.num_landmarks = NUM_LANDMARKS
        self.backbone = VGGBackbone(
            orientations=orientations, width_mult=width_mult, batch_norm=batch_norm, averaged=averaged
        )
        c4 = self.backbone.out_channels
        up_stages = {1: 3, 2: 2, 4: 1}[int(heatmap_stride)]
        self.landmark_branch = LandmarkBranch(
            c4, width_mult=landmark_width, batch_norm=batch_norm, up_stages=up_stages, coords=landmark_coords
        )
        self.attention = AttentionBranch(
            c4, heatmap_stride=self.landmark_branch.upsampling, width_mult=width_mult, batch_norm=batch_norm
        )
        self.head = CategoryAttributeHead(
            c4,
            pool5_size=input_size // INPUT_MULTIPLE,
            num_categories=num_categories,
            num_attributes=num_attributes,
            width_mult=width_mult,
            batch_norm=batch_norm,
            dropout=dropout,
        )
        self.stage: str = "all"
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0.0, 0.01)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        # Start with near-zero heatmaps and a neutral attention (tanh(0) = 0, so F is passed on unchanged).
        nn.init.normal_(self.landmark_branch.to_heatmaps.weight, 0.0, 1e-3)
        nn.init.zeros_(self.attention.combine.weight)
        if self.attention.combine.bias is not None:
            nn.init.zeros_(self.attention.combine.bias)

    # -- parts and stages ------------------------------------------------------------------------------------------
    def parts(self) -> dict[str, nn.Module]:
        """The four trainable parts by name: backbone, landmark_branch, attention, head."""
        return {
            "backbone": self.backbone,
            "landmark_branch": self.landmark_branch,
            "attention": self.attention,
            "head": self.head,
        }

    def landmark_parameters(self) -> Iterator[nn.Parameter]:
        """Parameters of the landmark branch (the part frozen in stage ``"whole"``)."""
        return self.landmark_branch.parameters()

    def set_stage(self, stage: str) -> LandmarkCategoryNet:
        """Select which parts train (see the module docstring); returns ``self``.

        Raises:
            ValueError: for a stage other than ``"all"``, ``"landmarks"``, ``"whole"``.
        """
        if stage not in STAGES:
            raise ValueError(f"set_stage: unknown stage {stage!r}; expected one of {', '.join(STAGES)}")
        frozen = {"all": set(), "landmarks": {"attention", "head"}, "whole": {"landmark_branch"}}[stage]
        for name, part in self.parts().items():
            part.requires_grad_(name not in frozen)
        self.stage = stage
        return self.train(self.training)

    def frozen_parts(self) -> list[str]:
        """Names of the parts whose parameters do not train in the current stage."""
        return [n for n, p in self.parts().items() if not any(q.requires_grad for q in p.parameters())]

    def train(self, mode: bool = True) -> LandmarkCategoryNet:
        """As :meth:`torch.nn.Module.train`, but frozen parts stay in eval mode (their batch norms keep their
        running statistics)."""
        super().train(mode)
        if mode:
            parts = self.parts()
            for name in self.frozen_parts():
                parts[name].eval()
        return self

    # -- forward ---------------------------------------------------------------------------------------------------
    def forward_features(self, x: Tensor) -> dict[str, Tensor]:
        """``x (B, 3, H, W) -> {"features" (B, C4, H/8, W/8) aligned conv4_3, "heatmaps" (B, 8, H/s, W/s)}`` with
        ``s`` the heatmap stride."""
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"LandmarkCategoryNet expects images (B, 3, H, W), got {tuple(x.shape)}")
        if x.shape[-1] % INPUT_MULTIPLE or x.shape[-2] % INPUT_MULTIPLE:
            raise ValueError(f"input height and width must be multiples of {INPUT_MULTIPLE}, got {tuple(x.shape)}")
        if not x.is_floating_point():
            raise ValueError(f"input must be a float tensor normalised by ImageNet mean/std, got {x.dtype}")
        features = self.backbone(x)
        return {"features": features, "heatmaps": self.landmark_branch(features)}

    def forward_head(self, features: Tensor, heatmaps: Tensor) -> dict[str, Tensor]:
        """``(features (B, C4, h, w), heatmaps (B, 8, H, W)) -> {"category_logits" (B, C)[, "attribute_logits"]}``."""
        if self.stage == "landmarks":
            features, heatmaps = features.detach(), heatmaps.detach()
        if self.heatmap_output == "spatial_softmax":  # logits -> peak-1 maps, what the attention branch expects
            heatmaps = (heatmaps - heatmaps.amax(dim=(2, 3), keepdim=True)).exp()
        out: dict[str, Tensor] = self.head(self.attention(features, heatmaps))
        return out

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        feats = self.forward_features(x)
        out = {"heatmaps": feats["heatmaps"]}
        out.update(self.forward_head(feats["features"], feats["heatmaps"]))
        return out


def build_model(
    name: str = "cml_vgg16_orn",
    *,
    num_categories: int = NUM_CATEGORIES,
    num_attributes: int = 0,
    width_mult: float | None = None,
    input_size: int | None = None,
    orientations: int | None = None,
    **kwargs: Any,
) -> LandmarkCategoryNet:
    """Build a named network; Hydra can call it as ``_target_: cml.models.build_model``.

    ``width_mult``, ``input_size`` and ``orientations`` default to the named configuration's values (for the paper
    network ``cml_vgg16_orn``: 1.0, 224, 4; ``small``: 0.25, 128, 4; ``liu_lu_vgg16``: 1.0, 224, 1); a value given
    here overrides it (``small`` also sets ``landmark_width_mult=1.0``, ``heatmap_stride=4``,
    ``landmark_coords=True``). Other keyword arguments go to
    :class:`LandmarkCategoryNet` (``batch_norm``, ``averaged``, ``dropout``, ``landmark_width_mult``,
    ``heatmap_output``).

    Args:
        name: one of :data:`MODEL_CONFIGS`.
        num_categories: category logits.
        num_attributes: attribute outputs (0 = none).
        width_mult, input_size, orientations: overrides of the named configuration.

    Raises:
        ValueError: for an unknown name, an unknown keyword, or orientations other than 1 for ``liu_lu_vgg16``.
    """
    if name not in MODEL_CONFIGS:
        raise ValueError(f"build_model: unknown model {name!r}; known: {', '.join(MODEL_CONFIGS)}")
    allowed = {"batch_norm", "averaged", "dropout", "landmark_width_mult", "heatmap_output", "heatmap_stride",
               "landmark_coords"}  # fmt: skip
    unknown = set(kwargs) - allowed
    if unknown:
        raise ValueError(f"build_model: unknown arguments {sorted(unknown)}; allowed extras: {sorted(allowed)}")
    cfg = dict(MODEL_CONFIGS[name])
    for key, value in (("width_mult", width_mult), ("input_size", input_size), ("orientations", orientations)):
        if value is not None:
            cfg[key] = value
    for key in ("landmark_width_mult", "heatmap_stride", "landmark_coords"):
        if kwargs.get(key) is None:
            kwargs.pop(key, None)  # the named configuration's value, else the constructor's default
        else:
            cfg.pop(key, None)
    if name == "liu_lu_vgg16" and cfg["orientations"] != 1:
        raise ValueError(f"build_model: liu_lu_vgg16 is the plain VGG (orientations=1), got {cfg['orientations']}")
    return LandmarkCategoryNet(
        num_categories=num_categories, num_attributes=num_attributes, name=name, **cfg, **kwargs
    )
