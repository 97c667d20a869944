"""Defining properties of the oriented convolutions: equivariance, S-ORAlign invariance, averaged gradients."""

from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn

from cml.models.backbone import VGGBackbone
from cml.models.orconv import (
    ORBatchNorm2d,
    ORConv2d,
    SORAlign,
    kernel_rotation_index,
    s_oralign,
    to_plain_modules,
)


def rot_cw(x: Tensor) -> Tensor:
    """Rotate the last two (spatial) dims by 90 degrees clockwise."""
    return torch.rot90(x, k=-1, dims=(-2, -1))


def shift_orientations(y: Tensor, n: int, shift: int) -> Tensor:
    """(B, G·N, H, W) with orientation r moved to r + shift (cyclic)."""
    b, c, h, w = y.shape
    return torch.roll(y.reshape(b, c // n, n, h, w), shifts=shift, dims=2).reshape(b, c, h, w)


def oriented_stack(n: int, batch_norm: bool) -> nn.Sequential:
    """Image -> ARF(3x1 -> 4xN) -> [ORBN] -> ReLU -> ARF -> maxpool -> ARF, in float64 with random BN affine."""
    layers: list[nn.Module] = [ORConv2d(3, 4, 3, orientations=n, in_orientations=1)]
    if batch_norm:
        layers.append(ORBatchNorm2d(4, n))
    layers += [nn.ReLU(), ORConv2d(4, 5, 3, orientations=n), nn.MaxPool2d(2), ORConv2d(5, 3, 3, orientations=n)]
    stack = nn.Sequential(*layers).double()
    torch.manual_seed(3)
    for m in stack.modules():
        if isinstance(m, ORConv2d) and m.bias is not None:
            nn.init.normal_(m.bias)
        if isinstance(m, nn.BatchNorm2d):
            nn.init.normal_(m.weight)
            nn.init.normal_(m.bias)
    return stack


def test_rot90_bank_is_clockwise_like_orn() -> None:
    conv = ORConv2d(1, 1, 3, orientations=4, in_orientations=1, bias=False)
    with torch.no_grad():
        conv.weight.zero_()
        conv.weight[0, 0, 0, 0, 0] = 1.0  # top-left tap
    bank = conv.filter_bank()  # (4, 1, 3, 3)
    # Clockwise: top-left -> top-right -> bottom-right -> bottom-left.
    assert [tuple(torch.nonzero(bank[r, 0])[0].tolist()) for r in range(4)] == [(0, 0), (0, 2), (2, 2), (2, 0)]


def test_bank_cycles_the_input_orientation_axis() -> None:
    conv = ORConv2d(1, 1, 1, orientations=4, bias=False)  # 1x1: spatial rotation is the identity
    with torch.no_grad():
        conv.weight.copy_(torch.arange(4.0).reshape(1, 1, 4, 1, 1))
    bank = conv.filter_bank()[:, :, 0, 0]  # (out·N, in·N_in)
    # bank[r, n] = weight[(n - r) mod 4]
    expected = torch.tensor([[(n - r) % 4 for n in range(4)] for r in range(4)], dtype=torch.float32)
    assert torch.equal(bank, expected)


def test_eight_orientation_ring_steps_compose_to_rot90() -> None:
    idx = kernel_rotation_index(3, 8)
    kernel = torch.arange(9.0)
    one = kernel[idx[1]]
    two = one[idx[1]]
    assert torch.equal(two, torch.rot90(kernel.reshape(3, 3), k=-1).reshape(-1))
    assert torch.equal(kernel[idx[2]], two)
    assert one[4] == kernel[4]  # the centre tap stays
    with pytest.raises(ValueError, match="kernel_size=5"):
        kernel_rotation_index(5, 8)


@pytest.mark.parametrize("n", [4, 8])
@pytest.mark.parametrize("batch_norm", [False, True])
def test_rotating_the_input_rotates_maps_and_shifts_orientations(n: int, batch_norm: bool) -> None:
    stack = oriented_stack(n, batch_norm).train()  # train mode: BN uses batch statistics (shared per group)
    x = torch.randn(2, 3, 16, 16, dtype=torch.float64)
    y = stack(x)
    y_rot = stack(rot_cw(x))
    expected = shift_orientations(rot_cw(y), n, n // 4)
    torch.testing.assert_close(y_rot, expected, rtol=0, atol=1e-10)
    # and it is not trivially so: the orientations differ from each other
    assert (y - shift_orientations(y, n, 1)).abs().max() > 1e-3


def test_backbone_is_equivariant_and_invariant_after_oralign_and_pooling() -> None:
    torch.manual_seed(0)
    raw = VGGBackbone(orientations=4, width_mult=0.125, align=False).double().eval()
    aligned = VGGBackbone(orientations=4, width_mult=0.125, align=True).double().eval()
    aligned.load_state_dict(raw.state_dict())
    for m in raw.modules():  # non-trivial BN statistics, shared with the aligned copy below
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    aligned.load_state_dict(raw.state_dict())
    x = torch.randn(2, 3, 32, 32, dtype=torch.float64)
    torch.testing.assert_close(raw(rot_cw(x)), shift_orientations(rot_cw(raw(x)), 4, 1), rtol=0, atol=1e-10)
    f, f_rot = aligned(x), aligned(rot_cw(x))
    # aligned maps of the rotated image are the rotated aligned maps (no orientation shift left) ...
    torch.testing.assert_close(f_rot, rot_cw(f), rtol=0, atol=1e-10)
    # ... so globally pooled features are rotation invariant, while without alignment they are not
    torch.testing.assert_close(f_rot.mean(dim=(2, 3)), f.mean(dim=(2, 3)), rtol=0, atol=1e-10)
    g, g_rot = raw(x).mean(dim=(2, 3)), raw(rot_cw(x)).mean(dim=(2, 3))
    assert (g - g_rot).abs().max() > 1e-4


def test_s_oralign_puts_the_strongest_orientation_first_and_passes_gradients() -> None:
    x = torch.zeros(1, 8, 2, 2)  # 2 groups x 4 orientations
    x[0, 2] = 5.0  # group 0: orientation 2 strongest
    x[0, 4 + 3] = 1.0  # group 1: orientation 3 strongest
    x[0, 4 + 0] = 0.5
    x.requires_grad_(True)
    y = SORAlign(4)(x)
    assert torch.equal(y[0, :4, 0, 0], torch.tensor([5.0, 0.0, 0.0, 0.0]))
    assert torch.equal(y[0, 4:, 0, 0], torch.tensor([1.0, 0.5, 0.0, 0.0]))
    weights = torch.arange(8.0).reshape(1, 8, 1, 1).expand_as(y)
    (y * weights).sum().backward()
    assert x.grad is not None
    # output channel j of group 0 reads input channel (2 + j) mod 4: its gradient is j
    assert x.grad[0, :4, 0, 0].tolist() == [2.0, 3.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="G\\*4"):
        s_oralign(torch.zeros(1, 6, 2, 2), 4)


@pytest.mark.parametrize("n", [4, 8])
def test_averaged_gradient_is_exactly_the_summed_one_over_n(n: int) -> None:
    torch.manual_seed(1)
    summed = ORConv2d(3, 4, 3, orientations=n, averaged=False).double()
    averaged = ORConv2d(3, 4, 3, orientations=n, averaged=True).double()
    averaged.load_state_dict(summed.state_dict())
    x = torch.randn(2, 3 * n, 8, 8, dtype=torch.float64)
    target = torch.randn(2, 4 * n, 8, 8, dtype=torch.float64)
    for conv in (summed, averaged):
        ((conv(x) - target) ** 2).sum().backward()
    assert summed.weight.grad is not None and averaged.weight.grad is not None
    assert torch.equal(averaged.weight.grad, summed.weight.grad / n)
    # the forward pass is unchanged, and the bias (not shared by copies in the same way) keeps its gradient
    assert torch.equal(averaged(x), summed(x))
    assert averaged.bias is not None and summed.bias is not None
    assert torch.equal(averaged.bias.grad, summed.bias.grad)  # type: ignore[arg-type]


def test_a_orconv_has_a_quarter_of_the_parameters() -> None:
    plain = nn.Conv2d(64, 128, 3)
    oriented = ORConv2d(16, 32, 3, orientations=4)
    assert oriented.out_channels == 128 and oriented.in_channels == 64
    assert 4 * sum(p.numel() for p in oriented.parameters()) == sum(p.numel() for p in plain.parameters())


def test_to_plain_modules_gives_the_same_outputs() -> None:
    stack = oriented_stack(4, batch_norm=True).eval()
    for m in stack.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.5, 2)
    plain = to_plain_modules(stack)
    assert not any(isinstance(m, ORConv2d | ORBatchNorm2d) for m in plain.modules())
    x = torch.randn(2, 3, 16, 16, dtype=torch.float64)
    torch.testing.assert_close(plain(x), stack(x), rtol=0, atol=1e-12)


def test_bad_input_names_the_expected_layout() -> None:
    with pytest.raises(ValueError, match="4 groups x 4 orientations"):
        ORConv2d(4, 2, orientations=4)(torch.zeros(1, 12, 8, 8))
    with pytest.raises(ValueError, match="in_orientations must be 1 or orientations"):
        ORConv2d(4, 2, orientations=4, in_orientations=2)
