"""The assembled network: shapes, named configurations, parameter budget, training stages, the loss."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from cml.data.tables import NUM_LANDMARKS
from cml.models import LandmarkCategoryLoss, LandmarkCategoryNet, build_model
from cml.models.losses import masked_heatmap_kl, masked_heatmap_mse
from cml.models.orconv import ORConv2d
from cml.models.summary import canonical_vgg16_conv1_to_conv4, count, main, parameter_rows


@pytest.fixture(scope="module")
def small() -> LandmarkCategoryNet:
    torch.manual_seed(0)
    return build_model("small", num_categories=7, num_attributes=5)


def targets(batch: int, size: int, num_attributes: int = 5) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return {
        "heatmaps": torch.rand(batch, NUM_LANDMARKS, size, size, generator=g),
        "visible": (torch.rand(batch, NUM_LANDMARKS, generator=g) > 0.3).float(),
        "category": torch.tensor([0, -1, 3, 6][:batch]),
        "attributes": torch.randint(-1, 2, (batch, num_attributes), generator=g),
    }


def test_outputs_have_the_documented_shapes(small: LandmarkCategoryNet) -> None:
    small.eval()
    with torch.no_grad():
        out = small(torch.randn(2, 3, 128, 128))
    assert out["heatmaps"].shape == (2, NUM_LANDMARKS, 32, 32)  # the CPU network's heatmaps are at stride 4
    assert out["category_logits"].shape == (2, 7)
    assert out["attribute_logits"].shape == (2, 5, 2)
    no_attr = build_model("small", num_categories=7)
    with torch.no_grad():
        assert "attribute_logits" not in no_attr.eval()(torch.randn(1, 3, 128, 128))


def test_named_configurations_and_overrides() -> None:
    small = build_model("small")
    assert small.config["width_mult"] == 0.25 and small.input_size == 128 and small.backbone.orientations == 4
    plain = build_model("liu_lu_vgg16", width_mult=0.25, input_size=64)
    assert not any(isinstance(m, ORConv2d) for m in plain.modules())
    assert build_model("small", input_size=96).input_size == 96
    with pytest.raises(ValueError, match="unknown model 'vgg'"):
        build_model("vgg")
    with pytest.raises(ValueError, match="orientations=1"):
        build_model("liu_lu_vgg16", orientations=4)
    with pytest.raises(ValueError, match="unknown arguments"):
        build_model("small", width=3)


def test_hydra_can_build_it_from_target() -> None:
    from hydra.utils import instantiate

    model = instantiate({"_target_": "cml.models.build_model", "name": "small", "num_categories": 3, "dropout": 0.1})
    assert isinstance(model, LandmarkCategoryNet)
    assert model.head.category.out_features == 3 and model.config["dropout"] == 0.1


def test_bad_inputs_are_named(small: LandmarkCategoryNet) -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        small(torch.zeros(1, 3, 100, 128))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        small(torch.zeros(1, 1, 128, 128))
    with pytest.raises(ValueError, match="float"):
        small(torch.zeros(1, 3, 128, 128, dtype=torch.uint8))


def test_paper_configuration_parameter_budget() -> None:
    paper = build_model("cml_vgg16_orn", num_attributes=1000)
    plain = build_model("liu_lu_vgg16", num_attributes=1000)
    rows = {name: (n, ref) for name, n, ref in parameter_rows(paper, plain)}
    for name in paper.backbone.conv_layer_names():
        n, ref = rows[f"backbone.{name}"]
        assert ref is not None and 4 * n == ref  # each A-ORConv layer (+ its group BN) is exactly a quarter
    assert 0.44e6 < count(paper.landmark_branch) < 0.46e6
    assert 0.54e6 < count(paper.attention.unet) < 0.58e6
    assert count(paper.attention.se) == 512 * 32 + 32 + 32 * 512 + 512
    # conv4_3 features: 28x28x512 at 224
    feats = paper.backbone.eval()(torch.zeros(1, 3, 224, 224))
    assert feats.shape == (1, 512, 28, 28)
    assert canonical_vgg16_conv1_to_conv4() == 7_635_264


def test_cml_params_prints_every_part(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--model", "small"]) == 0
    text = capsys.readouterr().out
    for part in ("backbone.conv1_1", "landmark branch", "U-Net", "SE", "head: FC 1024", "| 0.2500 |"):
        assert part in text


def _grads_by_part(model: LandmarkCategoryNet) -> dict[str, bool]:
    return {
        name: any(p.grad is not None and p.grad.abs().sum() > 0 for p in part.parameters())
        for name, part in model.parts().items()
    }


def test_stage_landmarks_trains_only_backbone_and_landmark_branch() -> None:
    torch.manual_seed(0)
    model = build_model("small", num_categories=7, num_attributes=5).set_stage("landmarks").train()
    nn.init.normal_(model.attention.combine.weight, std=0.1)  # so the head would pass gradients if allowed
    out = model(torch.randn(4, 3, 128, 128))
    LandmarkCategoryLoss()(out, targets(4, 32))["loss"].backward()  # the full loss, on purpose
    assert _grads_by_part(model) == {"backbone": True, "landmark_branch": True, "attention": False, "head": False}
    assert not model.head.training and not model.attention.training  # frozen BN keeps its statistics
    # only the heatmap term reaches trainable weights: the gradient equals that of the heatmap loss alone
    x = torch.randn(4, 3, 128, 128)
    model.zero_grad()
    LandmarkCategoryLoss()(model(x), targets(4, 32))["loss"].backward()
    full = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    model.zero_grad()
    heat_only = LandmarkCategoryLoss(category_weight=0.0, attribute_weight=0.0)
    heat_only(model(x), targets(4, 32))["loss"].backward()
    assert full
    for n, p in model.named_parameters():
        if n in full:
            torch.testing.assert_close(p.grad, full[n], rtol=1e-5, atol=1e-7)


def test_stage_landmarks_ignores_category_loss_for_the_backbone() -> None:
    torch.manual_seed(0)
    model = build_model("small", num_categories=7).set_stage("landmarks").eval()
    x = torch.randn(2, 3, 128, 128)
    loss = model(x)["category_logits"].sum()
    assert not loss.requires_grad  # nothing trainable depends on the category output in this stage


def test_stage_whole_freezes_the_landmark_branch() -> None:
    torch.manual_seed(0)
    model = build_model("small", num_categories=7, num_attributes=5).set_stage("whole").train()
    nn.init.normal_(model.attention.combine.weight, std=0.1)
    before = {k: v.clone() for k, v in model.landmark_branch.state_dict().items()}
    opt = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.1)
    out = model(torch.randn(4, 3, 128, 128))
    LandmarkCategoryLoss()(out, targets(4, 32))["loss"].backward()
    opt.step()
    assert _grads_by_part(model) == {"backbone": True, "landmark_branch": False, "attention": True, "head": True}
    after = model.landmark_branch.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)  # weights and BN running stats unchanged
    assert list(model.landmark_parameters()) and not any(p.requires_grad for p in model.landmark_parameters())
    model.set_stage("all")
    assert all(p.requires_grad for p in model.parameters()) and model.landmark_branch.training
    with pytest.raises(ValueError, match="unknown stage 'heads'"):
        model.set_stage("heads")


def test_loss_terms_match_their_definitions() -> None:
    torch.manual_seed(2)
    b, a = 4, 5
    out = {
        "heatmaps": torch.rand(b, NUM_LANDMARKS, 8, 8),
        "category_logits": torch.randn(b, 7),
        "attribute_logits": torch.randn(b, a, 2),
    }
    t = targets(b, 8, a)
    loss = LandmarkCategoryLoss(
        category_weight=1.0, attribute_weight=20.0, heatmap_weight=10.0, heatmap_loss="gaussian"
    )(out, t)
    # category: mean CE over the labelled samples only (index 1 has -1)
    keep = t["category"] >= 0
    cat = F.cross_entropy(out["category_logits"][keep], t["category"][keep])
    torch.testing.assert_close(loss["category"], cat)
    # attributes: class-weighted mean over labelled attributes
    lab = t["attributes"] >= 0
    logp = out["attribute_logits"].log_softmax(-1)
    y = t["attributes"].clamp_min(0)
    nll = -logp.gather(-1, y[..., None])[..., 0]
    w = torch.where(y == 1, 1.0, 0.1) * lab
    torch.testing.assert_close(loss["attributes"], (w * nll).sum() / w.sum())
    # heatmaps: mean squared error over visible maps only
    sq = ((out["heatmaps"] - t["heatmaps"]) ** 2).mean(dim=(2, 3))
    vis = t["visible"]
    torch.testing.assert_close(loss["heatmaps"], (sq * vis).sum() / vis.sum())
    torch.testing.assert_close(loss["loss"], cat + 20 * loss["attributes"] + 10 * loss["heatmaps"])


def test_spatial_softmax_loss_is_the_kl_from_the_normalised_target() -> None:
    """Default heatmap term: KL(target / its mass || softmax over the map's pixels), visible maps only; zero when
    the logits are the log of the target, and an all-flat prediction is penalised (no cheap all-zero minimum)."""
    torch.manual_seed(3)
    target = torch.rand(2, NUM_LANDMARKS, 6, 6) + 0.01
    vis = torch.ones(2, NUM_LANDMARKS)
    vis[1, 2] = 0
    logits = torch.randn(2, NUM_LANDMARKS, 6, 6)
    t = (target / target.sum(dim=(2, 3), keepdim=True)).flatten(2)
    kl = (t * (t.log() - logits.flatten(2).log_softmax(-1))).sum(-1)
    torch.testing.assert_close(masked_heatmap_kl(logits, target, vis), (kl * vis).sum() / vis.sum())
    assert float(masked_heatmap_kl(target.log() + 5.0, target, vis)) == pytest.approx(0.0, abs=1e-5)
    assert float(masked_heatmap_kl(torch.zeros_like(logits), target, vis)) > 0.05
    out = {"heatmaps": logits, "category_logits": torch.zeros(2, 3)}
    tt = {"heatmaps": target, "visible": vis, "category": torch.tensor([-1, -1])}
    total = LandmarkCategoryLoss(heatmap_weight=2.0)(out, tt)["loss"]
    torch.testing.assert_close(total, 2 * masked_heatmap_kl(logits, target, vis))
    with pytest.raises(ValueError, match="heatmap_loss"):
        LandmarkCategoryLoss(heatmap_loss="focal")


def test_small_network_keeps_a_full_width_landmark_branch() -> None:
    """At a quarter width the branch would end in 4 channels for 8 maps (rank 4): the CPU network keeps it whole."""
    small = build_model("small")
    assert small.config["landmark_width_mult"] == 1.0 and small.config["heatmap_output"] == "spatial_softmax"
    assert small.landmark_branch.to_heatmaps.in_channels >= NUM_LANDMARKS
    quarter = build_model("small", landmark_width_mult=0.25, heatmap_stride=1, landmark_coords=False)
    assert quarter.landmark_branch.to_heatmaps.in_channels == 4
    with torch.no_grad():
        assert quarter.eval()(torch.zeros(1, 3, 128, 128))["heatmaps"].shape == (1, NUM_LANDMARKS, 128, 128)
    assert small.config["heatmap_stride"] == 4 and small.config["landmark_coords"] is True


def test_invisible_landmarks_and_unlabelled_samples_do_not_contribute() -> None:
    pred = torch.zeros(1, NUM_LANDMARKS, 4, 4, requires_grad=True)
    target = torch.ones(1, NUM_LANDMARKS, 4, 4)
    vis = torch.zeros(1, NUM_LANDMARKS)
    assert masked_heatmap_mse(pred, target, vis) == 0
    vis[0, 3] = 1
    assert masked_heatmap_mse(pred, target, vis) == 1.0
    out = {"heatmaps": pred, "category_logits": torch.randn(1, 3, requires_grad=True)}
    t = {"heatmaps": target, "visible": torch.zeros(1, NUM_LANDMARKS), "category": torch.tensor([-1])}
    loss = LandmarkCategoryLoss()(out, t)
    assert loss["loss"] == 0 and loss["category"] == 0 and loss["attributes"] == 0
    loss["loss"].backward()  # still differentiable


def test_loss_rejects_mismatched_targets() -> None:
    out = {"heatmaps": torch.zeros(2, 8, 4, 4), "category_logits": torch.zeros(2, 3)}
    t = {"heatmaps": torch.zeros(2, 8, 8, 8), "visible": torch.ones(2, 8), "category": torch.zeros(2).long()}
    with pytest.raises(ValueError, match="targets\\['heatmaps'\\]"):
        LandmarkCategoryLoss()(out, t)
    t["heatmaps"] = torch.zeros(2, 8, 4, 4)
    t["category"] = torch.zeros(2)
    with pytest.raises(ValueError, match="long"):
        LandmarkCategoryLoss()(out, t)
    with pytest.raises(KeyError, match="visible"):
        LandmarkCategoryLoss()(out, {"heatmaps": t["heatmaps"], "category": t["category"]})


def test_a_few_training_steps_reduce_the_loss_on_a_fixed_batch() -> None:
    torch.manual_seed(0)
    model = build_model("small", num_categories=7, input_size=64, dropout=0.0).train()
    x = torch.randn(4, 3, 64, 64)
    t = targets(4, 16, 0)  # heatmaps at stride 4
    del t["attributes"]
    loss_fn = LandmarkCategoryLoss()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(8):
        loss = loss_fn(model(x), t)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.7 * losses[0]


def test_eight_orientations_build_and_hold_an_eighth_of_the_conv_parameters() -> None:
    oriented = build_model("small", orientations=8, input_size=64, width_mult=0.5)
    plain = build_model("liu_lu_vgg16", input_size=64, width_mult=0.5)
    with torch.no_grad():
        out = oriented.eval()(torch.randn(1, 3, 64, 64))
    assert out["heatmaps"].shape == (1, NUM_LANDMARKS, 16, 16)
    layers, plain_layers = dict(oriented.backbone.layers.named_children()), dict(plain.backbone.layers.named_children())
    for name in oriented.backbone.conv_layer_names():
        assert 8 * count(layers[name]) == count(plain_layers[name])
