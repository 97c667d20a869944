"""``cml-params``: parameter counts per part of a network, with the A-ORConv layers set against plain VGG16.

Usage: ``cml-params [--model cml_vgg16_orn] [--num-categories 50] [--num-attributes 1000]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from torch import nn

from cml.data.tables import NUM_CATEGORIES
from cml.models.backbone import VGG16_CONV1_TO_CONV4
from cml.models.network import MODEL_CONFIGS, LandmarkCategoryNet, build_model


def count(module: nn.Module | None) -> int:
    """Number of parameters of ``module`` (0 for ``None``)."""
    return 0 if module is None else sum(p.numel() for p in module.parameters())


def canonical_vgg16_conv1_to_conv4() -> int:
    """Parameters of the original VGG16 conv1_1 … conv4_3 (3×3 weights + biases, no batch norm)."""
    total, c_in = 0, 3
    for item in VGG16_CONV1_TO_CONV4:
        if isinstance(item, tuple):
            c_out = item[1]
            total += c_in * c_out * 9 + c_out
            c_in = c_out
    return total


def parameter_rows(model: LandmarkCategoryNet, plain: LandmarkCategoryNet | None) -> list[tuple[str, int, int | None]]:
    """``(part, parameters, plain-VGG parameters or None)`` rows, conv layers first, then the other parts."""
    rows: list[tuple[str, int, int | None]] = []
    layers = dict(model.backbone.layers.named_children())
    plain_layers = dict(plain.backbone.layers.named_children()) if plain is not None else {}
    for name in model.backbone.conv_layer_names():
        rows.append((f"backbone.{name}", count(layers[name]), count(plain_layers[name]) if plain else None))
    conv_total = sum(r[1] for r in rows)
    plain_total = sum(r[2] or 0 for r in rows) if plain else None
    rows.append(("backbone conv1_1…conv4_3 total", conv_total, plain_total))
    lm = model.landmark_branch
    att = model.attention
    head = model.head
    rows += [
        ("landmark branch", count(lm), None),
        ("attention: U-Net (category attention)", count(att.unet), None),
        ("attention: SE (channel attention)", count(att.se), None),
        ("attention: combining 1×1 conv", count(att.combine), None),
        ("head: conv5_1…conv5_3", count(head.conv5), None),
        ("head: FC 1024", count(head.fc), None),
        ("head: category FC", count(head.category), None),
        ("head: attribute FC", count(head.attributes), None),
        ("total", count(model), count(plain) if plain is not None else None),
    ]
    return rows


def format_table(rows: Sequence[tuple[str, int, int | None]], title: str) -> str:
    """Markdown table of :func:`parameter_rows` with a ratio column."""
    lines = [f"### {title}", "", "| part | parameters | plain VGG16 | ratio |", "|---|---:|---:|---:|"]
    for name, n, ref in rows:
        ref_s = f"{ref:,}" if ref is not None else ""
        ratio = f"{n / ref:.4f}" if ref else ""
        lines.append(f"| {name} | {n:,} | {ref_s} | {ratio} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the parameter table of ``--model`` (default: the paper configuration)."""
    parser = argparse.ArgumentParser(prog="cml-params", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--model", default="cml_vgg16_orn", choices=sorted(MODEL_CONFIGS))
    parser.add_argument("--num-categories", type=int, default=NUM_CATEGORIES)
    parser.add_argument("--num-attributes", type=int, default=1000, help="attribute outputs (DeepFashion: 1000)")
    parser.add_argument("--width-mult", type=float, default=None)
    parser.add_argument("--input-size", type=int, default=None)
    parser.add_argument("--orientations", type=int, default=None)
    args = parser.parse_args(argv)
    model = build_model(
        args.model,
        num_categories=args.num_categories,
        num_attributes=args.num_attributes,
        width_mult=args.width_mult,
        input_size=args.input_size,
        orientations=args.orientations,
    )
    plain = None
    if model.backbone.orientations > 1:  # the plain VGG16 reference at the same widths and input size
        plain = build_model(
            "liu_lu_vgg16",
            num_categories=args.num_categories,
            num_attributes=args.num_attributes,
            width_mult=model.config["width_mult"],
            input_size=model.input_size,
        )
    cfg = model.config
    title = (
        f"{args.model}: width_mult={cfg['width_mult']}, input {cfg['input_size']}, orientations {cfg['orientations']}, "
        f"batch_norm={cfg['batch_norm']}, {cfg['num_categories']} categories, {cfg['num_attributes']} attributes"
    )
    print(format_table(parameter_rows(model, plain), title))
    print()
    canonical = canonical_vgg16_conv1_to_conv4()
    conv_total = sum(count(dict(model.backbone.layers.named_children())[n]) for n in model.backbone.conv_layer_names())
    print(
        f"Original VGG16 conv1_1…conv4_3 (weights + biases, no BN): {canonical:,} parameters; "
        f"this backbone: {conv_total:,} ({conv_total / canonical:.4f}×)."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
