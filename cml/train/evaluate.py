"""Evaluation: ``evaluate(cfg)`` behind ``cml-eval``, prediction over a loader, scores, and the artefacts it writes.

``evaluate(cfg)`` loads a checkpoint (or an ONNX file), predicts over the configured split and writes
``metrics.json``, ``ne_table.md``, ``confusion.png`` and ``gallery.png`` under ``cfg.out_dir``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torch.utils.data import DataLoader

from cml import metrics as M
from cml.data.codec import HeatmapCodec
from cml.data.dataset import LandmarkDataset, collate_skip, item_image, record_problems
from cml.data.errors import DataError, ProblemReport
from cml.data.preprocess import Preprocess, apply_affine, crop_affine, flip_batch, merge_flip
from cml.data.schema import Annotation
from cml.data.tables import CATEGORY_NAMES, FLIP_INDICES, IMAGE_MEAN, IMAGE_STD, NO_CATEGORY
from cml.errors import UserError
from cml.models.network import LandmarkCategoryNet
from cml.paths import shipped_model
from cml.train.builders import dataset_label, make_dataset, read_all, resolve_device, select_split
from cml.train.config_checks import check_eval_config
from cml.train.export import contract_of, load_checkpoint_model
from cml.train.figures import overlay_gallery, plot_confusion_matrix
from cml.train.metrics_file import build_metrics, write_metrics_json
from cml.train.result_tables import accuracy_table_markdown, ne_table_markdown

if TYPE_CHECKING:
    from cml.robot.perception import OnnxLandmarkDetector

Forward = Callable[[torch.Tensor], dict[str, np.ndarray]]


@dataclass
class Predictions:
    """Network outputs over a dataset, in the network's input pixels.

    Attributes:
        landmarks (N, 8, 2) predicted; true (N, 8, 2); visible (N, 8); confidence (N, 8); uncertainty (N, 8) px²;
        logits (N, C); category (N,) true, -1 = none; index (N,) dataset indices; input_size (w, h).
    """

    landmarks: np.ndarray
    true: np.ndarray
    visible: np.ndarray
    confidence: np.ndarray
    uncertainty: np.ndarray
    logits: np.ndarray
    category: np.ndarray
    index: np.ndarray
    input_size: tuple[int, int]


def torch_forward(model: nn.Module, device: torch.device, flip_test: bool = False) -> Forward:
    """A forward function over a torch model (eval mode, no grad) returning numpy outputs; with ``flip_test`` the
    outputs are averaged with those of the mirrored images (:func:`cml.data.preprocess.merge_flip`, as the robot
    runner does for a model exported with the flip test)."""

    def once(images: torch.Tensor) -> dict[str, np.ndarray]:
        with torch.no_grad():
            out = model(images.to(device))
        return {k: v.float().cpu().numpy() for k, v in out.items()}

    def run(images: torch.Tensor) -> dict[str, np.ndarray]:
        model.eval()
        out = once(images)
        if not flip_test:
            return out
        mirrored = once(torch.from_numpy(flip_batch(images.cpu().numpy())))
        return merge_flip(out, mirrored, str(getattr(model, "config", {}).get("heatmap_output", "gaussian")))

    return run


_PARTS = ("lm", "true", "vis", "conf", "unc", "logits", "cat", "idx")


def _gather(parts: dict[str, list[np.ndarray]], input_size: tuple[int, int]) -> Predictions:
    """Concatenate per-batch (or per-image) arrays into :class:`Predictions`."""
    if not parts["lm"]:
        raise UserError("no sample could be evaluated (every sample was skipped or the set is empty)")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return Predictions(
        landmarks=cat["lm"], true=cat["true"], visible=cat["vis"], confidence=cat["conf"], uncertainty=cat["unc"],
        logits=cat["logits"], category=cat["cat"].astype(np.int64), index=cat["idx"], input_size=input_size,
    )  # fmt: skip


def predict(
    forward: Forward, loader: DataLoader, codec: HeatmapCodec, report: ProblemReport | None = None
) -> Predictions:
    """Run ``forward`` over every batch and decode the heatmaps with ``codec``."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in _PARTS}
    for batch in loader:
        if report is not None:
            record_problems(batch, report)
        if "image" not in batch:
            continue
        out = forward(batch["image"])
        dec = codec.decode(out["heatmaps"])
        parts["lm"].append(dec.positions)
        parts["conf"].append(dec.confidence)
        parts["unc"].append(dec.uncertainty)
        parts["logits"].append(out["category_logits"])
        parts["true"].append(batch["landmarks"].numpy())
        parts["vis"].append(batch["visible"].numpy())
        parts["cat"].append(batch["category"].numpy())
        parts["idx"].append(np.asarray(batch["index"]))
    return _gather(parts, codec.input_size)


def predict_detector(
    detector: OnnxLandmarkDetector, ds: LandmarkDataset, report: ProblemReport | None = None
) -> Predictions:
    """Score an exported model as the robot runs it: :meth:`OnnxLandmarkDetector.detect` on each raw image and its
    bbox, the predictions mapped into the dataset's crop frame (the same contract) so NE is comparable with
    :func:`predict` on the same dataset."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in _PARTS}
    for i in range(len(ds)):
        try:
            _, true, visible, _, sample = ds.prepare(i, report)
        except DataError as err:
            if ds.on_error == "raise":
                raise
            if report is not None:
                where, _, problem = str(err).partition(": ")
                report.error(where, problem)
            continue
        det = detector.detect(sample.image, sample.bbox)
        affine = crop_affine(sample.bbox, ds.input_size, ds.bbox_enlarge)
        lin = affine[:, :2]
        cov = lin[None] @ det.covariance.astype(np.float64) @ lin.T[None]
        parts["lm"].append(apply_affine(affine, det.landmarks).astype(np.float32)[None])
        parts["conf"].append(det.confidence[None])
        parts["unc"].append(np.linalg.eigvalsh(cov)[:, -1].astype(np.float32)[None])
        parts["logits"].append(np.log(np.maximum(det.category_probs, 1e-30)).astype(np.float32)[None])
        parts["true"].append(true[None])
        parts["vis"].append(visible.astype(np.float32)[None])
        parts["cat"].append(np.array([sample.category]))
        parts["idx"].append(np.array([i]))
    return _gather(parts, ds.input_size)


def score(
    pred: Predictions,
    *,
    swap_if_better: bool = False,
    target_sets: Sequence[tuple[int, ...]] | None = None,
) -> tuple[M.NEResult, dict[int, float] | None, M.CrossTopkResult | None]:
    """NE (optionally with the left/right swap-if-better rule), top-k, and cross-dataset top-k."""
    ne = M.normalized_error(pred.landmarks, pred.true, pred.visible, pred.input_size, swap_if_better=swap_if_better)
    topk = None
    if np.any(pred.category != NO_CATEGORY):
        topk = M.topk_accuracy(pred.logits, pred.category, ks=(1, 3, 5))
    cross = None
    if target_sets is not None:
        cross = M.cross_dataset_topk(pred.logits, list(target_sets), ks=(1, 3, 5))
    return ne, topk, cross


def write_artifacts(
    out_dir: Path,
    dataset_name: str,
    pred: Predictions,
    dataset: LandmarkDataset,
    *,
    swap_if_better: bool,
    target_sets: Sequence[tuple[int, ...]] | None = None,
    model_name: str = "",
    split: str | None = None,
    gallery_size: int = 12,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``metrics.json``, ``predictions.npz`` (per-sample landmarks, truth and visibility), ``ne_table.md``,
    ``confusion.png`` and ``gallery.png`` under ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    ne, topk, cross = score(pred, swap_if_better=swap_if_better, target_sets=target_sets)
    metrics = build_metrics(
        dataset_name, ne=ne, swap_if_better=swap_if_better, topk=topk, cross_topk=cross, split=split,
        model=model_name, num_samples=int(len(pred.index)), extra=extra,
    )  # fmt: skip
    write_metrics_json(out_dir / "metrics.json", metrics)
    # what `cml-eval --paired` compares two models on, sample by sample
    np.savez_compressed(out_dir / "predictions.npz", landmarks=pred.landmarks, true=pred.true, visible=pred.visible,
                        index=pred.index, input_size=np.asarray(pred.input_size),
                        swap_if_better=np.asarray(swap_if_better))  # fmt: skip
    table = ne_table_markdown({model_name or "model": ne}, title=f"Normalized error on {dataset_name}")
    if topk is not None:
        table += "\n\n" + accuracy_table_markdown({model_name or "model": topk}, title="Category accuracy")
    (out_dir / "ne_table.md").write_text(table + "\n")
    valid = pred.category != NO_CATEGORY
    if valid.any():
        cm = M.confusion_matrix(pred.logits[valid].argmax(1), pred.category[valid], len(CATEGORY_NAMES))
        plot_confusion_matrix(cm, list(CATEGORY_NAMES), out_dir / "confusion.png")
    n = min(gallery_size, len(pred.index))
    images = [denormalize(item_image(dataset, int(i))) for i in pred.index[:n]]
    lms = pred.landmarks[:n]
    if swap_if_better:  # draw the order that was scored
        lms = np.where(ne.swapped[:n, None, None], lms[:, list(FLIP_INDICES)], lms)
    overlay_gallery(images, lms, pred.true[:n], pred.visible[:n], out_dir / "gallery.png")
    return metrics


def denormalize(image: torch.Tensor) -> np.ndarray:
    """(3, H, W) normalised tensor -> (H, W, 3) uint8 RGB."""
    arr = image.numpy().transpose(1, 2, 0) * np.array(IMAGE_STD) + np.array(IMAGE_MEAN)
    return np.clip(arr * 255 + 0.5, 0, 255).astype(np.uint8)


def make_loader(dataset: LandmarkDataset, batch_size: int, num_workers: int = 0) -> DataLoader:
    return DataLoader(
        dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers, collate_fn=collate_skip,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip


def load_model(path: str | Path, device: torch.device) -> tuple[LandmarkCategoryNet, dict[str, Any]]:
    """Rebuild the network stored in a cml checkpoint (see :func:`cml.train.export.load_checkpoint_model`)."""
    model, kwargs = load_checkpoint_model(path)
    return model.to(device).eval(), kwargs


def evaluate(cfg: DictConfig) -> dict[str, Any]:
    """Evaluate ``cfg.checkpoint`` or ``cfg.onnx`` on ``cfg.data`` and write the artefacts under the output folder.

    The folder is ``cfg.out_dir``, by default ``outputs/eval/<dataset>[-<split>]/<model>`` (:func:`default_out_dir`).

    Raises:
        UserError: for a bad config value or file, a split with no usable sample, or (after the artefacts are
            written) when more than ``cfg.max_skipped`` of the split could not be evaluated.
    """
    if not cfg.get("checkpoint") and not cfg.get("onnx") and shipped_model().is_file():
        print(f"cml-eval: no checkpoint or onnx given: evaluating the shipped model {shipped_model()}")
        cfg = OmegaConf.merge(cfg, {"checkpoint": str(shipped_model())})  # type: ignore[assignment]
    check_eval_config(cfg)
    device = resolve_device(cfg.device)
    scorer, contract, source = _load_forward(cfg, device)
    # the model's own contract (crop, heatmap size, sigma and type), whatever the data config says
    stride = contract.input_size // int(contract.heatmap_size or contract.input_size)
    base = OmegaConf.merge(cfg)  # a copy: the caller's config stays as it was
    OmegaConf.set_struct(base, False)  # the model group of eval.yaml need not list every model key
    cfg = OmegaConf.merge(base, {  # type: ignore[assignment]
        "model": {"input_size": contract.input_size, "heatmap_output": contract.heatmap_output,
                  "heatmap_stride": stride},
        "data": {"sigma": contract.heatmap_sigma * stride, "bbox_enlarge": contract.bbox_enlarge,
                 "heatmap_size": None},  # data.sigma in input pixels
    })  # fmt: skip
    report = ProblemReport()
    anns = select_split(read_all(cfg.data, report), cfg.split)
    if not anns:
        raise UserError(_no_samples(cfg, report))
    ds = make_dataset(cfg, anns, train=False)
    try:
        pred = scorer(ds, report)
    except UserError as err:
        raise UserError(f"{_no_samples(cfg, report)} ({err})") from err
    target_sets: list[tuple[int, ...]] | None = None
    if cfg.data.get("cross_dataset"):
        target_sets = [_target_set(ds.annotations[int(i)]) for i in pred.index]
    out_dir = Path(cfg.out_dir) if cfg.out_dir else default_out_dir(cfg, source)
    metrics = write_artifacts(
        out_dir, dataset_label(cfg), pred, ds,
        swap_if_better=bool(cfg.data.get("swap_if_better", False)), target_sets=target_sets,
        model_name=cfg.name or source.stem, split=cfg.split, gallery_size=int(cfg.gallery_size),
        extra={"data_report": report.as_dict(), "source": str(source), "samples_in_split": len(anns)},
    )  # fmt: skip
    print((out_dir / "ne_table.md").read_text())
    evaluated = len(pred.index)
    print(f"evaluated {evaluated} of {len(anns)} samples; metrics.json, ne_table.md and gallery.png in {out_dir}")
    if report.problems:
        print(f"data report: {report.summary()}")
    skipped = len(anns) - evaluated
    if skipped > float(cfg.max_skipped) * len(anns):
        raise UserError(
            f"only {evaluated} of {len(anns)} samples in split {cfg.split!r} of {cfg.data.root} could be evaluated "
            f"({skipped} skipped, more than max_skipped={cfg.max_skipped}); the results in {out_dir} cover only "
            f"those. First problems:\n{report.summary(max_lines=5)}"
        )
    return metrics


Scorer = Callable[[LandmarkDataset, ProblemReport], Predictions]


def _load_forward(cfg: DictConfig, device: torch.device) -> tuple[Scorer, Preprocess, Path]:
    """How to predict with ``cfg.checkpoint`` (batched tensors) or ``cfg.onnx`` (the robot runner's ``detect`` on
    raw images), its preprocessing contract, and its file."""
    if cfg.checkpoint:
        model, _ = load_model(cfg.checkpoint, device)
        flip = cfg.get("flip_test")
        contract = contract_of(cfg.checkpoint, model, None if flip is None else bool(flip))
        forward = torch_forward(model, device, contract.flip_test)

        def run_torch(ds: LandmarkDataset, report: ProblemReport) -> Predictions:
            return predict(forward, make_loader(ds, int(cfg.batch_size)), ds.codec, report)

        return run_torch, contract, Path(cfg.checkpoint)
    from cml.robot.perception import OnnxLandmarkDetector

    try:
        flip = cfg.get("flip_test")
        detector = OnnxLandmarkDetector(cfg.onnx, flip_test=None if flip is None else bool(flip))
    except ValueError as err:
        raise UserError(str(err)) from err
    except Exception as err:  # onnxruntime's own errors (protobuf parsing, ...) have no common base class
        detail = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise UserError(f"{cfg.onnx}: not a readable ONNX model ({detail[:200]})") from err
    def run_detector(ds: LandmarkDataset, report: ProblemReport) -> Predictions:
        return predict_detector(detector, ds, report)

    return run_detector, detector.contract, Path(cfg.onnx)


def _no_samples(cfg: DictConfig, report: ProblemReport) -> str:
    where = f"split {cfg.split!r} of {cfg.data.root}" if cfg.split is not None else str(cfg.data.root)
    if not report.errors:
        return f"no samples in {where}"
    return f"no usable samples in {where}: {report.summary(max_lines=5)}"


def default_out_dir(cfg: DictConfig, source: Path) -> Path:
    """``outputs/eval/<dataset>[-<split>]/<model>``: one folder per evaluated set and model.

    ``<model>`` is ``cfg.name``, else the file's stem after its run folder (``runs/R/checkpoints/best.pt`` ->
    ``R-best``, ``outputs/demo/model.onnx`` -> ``demo-model``).
    """
    data = dataset_label(cfg) + (f"-{cfg.split}" if cfg.split is not None else "")
    return Path("outputs") / "eval" / _safe(data) / _safe(str(cfg.name) if cfg.name else _model_label(source))


def _model_label(source: Path) -> str:
    folder = source.resolve().parent
    if folder.name == "checkpoints":
        folder = folder.parent
    return f"{folder.name}-{source.stem}" if folder.name else source.stem


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.&" else "_" for c in name).strip("._") or "unnamed"


def _target_set(ann: Annotation) -> tuple[int, ...]:
    """The DeepFashion categories a prediction may fall in to count right (CTU: the type's mapping)."""
    cats = ann.meta.get("categories")
    if isinstance(cats, tuple | list):
        return tuple(int(c) for c in cats)
    return (ann.category,) if ann.category >= 0 else ()
