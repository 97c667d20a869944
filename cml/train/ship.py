"""Ship a trained CPU model: one fp16 checkpoint file and its model card, every figure read from the runs.

``python -m cml.train.ship --run RUN_DIR [--kfold KFOLD_DIR] [--out cml/models/weights/cml_small_synthetic.pt]
[--card docs/model_card.md]`` takes ``RUN_DIR/checkpoints/best.pt``, stores its weights in half precision with the
resolved training config (what :func:`cml.train.export.load_checkpoint_model` rebuilds the model from), evaluates the
shipped file on the run's held-out synthetic split and on the shared In-Lab and CTU samples beside the mean
training shape, and writes the card: config, seed, data generator, commit, training time and steps, the tables.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from hydra import compose, initialize_config_module

from cml.data.tables import LANDMARK_NAMES
from cml.errors import UserError, run_cli
from cml.markdown import markdown_table
from cml.metrics import normalized_error
from cml.paths import SHIPPED_MODEL, shared_data_root
from cml.train.builders import make_dataset, read_all, select_split
from cml.train.checkpoint import file_sha256, load_checkpoint, save_checkpoint, weights_fingerprint
from cml.train.evaluate import evaluate
from cml.train.export import load_checkpoint_model


def half_precision_checkpoint(
    best: Path, out: Path, provenance: dict[str, Any], flip_test: bool | None = None
) -> Path:
    """Write ``best``'s weights (floating tensors in fp16) with its config and ``provenance`` to ``out``;
    ``flip_test`` (when given) sets the config's ``flip_test``, which evaluation and export follow."""
    blob = load_checkpoint(best)
    weights = {k: (v.half() if v.is_floating_point() else v) for k, v in blob["model"].items()}
    config = dict(blob["config"])
    if flip_test is not None:
        config["flip_test"] = bool(flip_test)
    return save_checkpoint(out, {"model": weights, "config": config, "state": blob.get("state", {}),
                                 "shipped": provenance})  # fmt: skip


def _mean_shape_ne(train_ds: Any, eval_ds: Any, swap: bool) -> dict[str, Any]:
    def landmarks(ds: Any) -> tuple[np.ndarray, np.ndarray]:
        items = [ds.prepare(i) for i in range(len(ds))]
        return np.stack([it[1] for it in items]), np.stack([it[2] for it in items])

    lms, vis = landmarks(train_ds)
    mean = np.stack([lms[vis[:, k] > 0, k].mean(0) for k in range(len(LANDMARK_NAMES))])
    true, v = landmarks(eval_ds)
    ne = normalized_error(np.broadcast_to(mean, true.shape).copy(), true, v, eval_ds.input_size, swap_if_better=swap)
    return {"average": float(ne.average), "per_landmark": [float(x) for x in ne.per_landmark]}


def evaluate_shipped(
    model: Path, train_cfg: dict[str, Any], out: Path, reference: Path | None = None
) -> dict[str, dict[str, Any]]:
    """NE / top-k of ``model`` and of the mean training shape on the synthetic test split, In-Lab and CTU.

    With ``reference`` (the full-precision checkpoint the fp16 file was made from) each set is scored with it too,
    with the same test-time flip, and ``rounding`` holds what the fp16 rounding changed: the reference's NE, the
    largest landmark shift between the two and how many landmarks moved more than a pixel.
    """
    data_root = train_cfg["data"]["root"]
    shared = shared_data_root()
    sets = [("synthetic test", ["data=synthetic", f"data.root={data_root}", "split=test"])]
    for extra in train_cfg["data"].get("extra_roots") or []:
        sets.append((f"synthetic test ({Path(extra).name})", ["data=synthetic", f"data.root={extra}", "split=test"]))
    if (shared / "inlab-dev" / "info.csv").is_file():
        sets.append(("In-Lab (20, swap rule)", ["data=inlab"]))
    if (shared / "ctu-samples").is_dir():
        sets.append(("CTU (3, swap rule)", ["data=ctu", "split=null"]))
    results: dict[str, dict[str, Any]] = {}
    with initialize_config_module("cml.configs", version_base="1.3"):
        model_cfg = train_cfg["model"]
        tcfg = compose("train", overrides=[
            f"data.root={data_root}", f"model.input_size={model_cfg['input_size']}",
            f"+model.heatmap_stride={model_cfg.get('heatmap_stride', 1)}", f"data.sigma={train_cfg['data']['sigma']}",
        ])  # fmt: skip
        train_ds = make_dataset(tcfg, select_split(read_all(tcfg.data), tcfg.data.train_split), train=False)
        for i, (name, ov) in enumerate(sets):
            ecfg = compose("eval", overrides=[f"checkpoint={model}", f"out_dir={out / f'eval_{i}'}", "name=shipped",
                                              *ov])  # fmt: skip
            metrics = evaluate(ecfg)
            eval_ds = make_dataset(ecfg, select_split(read_all(ecfg.data), ecfg.split), train=False)
            swap = bool(ecfg.data.get("swap_if_better", False))
            results[name] = {"model": metrics, "mean_shape": _mean_shape_ne(train_ds, eval_ds, swap)}
            if reference is not None:
                rcfg = compose("eval", overrides=[f"checkpoint={reference}", f"out_dir={out / f'reference_{i}'}",
                                                  "name=reference", f"flip_test={bool(train_cfg.get('flip_test'))}",
                                                  *ov])  # fmt: skip
                ref_metrics = evaluate(rcfg)
                results[name]["rounding"] = _rounding(out / f"eval_{i}", out / f"reference_{i}", ref_metrics)
    return results


def _rounding(shipped_dir: Path, reference_dir: Path, ref_metrics: dict[str, Any]) -> dict[str, Any]:
    """What rounding to fp16 changed on one set: the two runs' predictions compared landmark by landmark."""
    a = np.load(shipped_dir / "predictions.npz")
    b = np.load(reference_dir / "predictions.npz")
    shift = np.linalg.norm(a["landmarks"] - b["landmarks"], axis=-1)  # (N, K) input pixels
    return {"reference_ne": float(ref_metrics["ne"]["average"]), "max_shift_px": float(shift.max()),
            "moved_over_1px": int((shift > 1.0).sum()), "landmarks": int(shift.size)}  # fmt: skip


NOT_IN_REPOSITORY = "not in the repository"


def _git_commit() -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False)
    return done.stdout.strip() or "unknown"


def _init_provenance(
    cfg: dict[str, Any],
    run: Path | None = None,
    previous: dict[str, Any] | None = None,
    shipped: Path | None = None,
    depth: int = 0,
) -> dict[str, Any] | None:
    """Where the run's starting weights came from (``init_checkpoint``): path, sha256 and, for a file the repository
    holds, the commit whose version of it had that sha256 (its docs/model_card.md says how it was made); ``None``
    from scratch. In order: what the run recorded when it started (``RUN/init.json``), what an earlier ship of the
    run recorded (``previous``), else the file as it is now, read before shipping, which may overwrite that very
    file. A file the repository does not hold is looked up among the versions of ``shipped`` (the file being
    written): an earlier shipped model restored with ``git show <commit>:<shipped file> > before.pt``. A training
    checkpoint outside the repository (a run fine-tuned from another run) gets ``made_by``: how that run was made,
    back to a file the repository holds (:func:`_checkpoint_origin`)."""
    init = cfg.get("init_checkpoint")
    if not init:
        return None
    path = Path(str(init))
    recorded = run / "init.json" if run is not None else None
    if recorded is not None and recorded.is_file():
        sha = str(json.loads(recorded.read_text())["sha256"])
    elif previous is not None:
        return previous
    else:
        sha = file_sha256(path) if path.is_file() else "missing"
    commit = _commit_with_blob(path, sha)
    if commit == NOT_IN_REPOSITORY and shipped is not None:
        commit = _commit_with_blob(shipped, sha)
    out: dict[str, Any] = {"path": str(path), "sha256": sha, "commit": commit}
    if commit == NOT_IN_REPOSITORY and depth < _MAX_CHAIN:
        made_by = _checkpoint_origin(path, sha, shipped, depth)
        if made_by is not None:
            out["made_by"] = made_by
    return out


#: How many fine-tuning runs back a card follows a chain of checkpoints outside the repository.
_MAX_CHAIN = 8


def _checkpoint_origin(path: Path, sha256: str, shipped: Path | None, depth: int) -> dict[str, Any] | None:
    """How a training checkpoint outside the repository was made, read from the checkpoint itself (its config and
    state) when the file still has the ``sha256`` the run recorded: its run folder, task, data, stage epochs,
    steps and epoch, and, recursively, where that run started from. ``None`` for a file that is gone, changed
    since, or not a training checkpoint."""
    if not path.is_file() or file_sha256(path) != sha256:
        return None
    try:
        blob = load_checkpoint(path)
    except UserError:
        return None
    cfg, state = blob.get("config"), blob.get("state") or {}
    if not isinstance(cfg, dict) or "data" not in cfg:
        return None
    data = cfg["data"]
    run = path.parent.parent if path.parent.name == "checkpoints" else None
    return {
        "run": str(cfg.get("out_dir", run)), "checkpoint": path.name, "task": str(cfg.get("task_name", "?")),
        "data": [str(data.get("root")), *(str(r) for r in data.get("extra_roots") or [])],
        "stage_epochs": (cfg.get("train") or {}).get("stage_epochs"), "steps": int(state.get("global_step", 0)),
        "epoch": state.get("epoch", "?"), "train_time_s": _train_time_s(path, run),
        "init": _init_provenance(cfg, run, shipped=shipped, depth=depth + 1),
    }  # fmt: skip


def _train_time_s(checkpoint: Path, run: Path | None) -> float | None:
    """Wall time from a run's start (its ``config.yaml``) to ``checkpoint`` (``None`` without the run folder)."""
    start = run / "config.yaml" if run is not None else None
    if start is None or not start.is_file():
        return None
    return checkpoint.stat().st_mtime - start.stat().st_mtime


def _minutes(seconds: float | None) -> str:
    """Whole minutes of a :func:`_train_time_s` for the card (``?`` when it was not recorded)."""
    return "?" if seconds is None else f"{seconds / 60:.0f}"


def _commit_with_blob(path: Path, sha256: str) -> str:
    """The newest commit whose version of ``path`` has this sha256 (:data:`NOT_IN_REPOSITORY` when none has)."""
    cwd = path.parent if path.parent.is_dir() else None
    log = subprocess.run(["git", "log", "--format=%h", "--", path.name], capture_output=True, text=True, check=False,
                         cwd=cwd)  # fmt: skip
    for commit in log.stdout.split():
        blob = subprocess.run(["git", "show", f"{commit}:./{path.name}"], capture_output=True, check=False, cwd=cwd)
        if blob.returncode == 0 and hashlib.sha256(blob.stdout).hexdigest() == sha256:
            return commit
    return NOT_IN_REPOSITORY


def _previous_init(out: Path, run: Path, checkpoint: str) -> dict[str, Any] | None:
    """The starting weights' provenance that an earlier ship of the same run and checkpoint recorded in ``out``.

    A run fine-tuned from the shipped file overwrites its own ``init_checkpoint`` when shipped; shipping it again
    (a new card) must keep what the first ship read, not hash the file it has since become.
    """
    if not out.is_file():
        return None
    try:
        prev = load_checkpoint(out).get("shipped") or {}
    except UserError:  # an unreadable old file is simply not a source of provenance (it is overwritten next)
        return None
    if prev.get("run") == str(run) and prev.get("checkpoint") == checkpoint and prev.get("init"):
        return dict(prev["init"])
    return None


def _init_line(init: dict[str, Any] | None) -> list[str]:
    if init is None:
        return ["- Trained from scratch (no pretrained weights)."]
    return ["- Started from " + _origin_text(init) + "."]


def _origin_text(init: dict[str, Any] | None) -> str:
    """Where a run's starting weights came from, following fine-tuning runs back to a file in the repository."""
    if init is None:
        return "scratch (no pretrained weights)"
    head = f"`{init['path']}` (sha256 `{init['sha256'][:16]}...`"
    if init["commit"] != NOT_IN_REPOSITORY:
        return (f"{head}, last changed in commit `{init['commit']}`; `git show {init['commit']}:docs/model_card.md` "
                "says how that model was made)")  # fmt: skip
    made = init.get("made_by")
    if made is None:
        return f"{head}, {NOT_IN_REPOSITORY}; how it was made was not recorded)"
    data = " + ".join(f"`{d}`" for d in made["data"])
    when = "" if made.get("train_time_s") is None else f", {_minutes(made['train_time_s'])} min"
    return (f"{head}, {NOT_IN_REPOSITORY}): checkpoint `{made['checkpoint']}` of run `{made['run']}` (task "
            f"`{made['task']}`, data {data}, stage epochs {made['stage_epochs']}, {made['steps']} optimizer steps, "
            f"epoch {made['epoch']}{when}), which started from {_origin_text(made['init'])}")  # fmt: skip


def kfold_intro(kfold: dict[str, Any], shipped_weights_sha256: str | None) -> str:
    """The k-fold section's first sentence: the command, and whether it started from this file's weights.

    ``cml-eval-kfold`` records the fingerprint of the weights it fine-tuned from (``init_weights_sha256``); the
    "synthetic only" row is the shipped model's only when that fingerprint is the shipped file's.
    """
    cmd = f"`cml-eval-kfold experiment=inlab_finetune init_checkpoint={kfold['init_checkpoint']}`"
    recorded = kfold.get("init_weights_sha256")
    if recorded is None or shipped_weights_sha256 is None:
        where = "(the run did not record which weights it started from)"
    elif recorded == shipped_weights_sha256:
        where = "from this file's weights (fingerprint `" + recorded[:16] + "...`)"
    else:
        where = (f"from other weights than this file's (fingerprint `{recorded[:16]}...`, this file's "
                 f"`{shipped_weights_sha256[:16]}...`): its rows describe that checkpoint")  # fmt: skip
    return f"{cmd}, {where}, k = {kfold['k']}, seed {kfold['seed']}:"


def model_card(provenance: dict[str, Any], results: dict[str, dict[str, Any]], kfold: dict[str, Any] | None) -> str:
    """The model card in Markdown; every number comes from ``provenance``, ``results`` and ``kfold``."""
    cfg = provenance["config"]
    net = provenance["model_config"]
    lines = [
        "# Model card: the shipped CPU landmark + category network",
        "",
        f"File: `{provenance['file']}` ({provenance['size_mb']:.1f} MB, weights in fp16). Written by "
        f"`python -m cml.train.ship --run {provenance['run']}` at commit `{provenance['commit']}`; "
        "every figure below is read from that run and the evaluations it ran.",
        "",
        "## How it was made",
        f"- Model: `{net['name']}` ({provenance['parameters']:,} parameters), input {net['input_size']} px, width "
        f"{net['width_mult']}, {net['orientations']} orientations; heatmaps `{net['heatmap_output']}` at stride "
        f"{net['heatmap_stride']}, landmark branch width {net['landmark_width_mult']}, CoordConv "
        f"{'on' if net['landmark_coords'] else 'off'}.",
        *_init_line(provenance.get("init")),
        f"- Data: `{cfg['data']['root']}`"
        + "".join(f" + `{r}`" for r in cfg["data"].get("extra_roots") or [])
        + f", {provenance['train_samples']} training samples rendered by {provenance['generator']}.",
        f"- Augmentation: `{json.dumps(cfg['augment'])}`.",
        f"- Optimiser: `{json.dumps(cfg['optim'])}`; batch {cfg['train']['batch_size']}, stages "
        f"{cfg['train']['stages']}, stage epochs {cfg['train'].get('stage_epochs')}.",
        f"- Seed {cfg['seed']}; {provenance['steps']} optimizer steps "
        f"({provenance['steps'] * int(cfg['train']['batch_size'])} samples), "
        f"{_minutes(provenance['train_time_s'])} min from the run's start to its best checkpoint on "
        f"{provenance['machine']}; shipped checkpoint `{provenance['checkpoint']}` (stage index "
        f"{provenance['best_stage']}, epoch {provenance['best_epoch']}).",
        f"- Test-time flip (`flip_test`): {'on' if cfg.get('flip_test') else 'off'}; every result below, `cml-eval`, "
        "the ONNX export and the robot runner "
        + ("average each crop's outputs with its mirror image's." if cfg.get("flip_test") else "use one pass."),
        "",
        "## Results (NE: normalised landmark error, lower is better; mean shape: every landmark at its mean position "
        "in the training crops)",
    ]
    header = ["data", "model", *LANDMARK_NAMES, "NE Avg.", "top-1"]
    body = []
    for name, r in results.items():
        ne = r["model"]["ne"]
        top1 = r["model"].get("topk", {}) or {}
        body.append([name, "shipped", *(f"{v:.4f}" for v in ne["per_landmark"]), f"{ne['average']:.4f}",
                     f"{top1['1']:.3f}" if "1" in top1 else "–"])  # fmt: skip
        ms = r["mean_shape"]
        body.append([name, "mean shape", *(f"{v:.4f}" for v in ms["per_landmark"]), f"{ms['average']:.4f}", "–"])
    lines += ["", markdown_table(header, body)]
    rounded = {name: r["rounding"] for name, r in results.items() if "rounding" in r}
    if rounded:
        lines += [f"fp16 rounding: the same sets scored with the full-precision `{provenance['checkpoint']}` this "
                  "file was rounded from (same test-time flip), and how far each predicted landmark moved:", "",
                  markdown_table(["data", "NE Avg. fp32", "NE Avg. fp16 (this file)", "largest shift px",
                                  "predicted landmarks moved > 1 px"],
                                 [[name, f"{r['reference_ne']:.4f}", f"{results[name]['model']['ne']['average']:.4f}",
                                   f"{r['max_shift_px']:.2f}", f"{r['moved_over_1px']} of {r['landmarks']}"]
                                  for name, r in rounded.items()])]  # fmt: skip
    if kfold is not None:
        from cml.train.kfold import kfold_table

        lines += ["## Few-shot adaptation (In-Lab, k-fold)", "", kfold_intro(kfold, provenance.get("weights_sha256")),
                  "", kfold_table(kfold)]  # fmt: skip
    stages = list(cfg["train"]["stages"])
    stage = int(provenance["best_stage"]) if str(provenance["best_stage"]).isdigit() else -1
    lines += ["## Limits"]
    if 0 <= stage < len(stages) and stages[stage] == "landmarks":
        lines.append(f"- Shipped from the `{stages[stage]}` stage (the checkpoint with the best validation NE): its "
                     "category head did not train, so its top-1 is chance level; the fine-tuning (k-fold rows) "
                     "trains it.")  # fmt: skip
    moved = sum(r["moved_over_1px"] for r in rounded.values())
    if moved:
        total = sum(r["landmarks"] for r in rounded.values())
        largest = max(r["max_shift_px"] for r in rounded.values())
        lines.append(f"- A landmark whose heatmap has two peaks of nearly equal height is decoded at either under a "
                     f"tiny change of the weights: rounding to fp16 moved {moved} of {total} predicted landmarks by "
                     f"more than a pixel, the farthest by {largest:.0f} px of the {net['input_size']} px crop (the "
                     "fp16 table).")  # fmt: skip
    lines += [
        "- Trained on rendered garments only; the In-Lab and CTU rows are its first look at real images.",
        "- The shared In-Lab images are 20 of 117; the model was not tuned on them (they only appear in these rows).",
        "",
    ]
    return "\n".join(lines)


def ship(
    run: Path,
    out: Path,
    card: Path,
    kfold_dir: Path | None = None,
    checkpoint: str = "best.pt",
    flip_test: bool | None = None,
) -> dict[str, Any]:
    best = run / "checkpoints" / checkpoint
    blob = load_checkpoint(best)
    cfg = dict(blob["config"])
    if flip_test is not None:
        cfg["flip_test"] = bool(flip_test)
    def generator(root: str) -> str:
        path = Path(root) / "manifest.json"
        m = json.loads(path.read_text()) if path.is_file() else {}
        return (f"{m.get('generator', '?')} version {m.get('generator_version', '?')} (mode {m.get('mode', '?')}, "
                f"seed {m.get('seed', '?')})")  # fmt: skip

    best_state = blob.get("state", {})
    init = _init_provenance(cfg, run, _previous_init(out, run, checkpoint), out)  # read before `out` is overwritten
    provenance: dict[str, Any] = {
        "run": str(run), "commit": _git_commit(), "file": str(out.name),
        "steps": int(best_state.get("global_step", 0)),
        "train_time_s": _train_time_s(best, run),
        "generator": " and ".join(generator(r) for r in [cfg["data"]["root"], *(cfg["data"].get("extra_roots") or [])]),
        "machine": "a 2-core x86_64 CPU (no GPU)",
        "checkpoint": checkpoint, "best_stage": str(blob.get("stage", best_state.get("stage_index", "?"))),
        "best_epoch": best_state.get("epoch", "?"), "init": init,
    }  # fmt: skip
    half_precision_checkpoint(best, out, provenance, flip_test)
    provenance["size_mb"] = out.stat().st_size / 2**20
    provenance["config"] = cfg
    shipped_net, _ = load_checkpoint_model(out)  # rebuilt as every user of the file will rebuild it
    provenance["model_config"] = shipped_net.config
    provenance["weights_sha256"] = weights_fingerprint(shipped_net)
    provenance["parameters"] = sum(p.numel() for p in shipped_net.parameters())
    with initialize_config_module("cml.configs", version_base="1.3"):
        extra = ",".join(str(r) for r in cfg["data"].get("extra_roots") or [])
        tcfg = compose("train", overrides=[f"data.root={cfg['data']['root']}", f"data.extra_roots=[{extra}]"])
    provenance["train_samples"] = len(select_split(read_all(tcfg.data), cfg["data"].get("train_split")))
    results = evaluate_shipped(out, cfg, run / "shipped_eval", reference=best)
    kfold = json.loads((kfold_dir / "metrics.json").read_text()) if kfold_dir is not None else None
    card.write_text(model_card(provenance, results, kfold))
    print(f"wrote {out} ({provenance['size_mb']:.1f} MB) and {card}")
    return {"provenance": provenance, "results": results}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cml.train.ship", description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, required=True, help="training run folder (checkpoints/best.pt inside)")
    ap.add_argument("--kfold", type=Path, default=None, help="cml-eval-kfold output folder (metrics.json inside)")
    ap.add_argument("--checkpoint", default="best.pt", help="which file of RUN/checkpoints/ to ship")
    ap.add_argument("--out", type=Path, default=SHIPPED_MODEL)
    ap.add_argument("--card", type=Path, default=Path("docs/model_card.md"))
    ap.add_argument("--flip-test", action=argparse.BooleanOptionalAction, default=None,
                    help="set the shipped config's flip_test (default: the run's)")
    args = ap.parse_args(argv)

    def body() -> int:
        if not (args.run / "checkpoints" / args.checkpoint).is_file():
            raise UserError(f"{args.run}: no checkpoints/{args.checkpoint} (is it a cml-train run folder?)")
        ship(args.run, args.out, args.card, args.kfold, args.checkpoint, args.flip_test)
        return 0

    return run_cli("cml-ship", body)


if __name__ == "__main__":
    sys.exit(main())
