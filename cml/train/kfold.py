"""K-fold fine-tuning on a user's few labelled images (``cml-eval-kfold``).

A user with a few dozen labelled images of their own robot scene fine-tunes a synthetic-trained checkpoint on them
(``cml-train experiment=inlab_finetune``). How well that generalises to new images of the scene is measured here:
the images are split into ``kfold.k`` folds by file name; each fold's model is fine-tuned from
``init_checkpoint`` with that fold left out (``data.exclude``) and scored on it alone, and the held-out predictions
of all folds are pooled into one NE / top-k table. Beside it, on the same images and the same crops:

* the starting checkpoint without fine-tuning (what the synthetic model does on the scene), and
* the mean shape: per fold, the mean landmark layout (in the crop frame) of the *other* folds' images, the floor a
  landmark network has to beat on a scene whose garments all hang alike.

Writes ``kfold_table.md``, ``metrics.json`` (per fold and pooled) and one training folder per fold under
``out_dir``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf

from cml.data.tables import LANDMARK_NAMES
from cml.errors import USER_ERROR_EXIT, UserError
from cml.markdown import markdown_table
from cml.train.builders import make_dataset, read_all, resolve_device
from cml.train.checkpoint import weights_fingerprint
from cml.train.evaluate import Predictions, load_model, make_loader, predict, score, torch_forward
from cml.train.train import train


def fold_names(names: list[str], k: int, seed: int) -> list[list[str]]:
    """Split image file names into ``k`` folds of near-equal size (a seeded shuffle of the sorted names)."""
    if k < 2 or k > len(names):
        raise UserError(f"kfold.k={k} must be between 2 and the number of images ({len(names)})")
    order = sorted(names)
    np.random.default_rng(seed).shuffle(order)
    return [sorted(order[i::k]) for i in range(k)]


def _pool(parts: list[Predictions]) -> Predictions:
    cat = {f: np.concatenate([getattr(p, f) for p in parts]) for f in
           ("landmarks", "true", "visible", "confidence", "uncertainty", "logits", "category", "index")}  # fmt: skip
    return Predictions(**cat, input_size=parts[0].input_size)


def _mean_shape(train_pred: Predictions, held_out: Predictions) -> Predictions:
    """``held_out`` with every prediction replaced by the training images' mean layout (visible landmarks only)."""
    vis = train_pred.visible > 0
    sums = np.where(vis[..., None], train_pred.true, 0.0).sum(axis=0)
    counts = np.maximum(vis.sum(axis=0), 1)[:, None]
    mean = (sums / counts).astype(np.float32)
    return Predictions(
        landmarks=np.broadcast_to(mean, held_out.true.shape).copy(), true=held_out.true, visible=held_out.visible,
        confidence=held_out.confidence, uncertainty=held_out.uncertainty,
        logits=np.zeros_like(held_out.logits), category=held_out.category, index=held_out.index,
        input_size=held_out.input_size,
    )  # fmt: skip


def _scores(pred: Predictions, swap: bool) -> dict[str, Any]:
    ne, topk, _ = score(pred, swap_if_better=swap)
    return {
        "ne_avg": float(ne.average),
        "ne_per_landmark": {n: float(v) for n, v in zip(LANDMARK_NAMES, ne.per_landmark, strict=True)},
        "top1": None if topk is None else float(topk[1]),
        "top3": None if topk is None else float(topk[3]),
        "n": int(len(pred.index)),
    }


def kfold(cfg: DictConfig) -> dict[str, Any]:
    """Fine-tune ``cfg.init_checkpoint`` k times, each without one fold, and score the held-out folds.

    Returns the ``metrics.json`` content: pooled scores of the fine-tuned folds, the starting checkpoint and the
    mean shape, plus per-fold scores and image names.

    Raises:
        UserError: without ``init_checkpoint``, or for ``kfold.k`` outside ``[2, number of images]``.
    """
    if not cfg.get("init_checkpoint"):
        raise UserError("cml-eval-kfold needs init_checkpoint=<synthetic-trained checkpoint .pt> to fine-tune from")
    out = Path(str(cfg.out_dir)).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(cfg.device)
    swap = bool(cfg.data.get("swap_if_better", False))
    annotations = read_all(cfg.data)
    folds = fold_names([a.image_path.name for a in annotations], int(cfg.kfold.k), int(cfg.kfold.seed))
    start_model, _ = load_model(str(cfg.init_checkpoint), device)
    flip = bool(cfg.get("flip_test", False))  # as the folds' own validation and cml-eval score them
    tuned: list[Predictions] = []
    start: list[Predictions] = []
    floor: list[Predictions] = []
    per_fold: list[dict[str, Any]] = []
    for i, held in enumerate(folds):
        fold_cfg = OmegaConf.merge(cfg, {
            "out_dir": str(out / f"fold_{i}"),
            "data": {"exclude": held, "include": None, "train_split": None, "val_split": None},
        })  # fmt: skip
        result = train(fold_cfg)  # type: ignore[arg-type]
        held_ds = make_dataset(cfg, [a for a in annotations if a.image_path.name in set(held)], train=False)
        train_ds = make_dataset(cfg, [a for a in annotations if a.image_path.name not in set(held)], train=False)
        best = out / f"fold_{i}" / "checkpoints" / "best.pt"
        model, _ = load_model(best, device)
        loader = make_loader(held_ds, int(cfg.train.batch_size))
        tuned.append(predict(torch_forward(model, device, flip), loader, held_ds.codec))
        start.append(predict(torch_forward(start_model, device, flip), loader, held_ds.codec))
        train_pred = predict(torch_forward(start_model, device, flip), make_loader(train_ds, 16), train_ds.codec)
        floor.append(_mean_shape(train_pred, start[-1]))
        per_fold.append({"images": held, "steps": int(result.get("global_step", 0)), **_scores(tuned[-1], swap)})
        print(f"fold {i + 1}/{len(folds)}: {len(held)} held-out images, NE {per_fold[-1]['ne_avg']:.4f}")
    rows = {
        "fine-tuned (k-fold)": _scores(_pool(tuned), swap),
        "synthetic only": _scores(_pool(start), swap),
        "mean shape of the other folds": {**_scores(_pool(floor), swap), "top1": None, "top3": None},  # no classifier
    }
    metrics = {"k": len(folds), "seed": int(cfg.kfold.seed), "init_checkpoint": str(cfg.init_checkpoint),
               "init_weights_sha256": weights_fingerprint(start_model), "rows": rows, "folds": per_fold}  # fmt: skip
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    table = kfold_table(metrics)
    (out / "kfold_table.md").write_text(table)
    print(table)
    return metrics


def kfold_table(metrics: dict[str, Any]) -> str:
    """The NE per landmark (and top-k) table of :func:`kfold`'s metrics."""
    header = ["model", "n", *LANDMARK_NAMES, "NE Avg.", "top-1", "top-3"]
    body = []
    for name, r in metrics["rows"].items():
        no_classifier = name.startswith("mean shape")  # it predicts no category
        top = ["–" if r[k] is None or no_classifier else f"{r[k]:.3f}" for k in ("top1", "top3")]
        body.append([name, str(r["n"]), *(f"{r['ne_per_landmark'][n]:.4f}" for n in LANDMARK_NAMES),
                     f"{r['ne_avg']:.4f}", *top])  # fmt: skip
    title = f"{metrics['k']}-fold cross-validation (each fold fine-tuned without the images it is scored on)"
    return markdown_table(header, body, title=title)


@hydra.main(version_base="1.3", config_path="pkg://cml.configs", config_name="train")
def _app(cfg: DictConfig) -> None:
    try:
        kfold(cfg)
    except UserError as err:
        print(f"cml-eval-kfold: error: {err}", file=sys.stderr)
        raise SystemExit(USER_ERROR_EXIT) from None


def main() -> None:
    """``cml-eval-kfold experiment=inlab_finetune init_checkpoint=... [kfold.k=5] [out_dir=...]``."""
    _app()
