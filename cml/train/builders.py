"""Build datasets, model and device from a composed Hydra config (shared by ``cml-train`` and ``cml-eval``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from cml.data.dataset import LandmarkDataset
from cml.data.errors import ProblemReport
from cml.data.readers import read_dataset
from cml.data.schema import Annotation
from cml.data.transforms import build_augment
from cml.errors import MissingPathError, UserError
from cml.models.network import MODEL_CONFIGS, LandmarkCategoryNet


def resolve_path(path: str | Path) -> Path:
    """Absolute path; relative ones are taken from the directory the command was started in."""
    return Path(path).expanduser().resolve()


def read_all(data_cfg: DictConfig, report: ProblemReport | None = None) -> list[Annotation]:
    """Every annotation record of the configured dataset (read once; bad records go to ``report``): ``data.root``
    and, after it, each of ``data.extra_roots`` (more sets in the same format, each with its own splits, e.g. two
    cml-synth renderings of different scenes trained on together).

    Raises:
        MissingPathError: when ``data.root`` (or an extra root) does not exist, with the config's ``missing_hint``
            (or the ``cml-synth`` command that renders a synthetic set).
    """
    annotations: list[Annotation] = []
    extra = [(f"data.extra_roots[{i}]", r) for i, r in enumerate(data_cfg.get("extra_roots") or [])]
    for key, value in [("data.root", data_cfg.root), *extra]:
        root = resolve_path(value)
        if not root.exists():
            hint = missing_hint(data_cfg) if key == "data.root" else "render it, or drop it from data.extra_roots"
            raise MissingPathError(f"dataset root {root} does not exist ({key}={value}); {hint}")
        annotations += read_dataset(
            root,
            format=data_cfg.format,
            left_right=data_cfg.get("left_right"),
            report=report,
            on_error=data_cfg.get("on_error", "raise"),
        )
    return filter_images(annotations, data_cfg.get("include"), data_cfg.get("exclude"))


def filter_images(
    annotations: list[Annotation], include: Any = None, exclude: Any = None
) -> list[Annotation]:
    """Keep the records whose image file name is in ``include`` (all when None) and not in ``exclude``
    (``data.include`` / ``data.exclude``: how k-fold runs train without the images they are scored on)."""
    keep = None if include is None else {str(n) for n in include}
    drop = set() if exclude is None else {str(n) for n in exclude}
    return [a for a in annotations if (keep is None or a.image_path.name in keep) and a.image_path.name not in drop]


def render_command(data_cfg: DictConfig) -> list[str] | None:
    """The ``cml-synth`` command line that renders a synthetic set's ``data.root`` (``None`` for other data)."""
    spec = data_cfg.get("render")
    if not spec:
        return None
    cmd = ["cml-synth", str(data_cfg.root), "--count", str(spec.count), "--seed", str(spec.get("seed", 0))]
    cmd += ["--mode", str(spec.get("mode", "geometric"))]
    if spec.get("size"):
        cmd += ["--size", *(str(v) for v in spec.size)]
    if spec.get("garments"):
        cmd += ["--garments", *(str(g) for g in spec.garments)]
    return cmd


def missing_hint(data_cfg: DictConfig) -> str:
    """What to do about a missing ``data.root``, in words."""
    cmd = render_command(data_cfg)
    if cmd is not None:
        return (
            f"render it first with `{' '.join(cmd)}` (about 2 minutes on 2 cores), or let cml-train do it: "
            "data.render_if_missing=true; or point data.root at a dataset folder"
        )
    return str(data_cfg.get("missing_hint") or "point data.root at the dataset folder")


def render_if_missing(data_cfg: DictConfig) -> bool:
    """Render a missing synthetic ``data.root`` with ``cml-synth`` when ``data.render_if_missing`` asks for it.

    ``cml-synth`` runs in a child process (its EGL context stays out of the training process); a progress bar
    counts the samples it has written. Returns whether it rendered.

    Raises:
        UserError: when ``cml-synth`` fails.
    """
    cmd = render_command(data_cfg)
    root = resolve_path(data_cfg.root)
    if cmd is None or root.exists() or not data_cfg.get("render_if_missing"):
        return False
    import subprocess
    import sys

    from tqdm import tqdm

    count = int(data_cfg.render.count)
    print(f"data.render_if_missing: rendering {count} synthetic samples into {root} with `{' '.join(cmd)}`")
    args = [sys.executable, "-m", "cml.robot.sim.synth", str(root), *cmd[2:]]
    with subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) as proc:
        with tqdm(total=count, desc="cml-synth", unit="sample", dynamic_ncols=True) as bar:
            while proc.poll() is None:
                done = len(list((root / "gt").glob("*.json"))) if (root / "gt").is_dir() else 0
                bar.update(done - bar.n)
                time.sleep(0.5)
            bar.update(count - bar.n if proc.returncode == 0 else 0)
        stderr = proc.stderr.read() if proc.stderr is not None else ""
    if proc.returncode != 0:
        raise UserError(f"rendering {root} failed (exit {proc.returncode}): {stderr.strip()[-2000:]}")
    return True


def select_split(annotations: list[Annotation], split: str | None) -> list[Annotation]:
    """The records of one split (``None``: all of them)."""
    return list(annotations) if split is None else [a for a in annotations if a.split == split]


def make_dataset(
    cfg: DictConfig, annotations: list[Annotation], *, train: bool, data_cfg: DictConfig | None = None
) -> LandmarkDataset:
    """A :class:`LandmarkDataset` at the model's input size; augmentation only for training."""
    data_cfg = data_cfg if data_cfg is not None else cfg.data
    size = int(cfg.model.input_size)
    stride = int(cfg.model.get("heatmap_stride") or MODEL_CONFIGS.get(str(cfg.model.get("name")), {}).get(
        "heatmap_stride", 1))  # fmt: skip
    hm = int(data_cfg.get("heatmap_size") or size // stride)
    augment = None
    bbox_jitter = 0.0
    if train:
        aug_cfg: dict[str, Any] = OmegaConf.to_container(cfg.augment, resolve=True)  # type: ignore[assignment]
        if aug_cfg.get("rotation") or aug_cfg.get("elastic") or aug_cfg.get("photometric"):
            augment = build_augment(
                rotation=aug_cfg.get("rotation"),
                elastic=aug_cfg.get("elastic"),
                photometric=aug_cfg.get("photometric"),
                seed=cfg.seed,
            )
        bbox_jitter = float(aug_cfg.get("bbox_jitter") or 0.0)
    return LandmarkDataset(
        annotations,
        input_size=(size, size),
        heatmap_size=(hm, hm),
        sigma=float(data_cfg.sigma) * hm / size,  # data.sigma is in input pixels
        bbox_enlarge=float(data_cfg.bbox_enlarge),
        augment=augment,
        bbox_jitter=bbox_jitter,
        seed=int(cfg.seed),
        on_error=data_cfg.get("on_error", "raise"),
        heatmap_output=str(cfg.model.get("heatmap_output", "spatial_softmax")),
    )


def resolve_device(name: str) -> torch.device:
    """``auto`` (CUDA when available, else CPU), ``cpu``, ``cuda`` or ``cuda:N``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def dataset_label(cfg: DictConfig) -> str:
    """The evaluated dataset's name in metrics and folder names: ``dataset_name`` if set, else the root's name."""
    return str(cfg.get("dataset_name") or resolve_path(cfg.data.root).name)


def build_model(cfg: DictConfig) -> LandmarkCategoryNet:
    model = instantiate(cfg.model)
    if not isinstance(model, LandmarkCategoryNet):
        raise TypeError(f"model config built a {type(model).__name__}, expected LandmarkCategoryNet")
    return model
