"""The console entry points, each a thin wrapper over a typed function.

- ``cml-train [overrides...]``: ``@hydra.main`` over :func:`cml.train.train.train` (also under ``torchrun``).
- ``cml-eval checkpoint=... data=...`` (Hydra compose of ``eval.yaml``) -> :func:`cml.train.evaluate.evaluate`;
  ``cml-eval --compare run1 run2 ...`` -> :func:`cml.train.result_tables.compare_runs`.
- ``cml-export --checkpoint ... --out model.onnx`` -> :func:`cml.train.export.export_onnx`.

A mistake in what the user asked for (:class:`~cml.errors.UserError`) ends every command the same way: one line
``<prog>: error: <message>`` on stderr, no traceback, exit status 2.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import hydra
from omegaconf import DictConfig

from cml.errors import USER_ERROR_EXIT, UserError, run_cli

CONFIG_PATH = "pkg://cml.configs"


def _is_rank_zero() -> bool:
    return os.environ.get("RANK", "0") == "0"


@hydra.main(version_base="1.3", config_path=CONFIG_PATH, config_name="train")
def _train_app(cfg: DictConfig) -> None:
    from hydra.core.hydra_config import HydraConfig

    from cml.train.train import train

    try:
        metrics = train(cfg)
    except UserError as err:
        if _is_rank_zero():
            print(f"cml-train: error: {err}", file=sys.stderr)
            _discard_unused_run_dir(Path(HydraConfig.get().runtime.output_dir))
        raise SystemExit(USER_ERROR_EXIT) from None
    if _is_rank_zero():
        print({k: round(v, 5) for k, v in metrics.items()})


def _discard_unused_run_dir(run_dir: Path) -> None:
    """Remove a run folder that holds nothing but Hydra's own files (a run that failed before writing anything).

    Then the empty folders above it, up to the working directory (``outputs/train/``), go too.
    """
    entries = list(run_dir.iterdir()) if run_dir.is_dir() else []
    if any(p.name != ".hydra" and not (p.is_file() and p.suffix == ".log") for p in entries):
        return
    shutil.rmtree(run_dir, ignore_errors=True)
    cwd = Path.cwd().resolve()
    parent = run_dir.resolve().parent
    while parent != cwd and cwd in parent.parents and parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent


def _with_run_dir(argv: list[str]) -> list[str]:
    """``argv`` plus ``hydra.run.dir=<out_dir>`` when ``out_dir=`` is given, so Hydra's files go into the run folder.

    Without it Hydra would also create ``outputs/train/<time>/`` in the working directory, left empty.
    """
    if any(a in ("-m", "--multirun") or a.startswith("hydra.run.dir=") for a in argv):
        return argv
    given = [a.split("=", 1)[1] for a in argv if a.startswith("out_dir=")]
    return [*argv, f"hydra.run.dir={given[-1]}"] if given else argv


def train_main() -> None:
    """``cml-train [overrides...]`` (also under ``torchrun --nproc_per_node=N``)."""
    sys.argv[1:] = _with_run_dir(sys.argv[1:])
    _train_app()


EVAL_USAGE = """\
usage: cml-eval checkpoint=PATH | onnx=PATH [data={data}] [key=value ...]
       cml-eval --compare RUN [RUN ...] [--names NAME ...] [--out TABLE.md]
       cml-eval --paired EVAL_A EVAL_B [--names A B] [--resamples 2000] [--seed 0]

Evaluate a cml checkpoint (or an exported ONNX model, through onnxruntime) on a configured dataset and write
metrics.json, predictions.npz, ne_table.md, confusion.png and gallery.png into out_dir (default
outputs/eval/<dataset>[-<split>]/<model>). --compare prints one table over the metrics.json of finished runs:
training folders (cml-train writes the validation of best.pt there) or evaluation folders. --paired compares two
models evaluated on the same samples (two out_dirs of cml-eval): NE of each, their difference and its paired
bootstrap interval over samples.

keys (configs/eval.yaml): checkpoint, onnx, data, data.root, split, out_dir, name, batch_size, gallery_size,
max_skipped (fraction of the split that may be unreadable before the job fails), device,
paths.shared_data (default: $CML_SHARED_DATA, else shared/datasets beside the cml checkout)
"""


def _data_choices() -> str:
    from importlib.resources import files

    names = sorted(p.name.removesuffix(".yaml") for p in files("cml.configs").joinpath("data").iterdir())
    return "|".join(n for n in names if not n.startswith("_"))


def _compose_eval(overrides: list[str]) -> DictConfig:
    from hydra import compose, initialize_config_module
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    try:
        with initialize_config_module(config_module="cml.configs", version_base="1.3"):
            return compose(config_name="eval", overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        lines = [ln for ln in str(err).splitlines() if ln.strip()][:3]
        raise UserError("\n  ".join(lines) + "\n  (cml-eval --help lists the keys)") from None


def _compare(argv: list[str]) -> int:
    from cml.train.result_tables import compare_runs

    parser = argparse.ArgumentParser(prog="cml-eval --compare")
    parser.add_argument("runs", nargs="+", help="run folders (training or evaluation) or metrics.json files")
    parser.add_argument("--names", nargs="+", default=None)
    parser.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = parser.parse_args(argv)
    table = compare_runs(args.runs, names=args.names)
    print(table)
    if args.out:
        Path(args.out).write_text(table + "\n")
    return 0


def _paired(argv: list[str]) -> int:
    import numpy as np

    from cml.markdown import markdown_table
    from cml.metrics import normalized_error, paired_ne_difference

    parser = argparse.ArgumentParser(prog="cml-eval --paired")
    parser.add_argument("a", help="evaluation folder of model A (cml-eval's out_dir, predictions.npz inside)")
    parser.add_argument("b", help="evaluation folder of model B, on the same samples")
    parser.add_argument("--names", nargs=2, default=None)
    parser.add_argument("--resamples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    loaded = []
    for folder in (args.a, args.b):
        path = Path(folder) / "predictions.npz"
        if not path.is_file():
            raise UserError(f"{path}: no predictions file (cml-eval ... out_dir={folder} writes one)")
        with np.load(path) as z:
            loaded.append({k: z[k] for k in z.files})
    a, b = loaded
    if not (np.array_equal(a["index"], b["index"]) and np.array_equal(a["visible"], b["visible"])
            and np.allclose(a["true"], b["true"], atol=1e-3)):  # fmt: skip
        raise UserError(f"{args.a} and {args.b} were not evaluated on the same samples (indices, visibility or "
                        "ground truth differ)")  # fmt: skip
    res = [normalized_error(z["landmarks"], z["true"], z["visible"], z["input_size"],
                            swap_if_better=bool(z["swap_if_better"])) for z in (a, b)]  # fmt: skip
    p = paired_ne_difference(res[0].distances, res[1].distances, a["visible"], args.resamples, seed=args.seed)
    na, nb = args.names or (args.a, args.b)
    header = ["samples", f"NE {na} (A)", f"NE {nb} (B)", "B - A", f"95 % interval (paired bootstrap, {args.resamples})"]
    row = [str(p.n), f"{p.a:.4f}", f"{p.b:.4f}", f"{p.diff:+.4f}", f"[{p.low:+.4f}, {p.high:+.4f}]"]
    print(markdown_table(header, [row]), end="")
    return 0


def eval_main(argv: Sequence[str] | None = None) -> int:
    """``cml-eval checkpoint=... data=inlab`` or ``cml-eval --compare run1 run2 ...``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in ("-h", "--help"):
        print(EVAL_USAGE.format(data=_data_choices()))
        return 0
    if args and args[0] == "--compare":
        return run_cli("cml-eval", lambda: _compare(args[1:]))
    if args and args[0] == "--paired":
        return run_cli("cml-eval", lambda: _paired(args[1:]))

    def body() -> None:
        from cml.train.evaluate import evaluate

        evaluate(_compose_eval(args))

    return run_cli("cml-eval", body)


def export_main(argv: Sequence[str] | None = None) -> int:
    """``cml-export``: write an ONNX model from a checkpoint (by default the shipped CPU model), or from fresh
    weights of ``--model`` with ``--untrained``."""
    from cml.data.tables import NUM_CATEGORIES
    from cml.models.network import MODEL_CONFIGS
    from cml.train.export import DEFAULT_OPSET

    parser = argparse.ArgumentParser(prog="cml-export", description="Export the landmark + category network to ONNX.")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="training checkpoint (dict: model, config); default: the shipped CPU model")  # fmt: skip
    parser.add_argument("--untrained", action="store_true", help="export freshly initialised weights of --model")
    parser.add_argument("--model", default="cml_vgg16_orn", choices=sorted(MODEL_CONFIGS), help="with --untrained")
    parser.add_argument("--num-categories", type=int, default=NUM_CATEGORIES)
    parser.add_argument("--num-attributes", type=int, default=0)
    parser.add_argument("--width-mult", type=float, default=None)
    parser.add_argument("--input-size", type=int, default=None, help="default: the model's configured size")
    parser.add_argument("--orientations", type=int, default=None)
    parser.add_argument("--out", type=Path, default=Path("model.onnx"), help="the .onnx file to write")
    parser.add_argument("--opset", type=int, default=DEFAULT_OPSET)
    parser.add_argument("--external-data", action="store_true", help="weights in <out>.data beside the graph")
    parser.add_argument("--flip-test", action=argparse.BooleanOptionalAction, default=None,
                        help="record that the runner averages each crop with its mirror image (default: as the "
                             "checkpoint's config.flip_test says; off for --untrained)")  # fmt: skip
    args = parser.parse_args(argv)
    return run_cli("cml-export", lambda: _export(args))


def _export(args: argparse.Namespace) -> int:
    from cml.data.preprocess import Preprocess
    from cml.models.network import build_model
    from cml.paths import shipped_model
    from cml.train.export import contract_of, export_onnx, load_checkpoint_model

    extra: dict[str, str] = {}
    contract: Preprocess | None = None
    if args.checkpoint is not None and args.untrained:
        raise UserError("give --checkpoint or --untrained, not both")
    if args.checkpoint is None and not args.untrained:
        if not shipped_model().is_file():
            raise UserError(f"no --checkpoint given and the shipped model {shipped_model()} is missing; "
                            "pass --checkpoint PATH, or --untrained for fresh weights")  # fmt: skip
        args.checkpoint = shipped_model()
    if args.checkpoint is not None:
        model, _ = load_checkpoint_model(args.checkpoint)
        extra["cml.weights_source"] = f"checkpoint:{args.checkpoint.name}"
        contract = contract_of(args.checkpoint, model, args.flip_test)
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
    if contract is not None and contract.input_size != size:
        contract = None  # exported at another size than trained: training defaults at that size
    if contract is None and args.flip_test:
        contract = Preprocess(input_size=size, heatmap_output=str(model.config.get("heatmap_output", "gaussian")),
                              flip_test=True)  # fmt: skip
    out = export_onnx(model, args.out, input_size=size, external_data=args.external_data, metadata=extra,
                      opset=args.opset, preprocess=contract)  # fmt: skip
    where = f"weights in {out.name}.data beside it" if args.external_data else "weights inside the file"
    print(f"wrote {out} ({model.config['name']}, input {size}x{size}, {where}); {source}")
    return 0
