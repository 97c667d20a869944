"""The console entry points, each a thin wrapper over a typed function.

- ``cml-train [overrides...]``: ``@hydra.main`` over :func:`cml.train.train.train` (also under ``torchrun``).
- ``cml-eval checkpoint=... data=...`` (Hydra compose of ``eval.yaml``) -> :func:`cml.train.evaluate.evaluate`;
  ``cml-eval --compare run1 run2 ...`` -> :func:`cml.train.result_tables.compare_runs`.
- ``cml-export --checkpoint ... --out model.onnx`` -> :func:`cml.train.export.export_onnx`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import hydra
from omegaconf import DictConfig

CONFIG_PATH = "pkg://cml.configs"


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="train")
def _train_app(cfg: DictConfig) -> None:
    from cml.train.train import train

    metrics = train(cfg)
    print({k: round(v, 5) for k, v in metrics.items()})


def train_main() -> None:
    """``cml-train [overrides...]`` (also under ``torchrun --nproc_per_node=N``)."""
    _train_app()


def eval_main(argv: Sequence[str] | None = None) -> int:
    """``cml-eval checkpoint=... data=inlab`` or ``cml-eval --compare run1 run2 ...``."""
    from hydra import compose, initialize_config_module

    from cml.train.evaluate import evaluate
    from cml.train.result_tables import compare_runs

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "--compare":
        parser = argparse.ArgumentParser(prog="cml-eval --compare")
        parser.add_argument("runs", nargs="+", help="run folders or metrics.json files")
        parser.add_argument("--names", nargs="+", default=None)
        parser.add_argument("--out", default=None, help="also write the table to this Markdown file")
        args = parser.parse_args(argv[1:])
        table = compare_runs(args.runs, names=args.names)
        print(table)
        if args.out:
            Path(args.out).write_text(table + "\n")
        return 0
    with initialize_config_module(config_module="cml.configs", version_base="1.3"):
        cfg = compose(config_name="eval", overrides=argv)
    try:
        evaluate(cfg)
    except (ValueError, FileNotFoundError) as e:
        print(f"cml-eval: error: {e}", file=sys.stderr)
        return 2
    return 0


def export_main(argv: Sequence[str] | None = None) -> int:
    """``cml-export``: write an ONNX model from a checkpoint, or from fresh weights of ``--model``."""
    from cml.data.tables import NUM_CATEGORIES
    from cml.models.network import MODEL_CONFIGS, build_model
    from cml.train.export import DEFAULT_OPSET, export_onnx, heatmap_sigma_of, load_checkpoint_model

    parser = argparse.ArgumentParser(prog="cml-export", description="Export the landmark + category network to ONNX.")
    parser.add_argument("--checkpoint", type=Path, default=None, help="training checkpoint (dict: model, config)")
    parser.add_argument("--model", default="cml_vgg16_orn", choices=sorted(MODEL_CONFIGS), help="without checkpoint")
    parser.add_argument("--num-categories", type=int, default=NUM_CATEGORIES)
    parser.add_argument("--num-attributes", type=int, default=0)
    parser.add_argument("--width-mult", type=float, default=None)
    parser.add_argument("--input-size", type=int, default=None, help="default: the model's configured size")
    parser.add_argument("--orientations", type=int, default=None)
    parser.add_argument("--out", type=Path, default=Path("model.onnx"))
    parser.add_argument("--opset", type=int, default=DEFAULT_OPSET)
    parser.add_argument("--external-data", action="store_true", help="weights in <out>.data beside the graph")
    args = parser.parse_args(argv)
    extra: dict[str, str] = {}
    if args.checkpoint is not None:
        try:
            model, _ = load_checkpoint_model(args.checkpoint)
        except ValueError as err:
            parser.error(str(err))
        extra["cml.weights_source"] = f"checkpoint:{args.checkpoint.name}"
        sigma = heatmap_sigma_of(args.checkpoint)
        if sigma is not None:
            extra["cml.heatmap_sigma"] = str(sigma)
        source = f"weights from {args.checkpoint}"
    else:
        model = build_model(
            args.model,
            num_categories=args.num_categories,
            num_attributes=args.num_attributes,
            width_mult=args.width_mult,
            input_size=args.input_size,
            orientations=args.orientations,
        ).eval()
        extra["cml.weights_source"] = "freshly initialised (no checkpoint)"
        source = "FRESHLY INITIALISED weights (no --checkpoint given): the outputs are meaningless until trained"
    size = args.input_size or model.input_size
    out = export_onnx(model, args.out, input_size=size, external_data=args.external_data, metadata=extra,
                      opset=args.opset)  # fmt: skip
    where = f"weights in {out.name}.data beside it" if args.external_data else "weights inside the file"
    print(f"wrote {out} ({model.config['name']}, input {size}x{size}, {where}); {source}")
    return 0
