"""The main job (``make demo``): synthetic garments → augment → train → evaluate → export ONNX → REPORT.md.

Every number in the report comes from this run:

1. ``cml-synth`` renders the embedded default data set (``--mode``: the realistic lab and floor scenes by default,
   the scenes the shipped model is trained for; or geometric folds of the simulator's garments; no download).
2. A contact sheet shows the augmentation (rotation + elastic warp) with the landmarks carried through.
3. Loader-only and training-step throughput are measured for the CPU-size network (and the paper network).
4. The CPU-size network trains for a bounded wall time (its configured stages: landmarks, then all).
5. The best checkpoint is evaluated on the held-out synthetic test split and on the shared real samples
   (In-Lab, CTU) when ``../shared/datasets`` is present.
6. The model is exported to ONNX and onnxruntime's outputs are compared with PyTorch's.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from omegaconf import OmegaConf

from cml.data.dataset import LandmarkDataset, collate_skip
from cml.data.readers import read_dataset
from cml.data.tables import LANDMARK_SHORT
from cml.data.transforms import build_augment
from cml.paths import shared_data_root, shipped_model

DEMO_GARMENTS = ("tee", "long_sleeve", "tank", "shorts", "trousers", "skirt")


def _log(msg: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _compose(name: str, overrides: list[str]) -> Any:
    from hydra import compose, initialize_config_module

    with initialize_config_module(config_module="cml.configs", version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


def make_data(out: Path, count: int, size: tuple[int, int], workers: int, mode: str) -> Path:
    """Render the synthetic set with ``cml-synth`` in a child process (resumable: a rerun renders nothing new).

    The renderer's EGL context stays out of the training process: CUDA-side libraries that torch imports later
    (triton) crash in a process that holds a Mesa EGL context.
    """
    root = out / "data" / ("synthetic" if mode == "geometric" else f"synthetic_{mode}")
    cmd = [sys.executable, "-m", "cml.robot.sim.synth", str(root), "--count", str(count), "--seed", "0", "--mode",
           mode, "--workers", str(workers), "--size", str(size[0]), str(size[1]), "--garments",
           *DEMO_GARMENTS]  # fmt: skip
    t = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    if done.returncode != 0:
        raise RuntimeError(f"cml-synth failed ({done.returncode}):\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}")
    summary = json.loads((root / "manifest.json").read_text())
    _log(f"synthetic data: {summary.get('generated_now', '?')} new of {count} in {time.perf_counter() - t:.1f}s")
    return root


def augmentation_sheet(root: Path, path: Path, input_size: int, aug_cfg: dict[str, Any]) -> None:
    """Rows: 6 samples; columns: the crop, then 4 augmented draws, landmarks drawn in their colours."""
    from cml.train.figures import LANDMARK_COLORS_RGB

    anns = read_dataset(root, format="inlab", split="train")[:6]
    aug = build_augment(rotation=aug_cfg.get("rotation"), elastic=aug_cfg.get("elastic"),
                        photometric=aug_cfg.get("photometric"), seed=0)  # fmt: skip
    plain = LandmarkDataset(anns, input_size=(input_size, input_size), bbox_enlarge=1.1)
    augmented = LandmarkDataset(anns, input_size=(input_size, input_size), bbox_enlarge=1.1, augment=aug, seed=0,
                                bbox_jitter=float(aug_cfg.get("bbox_jitter") or 0.0))  # fmt: skip
    rows = []
    for i in range(len(anns)):
        tiles = []
        for epoch in range(-1, 4):
            ds = plain if epoch < 0 else augmented
            ds.set_epoch(max(epoch, 0))
            img, lms, vis, _, _ = ds.prepare(i)
            img = np.ascontiguousarray(img)
            for k, (x, y) in enumerate(lms):
                if vis[k]:
                    colour = tuple(int(c) for c in LANDMARK_COLORS_RGB[k])
                    cv2.circle(img, (round(float(x)), round(float(y))), 3, colour, -1, cv2.LINE_AA)
            tiles.append(cv2.copyMakeBorder(img, 2, 2, 2, 2, cv2.BORDER_CONSTANT, value=(255, 255, 255)))
        rows.append(np.hstack(tiles))
    sheet = np.vstack(rows)
    cv2.imwrite(str(path), sheet[:, :, ::-1])


def measure_throughput(cfg: Any, root: Path, paper: bool, batches: int) -> dict[str, float]:
    from hydra.utils import instantiate

    from cml.train.builders import build_model, make_dataset
    from cml.train.throughput import loader_throughput, train_step_throughput

    anns = read_dataset(root, format="inlab", split="train")
    ds = make_dataset(cfg, anns, train=True)
    bs = int(cfg.train.batch_size)
    workers = int(cfg.train.num_workers)
    loader = torch.utils.data.DataLoader(ds, batch_size=bs, shuffle=True, num_workers=workers,
                                         collate_fn=collate_skip)  # fmt: skip
    out = {"loader_img_s": loader_throughput(loader, batches), "loader_workers": float(workers)}
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=bs, collate_fn=collate_skip)))
    model = build_model(cfg).set_stage("all")
    loss_fn = instantiate(cfg.loss)
    out["train_small_img_s"] = train_step_throughput(model, loss_fn, batch, steps=3)
    out["batch_size"] = float(bs)
    if paper:
        pcfg = _compose("train", ["model=cml_vgg16_orn", f"data.root={root}", "out_dir=/tmp/unused"])
        pds = make_dataset(pcfg, anns[:8], train=False)
        pbatch = next(iter(torch.utils.data.DataLoader(pds, batch_size=4, collate_fn=collate_skip)))
        pmodel = build_model(pcfg).set_stage("all")
        out["train_paper_img_s"] = train_step_throughput(pmodel, loss_fn, pbatch, steps=2)
        out["paper_batch_size"] = 4.0
    return out


def _landmarks_of(ds: LandmarkDataset) -> tuple[np.ndarray, np.ndarray]:
    pairs = [ds.prepare(i)[1:3] for i in range(len(ds))]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def mean_shape_baseline(train_ds: LandmarkDataset, eval_cfgs: dict[str, Any]) -> dict[str, Any]:
    """NE of predicting, for every image, the mean training position of each landmark (a floor to beat)."""
    from cml.metrics import normalized_error
    from cml.train.builders import make_dataset, read_all, select_split

    lms, vis = _landmarks_of(train_ds)
    centre = np.array(train_ds.input_size, np.float32) / 2
    mean = np.stack([lms[vis[:, k] > 0, k].mean(0) if (vis[:, k] > 0).any() else centre for k in range(8)])
    out = {}
    for name, ecfg in eval_cfgs.items():
        ds = make_dataset(ecfg, select_split(read_all(ecfg.data), ecfg.split), train=False)
        true, v = _landmarks_of(ds)
        pred = np.broadcast_to(mean, true.shape).copy()
        out[name] = normalized_error(pred, true, v, ds.input_size,
                                     swap_if_better=bool(ecfg.data.get("swap_if_better", False)))  # fmt: skip
    return out


def onnx_parity(model: torch.nn.Module, onnx_path: Path, ds: LandmarkDataset) -> dict[str, float]:
    from cml.robot.perception import OnnxLandmarkDetector

    det = OnnxLandmarkDetector(onnx_path)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate_skip)))
    model.eval()
    with torch.no_grad():
        ref = {k: v.numpy() for k, v in model(batch["image"]).items()}
    got = det.run(batch["image"].numpy())
    dec_ref, dec_got = ds.codec.decode(ref["heatmaps"]), ds.codec.decode(got["heatmaps"])
    return {
        "max_abs_heatmaps": float(np.abs(ref["heatmaps"] - got["heatmaps"]).max()),
        "max_abs_logits": float(np.abs(ref["category_logits"] - got["category_logits"]).max()),
        "max_landmark_shift_px": float(np.abs(dec_ref.positions - dec_got.positions).max()),
        "same_category": float(np.array_equal(ref["category_logits"].argmax(1), got["category_logits"].argmax(1))),
    }


def run(args: argparse.Namespace) -> Path:
    from cml.train.builders import make_dataset, read_all, select_split
    from cml.train.evaluate import evaluate, load_model
    from cml.train.export import export_onnx
    from cml.train.figures import plot_loss_curves
    from cml.train.metrics_file import read_metrics_json
    from cml.train.train import train

    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    t = time.perf_counter()
    root = make_data(out, args.count, tuple(args.size), args.workers, args.mode)
    timings["synthetic data"] = time.perf_counter() - t

    overrides = ["experiment=demo", f"data.root={root}", f"out_dir={out / 'train'}",
                 f"train.max_time_s={args.train_seconds}", *args.override]  # fmt: skip
    cfg = _compose("train", overrides)
    aug_cfg: dict[str, Any] = OmegaConf.to_container(cfg.augment, resolve=True)  # type: ignore[assignment]
    augmentation_sheet(root, out / "augmentation.png", int(cfg.model.input_size), aug_cfg)

    t = time.perf_counter()
    thr = measure_throughput(cfg, root, paper=not args.quick, batches=4 if args.quick else 12)
    timings["throughput probes"] = time.perf_counter() - t
    _log(f"throughput: {thr}")

    t = time.perf_counter()
    result = train(cfg)
    timings["training"] = time.perf_counter() - t
    _log(f"training: {result}")
    history = json.loads((out / "train" / "history.json").read_text())
    train_samples = int(result["global_step"]) * int(cfg.train.batch_size)

    best = out / "train" / "checkpoints" / "best.pt"
    if not best.exists():
        best = out / "train" / "checkpoints" / "last.pt"
    shared = shared_data_root()
    evals: dict[str, Path] = {}
    t = time.perf_counter()
    sets = [("synthetic", ["data=synthetic", f"data.root={root}", "split=test"])]
    if (shared / "inlab-dev" / "info.csv").is_file():
        sets.append(("inlab", ["data=inlab", f"data.root={shared / 'inlab-dev'}"]))
    else:
        _log(f"In-Lab samples not found under {shared}: skipped")
    if (shared / "ctu-samples").is_dir():
        sets.append(("ctu", ["data=ctu", f"data.root={shared / 'ctu-samples'}", "split=null"]))
    eval_cfgs = {}
    for name, ov in sets:
        ecfg = _compose("eval", [f"checkpoint={best}", f"out_dir={out / 'eval' / name}", "name=demo", *ov,
                                 f"+dataset_name={name}", f"model.input_size={cfg.model.input_size}"])  # fmt: skip
        evaluate(ecfg)
        evals[name] = out / "eval" / name
        eval_cfgs[name] = ecfg
    # the shipped CPU model on the same sets: what a trained model does, beside what this run's minutes give
    if shipped_model().is_file():
        for name, ov in sets:
            ecfg = _compose("eval", [f"checkpoint={shipped_model()}", f"out_dir={out / 'eval_shipped' / name}",
                                     "name=shipped", *ov, f"+dataset_name={name}"])  # fmt: skip
            evaluate(ecfg)
            evals[f"{name}, shipped model"] = out / "eval_shipped" / name
    else:
        _log(f"shipped model {shipped_model()} not found: its rows are skipped")
    train_ds = make_dataset(cfg, select_split(read_all(cfg.data), cfg.data.train_split), train=False)
    baseline = mean_shape_baseline(train_ds, eval_cfgs)
    timings["evaluation"] = time.perf_counter() - t

    t = time.perf_counter()
    model, kwargs = load_model(best, torch.device("cpu"))
    test_ds = make_dataset(cfg, select_split(read_all(cfg.data), cfg.data.test_split), train=False)
    onnx_path = export_onnx(model, out / "model.onnx", input_size=int(kwargs["input_size"]),
                            preprocess=test_ds.preprocess)  # fmt: skip
    parity = onnx_parity(model, onnx_path, test_ds)
    timings["ONNX export + parity"] = time.perf_counter() - t
    _log(f"ONNX parity: {parity}")

    # plots
    curves = {k: [tuple(p) for p in v] for k, v in history.items() if k == "train_loss" and v}
    if curves:
        plot_loss_curves(curves, out / "loss.png", title="training loss (total, per step)")
    val_curves = {k: [tuple(p) for p in v] for k, v in history.items() if k.startswith("val_") and v}
    if val_curves:
        plot_loss_curves(val_curves, out / "val_curves.png", title="validation per epoch (NE avg, top-1)")
    metrics = {name: read_metrics_json(d / "metrics.json") for name, d in evals.items()}
    ne_rows = {name: m["ne"]["per_landmark"] + [m["ne"]["average"]] for name, m in metrics.items() if m.get("ne")}
    _plot_ne(ne_rows, out / "ne_per_landmark.png")
    timings["total"] = time.perf_counter() - t_start
    report = _report(
        out, root, cfg, result, thr, parity, metrics, evals, timings, train_samples, history, args, baseline
    )
    (out / "REPORT.md").write_text(report)
    _log(f"wrote {out / 'REPORT.md'}")
    return out / "REPORT.md"


def _plot_ne(rows: dict[str, list[float | None]], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    labels = [*LANDMARK_SHORT, "Avg."]
    width = 0.8 / max(1, len(rows))
    for j, (name, vals) in enumerate(rows.items()):
        xs = np.arange(len(labels)) + j * width
        ax.bar(xs, [np.nan if v is None else v for v in vals], width=width, label=name)
    ax.set_xticks(np.arange(len(labels)) + width * (len(rows) - 1) / 2, labels)
    ax.set_ylabel("normalized error")
    ax.legend()
    fig.tight_layout()
    fig.savefig(str(path))


def _share_words(train_cfg: Any) -> str:
    """How the run's config divides the wall-time cap among its stages, in words ("" when it does not)."""
    shares = train_cfg.get("stage_time_share")
    if not shares:
        return ""
    total = sum(float(shares[s]) for s in train_cfg.stages)
    parts = ", ".join(f"{s} {100 * float(shares[s]) / total:.0f} %" for s in train_cfg.stages)
    return f" shared among the stages ({parts}; time a stage leaves unused goes to the next)"


def _augment_words(aug: Any) -> str:
    """The augmentation config in words, every number read from it."""
    parts = []
    if aug.get("rotation"):
        r = aug.rotation
        parts.append(f"rotation ±{r.limit_deg:g}° (p {r.p:g})")
    if aug.get("elastic"):
        e = aug.elastic
        ref = e.get("reference_size_px")
        parts.append(f"elastic warp (nS {e.get('n_samples', 3)}, α {e.alpha:g} applied "
                     f"{'twice, as published' if e.get('alpha_scaling', 'published') == 'published' else 'once'}, "
                     f"σ {e.sigma:g}{f' at {ref:g} px' if ref else ''}, p {e.p:g})")  # fmt: skip
    if aug.get("photometric"):
        parts.append("photometric " + ", ".join(f"{k} p {v:g}" for k, v in aug.photometric.items()))
    if aug.get("bbox_jitter"):
        parts.append(f"bbox jitter ±{100 * aug.bbox_jitter:g} % per side")
    return "; ".join(parts) or "none"


def _data_words(root: Path) -> str:
    """The rendered set as its ``manifest.json`` describes it (mode, counts per state, camera, garment and split)."""
    m = json.loads((root / "manifest.json").read_text())
    counts = m.get("counts", {})

    def listing(key: str) -> str:
        return ", ".join(f"{k} {v}" for k, v in sorted(counts.get(key, {}).items()))

    return (f"{m['count']} synthetic garments rendered by `cml-synth --mode {m['mode']}` (seed {m['seed']}; "
            f"{m['width_px']}×{m['height_px']} px; states: {listing('state')}; cameras: {listing('camera')}; "
            f"garments: {listing('garment')}; splits: {listing('split')})")  # fmt: skip


def _fmt(v: float | None, spec: str = ".4f") -> str:
    return "–" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def _report(
    out: Path, root: Path, cfg: Any, result: dict[str, float], thr: dict[str, float], parity: dict[str, float],
    metrics: dict[str, dict[str, Any]], evals: dict[str, Path], timings: dict[str, float], train_samples: int,
    history: dict[str, Any], args: argparse.Namespace, baseline: dict[str, Any],
) -> str:  # fmt: skip
    from cml.train.result_tables import ne_table_markdown

    lines = ["# cml demo report", ""]
    lines.append(
        f"Generated by `make demo` (`python -m cml.demo --out {args.out} --mode {args.mode}`) on "
        f"{time.strftime('%Y-%m-%d %H:%M UTC')}, "
        f"torch {torch.__version__}, {os.cpu_count()} CPU cores, no GPU. Every figure below was measured by this run."
    )
    lines += ["", "## Data", ""]
    lines.append(f"- Training data: {_data_words(root)}, read back through the In-Lab CSV reader like any dataset.")
    lines.append(f"- Augmentation (this run's config): {_augment_words(cfg.augment)}; first column the plain crop, "
                 "then four draws:")  # fmt: skip
    lines += ["", "![augmentation](augmentation.png)", ""]
    lines += ["## Training", ""]
    lines.append(
        f"CPU-size network `{cfg.model.name}` (input {cfg.model.input_size}), stages {list(cfg.train.stages)}, "
        f"batch {cfg.train.batch_size}, Adam lr {cfg.optim.optimizer.lr}, wall-time cap {cfg.train.max_time_s} s"
        f"{_share_words(cfg.train)}: "
        f"{int(result['global_step'])} optimizer steps ({train_samples} samples) in {timings['training']:.0f} s "
        f"(including per-epoch validation){' — stopped by the time cap' if result.get('stopped') else ''}."
    )
    lines += ["", "![loss](loss.png)", "", "![validation](val_curves.png)", ""]
    lines += ["## Throughput (this machine)", ""]
    lines += ["| what | images/s |", "|:---|---:|"]
    lines.append(f"| data loader only ({int(thr['loader_workers'])} worker(s), batch {int(thr['batch_size'])}, "
                 f"augmentation on) | {thr['loader_img_s']:.1f} |")  # fmt: skip
    small = thr["train_small_img_s"]
    lines.append(f"| training step, CPU-size network (batch {int(thr['batch_size'])}) | {small:.1f} |")
    if "train_paper_img_s" in thr:
        lines.append(f"| training step, paper network 224 px (batch {int(thr['paper_batch_size'])}) | "
                     f"{thr['train_paper_img_s']:.2f} |")  # fmt: skip
    ratio = thr["loader_img_s"] / max(thr["train_small_img_s"], 1e-9)
    lines += ["", f"The loader delivers {ratio:.1f}× the images the CPU-size training step consumes "
                  f"({'not' if ratio >= 1 else 'IS'} the bottleneck).", ""]  # fmt: skip
    lines += ["## Evaluation (best checkpoint)", ""]
    flip = bool(cfg.get("flip_test", False))
    lines.append(f"Test-time flip (this run's config `flip_test`): {'on' if flip else 'off'}"
                 + (" — each crop's outputs averaged with its mirror image's, in validation, `cml-eval` and the "
                    "ONNX runner alike." if flip else "."))  # fmt: skip
    lines.append("")
    rows = {}
    for name, m in metrics.items():
        rows[f"{name} (n={m.get('num_samples')})"] = [*(m["ne"]["per_landmark"]), m["ne"]["average"]]
        if name in baseline:
            rows[f"{name}: mean training shape"] = baseline[name]
    lines.append(ne_table_markdown(rows, title="Normalized error (lower is better)"))
    lines.append("")
    lines.append("Each *mean training shape* row predicts every landmark at its mean position in the training crops: "
                 "the floor a landmark network has to beat.")  # fmt: skip
    lines.append("")
    lines.append("In-Lab and CTU use the swap-if-better left/right rule of the original evaluation; "
                 "synthetic does not (its labels follow our image-left convention).")  # fmt: skip
    lines += ["", "| data | top-1 | top-3 | top-5 | cross-dataset top-1 | cross-dataset top-3 |"]
    lines += ["|:---|---:|---:|---:|---:|---:|"]
    for name, m in metrics.items():
        tk = m.get("topk") or {}
        ck = (m.get("cross_topk") or {}).get("accuracy", {})
        lines.append(f"| {name} | {_fmt(tk.get('1'), '.3f')} | {_fmt(tk.get('3'), '.3f')} | {_fmt(tk.get('5'), '.3f')} "
                     f"| {_fmt(ck.get('1'), '.3f')} | {_fmt(ck.get('3'), '.3f')} |")  # fmt: skip
    lines += ["", "![NE per landmark](ne_per_landmark.png)", ""]
    for name, d in evals.items():
        rel = d.relative_to(out)
        lines += [f"### {name}", "", f"![{name} overlays]({rel}/gallery.png)", ""]
        if (d / "confusion.png").exists():
            lines += [f"![{name} confusion]({rel}/confusion.png)", ""]
    lines += ["## ONNX export", ""]
    lines.append(
        f"`model.onnx` (weights inside the file), checked with `onnx.checker` (full check). onnxruntime vs PyTorch on "
        f"4 test images: max |Δ heatmaps| {parity['max_abs_heatmaps']:.2e}, "
        f"max |Δ logits| {parity['max_abs_logits']:.2e}, "
        f"max decoded landmark shift {parity['max_landmark_shift_px']:.3f} px, same categories: "
        f"{'yes' if parity['same_category'] else 'NO'}."
    )
    lines += ["", "## Timings", "", "| stage | seconds |", "|:---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in timings.items()]
    lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cml-demo", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--out", default="outputs/demo")
    parser.add_argument("--count", type=int, default=480, help="synthetic samples to render")
    parser.add_argument(
        "--mode", default="realistic", choices=("geometric", "realistic"), help="cml-synth mode of the rendered set"
    )
    parser.add_argument("--size", type=int, nargs=2, default=(256, 192), metavar=("W", "H"))
    parser.add_argument("--workers", type=int, default=1, help="cml-synth processes")
    parser.add_argument("--train-seconds", type=float, default=600.0, help="training wall-time cap")
    parser.add_argument("--quick", action="store_true", help="tiny run (tests, notebooks): no paper-network probe")
    parser.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides of the training config")
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    run(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
