"""Loss of the landmark + category network.

``loss = category_weight · CE(category) + attribute_weight · weighted CE(attributes) + heatmap_weight · heatmap term``,
the heatmap term being the visibility-masked KL divergence of the spatial softmax from the normalised Gaussian target
(``heatmap_loss="spatial_softmax"``, the default) or Liu & Lu's masked MSE against peak-1 Gaussians (``"gaussian"``).

Why not MSE by default: with a 3 px Gaussian on a 128 x 128 map more than 99 % of the target is zero, the mean
squared error of an all-zero prediction is only the target's energy (about 0.0017), and a network trained from
scratch settles there (measured: 300 steps on 16 samples left NE 0.42 on those same samples, the loss flat at the
energy; the cross-entropy reached NE 0.002). The cross-entropy's gradient pulls every map's mass towards its landmark
whatever the background.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

IGNORE: int = -1


def masked_heatmap_mse(pred: Tensor, target: Tensor, visible: Tensor) -> Tensor:
    """Mean squared error over the visible landmarks' heatmaps.

    Args:
        pred: (B, K, H, W) predicted heatmaps.
        target: (B, K, H, W) Gaussian targets.
        visible: (B, K) weights (1 visible, 0 not).

    Returns:
        scalar: ``sum_{b,k} visible[b,k] · mean_{h,w} (pred - target)² / max(sum visible, 1)`` (0 when nothing is
        visible, still attached to ``pred`` so ``backward`` works).
    """
    per_map = (pred - target).pow(2).mean(dim=(2, 3))  # (B, K)
    vis = visible.to(per_map.dtype)
    return (per_map * vis).sum() / vis.sum().clamp_min(1.0)


def masked_heatmap_kl(logits: Tensor, target: Tensor, visible: Tensor) -> Tensor:
    """KL divergence from the normalised target to the spatial softmax, over the visible landmarks' maps.

    Args:
        logits: (B, K, H, W) predicted logits (softmax over each map's H·W pixels).
        target: (B, K, H, W) non-negative Gaussian targets (normalised to unit mass here).
        visible: (B, K) weights (1 visible, 0 not).

    Returns:
        scalar: ``sum_{b,k} visible · KL(t_bk || softmax(l_bk)) / max(sum visible, 1)``; 0 for a perfect prediction.
    """
    log_p = logits.flatten(2).log_softmax(dim=-1)
    t = target.flatten(2).clamp_min(0.0)
    t = t / t.sum(dim=-1, keepdim=True).clamp_min(1e-12)
    per_map = (t * (t.clamp_min(1e-12).log() - log_p)).sum(dim=-1)  # (B, K)
    vis = visible.to(per_map.dtype)
    return (per_map * vis).sum() / vis.sum().clamp_min(1.0)


HEATMAP_LOSSES = {"spatial_softmax": masked_heatmap_kl, "gaussian": masked_heatmap_mse}


class LandmarkCategoryLoss(nn.Module):
    """Weighted sum of the category, attribute and heatmap terms.

    Called as ``loss_fn(outputs, targets) -> {"loss", "category", "attributes", "heatmaps"}``: ``"loss"`` is the
    weighted total, the other keys are the unweighted terms (named after the target they compare; a term with no
    labelled element, or with no attribute output/target, is 0).

    Args:
        category_weight: weight of the category cross-entropy (targets -1 are ignored).
        attribute_weight: weight of the attribute cross-entropy (2-way per attribute, targets -1 ignored).
        heatmap_weight: weight of the visibility-masked heatmap term.
        heatmap_loss: ``"spatial_softmax"`` (KL of the spatial softmax, :func:`masked_heatmap_kl`) or
            ``"gaussian"`` (MSE, :func:`masked_heatmap_mse`); must match the model's ``heatmap_output``.
        attribute_class_weights: (negative, positive) class weights of the attribute cross-entropy; the term is the
            class-weighted mean (``sum w_y · ce / sum w_y``) over labelled attributes.

    Targets:
        ``"heatmaps"`` (B, 8, H, W) float, ``"visible"`` (B, 8) float, ``"category"`` (B,) long with -1 = none,
        optional ``"attributes"`` (B, A) long in {0, 1} with -1 = unlabelled.
    """

    def __init__(
        self,
        category_weight: float = 1.0,
        attribute_weight: float = 20.0,
        heatmap_weight: float = 10.0,
        attribute_class_weights: Sequence[float] = (0.1, 1.0),
        heatmap_loss: str = "spatial_softmax",
    ) -> None:
        super().__init__()
        if heatmap_loss not in HEATMAP_LOSSES:
            raise ValueError(f"heatmap_loss must be one of {sorted(HEATMAP_LOSSES)}, got {heatmap_loss!r}")
        self.heatmap_loss = heatmap_loss
        if len(attribute_class_weights) != 2:
            raise ValueError(f"attribute_class_weights must be (negative, positive), got {attribute_class_weights}")
        self.category_weight = float(category_weight)
        self.attribute_weight = float(attribute_weight)
        self.heatmap_weight = float(heatmap_weight)
        self.register_buffer(
            "attribute_class_weights", torch.tensor([float(w) for w in attribute_class_weights]), persistent=False
        )

    attribute_class_weights: Tensor

    def forward(self, outputs: Mapping[str, Tensor], targets: Mapping[str, Tensor]) -> dict[str, Tensor]:
        for key in ("heatmaps", "category_logits"):
            if key not in outputs:
                raise KeyError(f"LandmarkCategoryLoss: outputs lack {key!r} (have {sorted(outputs)})")
        for key in ("heatmaps", "visible", "category"):
            if key not in targets:
                raise KeyError(f"LandmarkCategoryLoss: targets lack {key!r} (have {sorted(targets)})")
        pred_hm, logits = outputs["heatmaps"], outputs["category_logits"]
        hm, vis, cat = targets["heatmaps"], targets["visible"], targets["category"]
        if pred_hm.shape != hm.shape:
            raise ValueError(f"targets['heatmaps'] {tuple(hm.shape)} != outputs['heatmaps'] {tuple(pred_hm.shape)}")
        if vis.shape != pred_hm.shape[:2]:
            raise ValueError(f"targets['visible'] must be {tuple(pred_hm.shape[:2])}, got {tuple(vis.shape)}")
        if cat.shape != logits.shape[:1] or cat.dtype != torch.long:
            raise ValueError(
                f"targets['category'] must be ({logits.shape[0]},) long, got {tuple(cat.shape)} {cat.dtype}"
            )

        heat = HEATMAP_LOSSES[self.heatmap_loss](pred_hm, hm.to(pred_hm.dtype), vis)
        labelled = cat != IGNORE
        if labelled.any():
            category = F.cross_entropy(logits, cat, ignore_index=IGNORE)
        else:
            category = logits.sum() * 0.0
        attributes = self._attribute_term(outputs, targets, logits)
        total = self.category_weight * category + self.attribute_weight * attributes + self.heatmap_weight * heat
        return {"loss": total, "category": category, "attributes": attributes, "heatmaps": heat}

    def _attribute_term(self, outputs: Mapping[str, Tensor], targets: Mapping[str, Tensor], ref: Tensor) -> Tensor:
        logits = outputs.get("attribute_logits")
        attr = targets.get("attributes")
        if logits is None or attr is None:
            return ref.sum() * 0.0
        if logits.ndim != 3 or logits.shape[-1] != 2 or attr.shape != logits.shape[:2]:
            raise ValueError(
                f"attribute_logits must be (B, A, 2) and targets['attributes'] (B, A); got {tuple(logits.shape)} "
                f"and {tuple(attr.shape)}"
            )
        attr = attr.long()
        if not (attr != IGNORE).any():
            return logits.sum() * 0.0
        weights = self.attribute_class_weights.to(logits.dtype)
        return F.cross_entropy(logits.reshape(-1, 2), attr.reshape(-1), weight=weights, ignore_index=IGNORE)
