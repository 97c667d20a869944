"""``cml-eval``: evaluate a checkpoint or ONNX file on a configured dataset, or compare finished runs.

Usage::

    cml-eval checkpoint=outputs/demo/run/checkpoints/best.pt data=inlab out_dir=outputs/eval/inlab
    cml-eval onnx=outputs/demo/model.onnx data=synthetic
    cml-eval --compare runs/none runs/R runs/EW runs/R_EW [--names none R EW "R & EW"] [--out table.md]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from hydra import compose, initialize_config_module
from omegaconf import DictConfig, OmegaConf

from cml.data.errors import ProblemReport
from cml.data.schema import Annotation
from cml.models.network import MODEL_CONFIGS, LandmarkCategoryNet
from cml.train.builders import make_dataset, read_all, select_split
from cml.train.evaluate import Forward, make_loader, onnx_forward, predict, torch_forward, write_artifacts
from cml.train.export import load_checkpoint_model
from cml.train.result_tables import compare_runs
from cml.train.train import resolve_device


def load_model(path: str | Path, device: torch.device) -> tuple[LandmarkCategoryNet, dict[str, Any]]:
    """Rebuild the network stored in a cml checkpoint (see :func:`cml.train.export.load_checkpoint_model`)."""
    model, kwargs = load_checkpoint_model(path)
    return model.to(device).eval(), kwargs


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.checkpoint`` or ``cfg.onnx`` on ``cfg.data`` and write the artefacts under ``cfg.out_dir``."""
    if bool(cfg.checkpoint) == bool(cfg.onnx):
        raise ValueError("cml-eval: give exactly one of checkpoint=PATH or onnx=PATH")
    device = resolve_device(cfg.device)
    forward: Forward
    if cfg.checkpoint:
        model, kwargs = load_model(cfg.checkpoint, device)
        input_size = int(kwargs.get("input_size") or MODEL_CONFIGS[kwargs["name"]]["input_size"])
        forward = torch_forward(model, device)
        source = Path(cfg.checkpoint)
    else:
        from cml.robot.perception import OnnxLandmarkDetector

        input_size = OnnxLandmarkDetector(cfg.onnx).input_size
        forward = onnx_forward(cfg.onnx)
        source = Path(cfg.onnx)
    cfg = OmegaConf.merge(cfg, {"model": {"input_size": input_size}})  # type: ignore[assignment]
    report = ProblemReport()
    anns = select_split(read_all(cfg.data, report), cfg.split)
    if not anns:
        raise ValueError(f"cml-eval: no samples in split {cfg.split!r} of {cfg.data.root}")
    ds = make_dataset(cfg, anns, train=False)
    pred = predict(forward, make_loader(ds, int(cfg.batch_size)), ds.codec, report)
    target_sets: list[tuple[int, ...]] | None = None
    if cfg.data.get("cross_dataset"):
        target_sets = [_target_set(ds.annotations[int(i)]) for i in pred.index]
    name = cfg.name or source.stem
    dataset_name = str(cfg.get("dataset_name") or Path(str(cfg.data.root)).name)
    metrics = write_artifacts(
        Path(cfg.out_dir), dataset_name, pred, ds,
        swap_if_better=bool(cfg.data.get("swap_if_better", False)), target_sets=target_sets, model_name=name,
        split=cfg.split, gallery_size=int(cfg.gallery_size), extra={"data_report": report.as_dict(), "source":
        str(source)},
    )  # fmt: skip
    print((Path(cfg.out_dir) / "ne_table.md").read_text())
    if report.problems:
        print(f"data report: {report.summary()}")
    return metrics


def _target_set(ann: Annotation) -> tuple[int, ...]:
    """The DeepFashion categories a prediction may fall in to count right (CTU: the type's mapping)."""
    cats = ann.meta.get("categories")
    if isinstance(cats, tuple | list):
        return tuple(int(c) for c in cats)
    return (ann.category,) if ann.category >= 0 else ()


def main(argv: Sequence[str] | None = None) -> int:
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
