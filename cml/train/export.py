"""ONNX export of the landmark + category network with its preprocessing contract (``cml-export``).

The exported graph takes ``image (batch, 3, S, S) float32`` (RGB, ``/255``, ImageNet mean/std) and returns
``heatmaps (batch, 8, S, S)``, ``category_logits (batch, C)`` and, when the model has attributes,
``attribute_logits (batch, A, 2)``. The batch dimension is dynamic. A-ORConv layers are exported as ordinary
convolutions holding the rotated filter banks (:func:`cml.models.orconv.to_plain_modules`); S-ORAlign stays a
data-dependent ``ArgMax`` + ``GatherElements``.

The contract lives in the model's ``metadata_props`` (all values strings, lists as JSON), read back by
:class:`cml.robot.perception.OnnxLandmarkDetector`:

``cml.contract_version``, ``cml.model_name``, ``cml.model_config`` (JSON), the training contract of
:class:`cml.data.preprocess.Preprocess` (``cml.input_size`` square side px, ``cml.bbox_enlarge``, ``cml.crop``,
``cml.mean`` / ``cml.std`` JSON RGB on [0, 1], ``cml.heatmap_sigma``, ``cml.heatmap_output``, ``cml.heatmap_size``),
``cml.pixel_scale`` (``1/255``), ``cml.preprocess`` (in words),
``cml.landmark_names`` (JSON, :data:`cml.data.tables.LANDMARK_NAMES`), ``cml.category_names`` (JSON),
``cml.num_attributes``, ``cml.outputs`` (JSON), ``cml.weights`` (``inside`` or ``external:<file>``).
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Final

import onnx
import torch
from torch import Tensor, nn

from cml.data.preprocess import DEFAULT_BBOX_ENLARGE, DEFAULT_HEATMAP_SIGMA, Preprocess
from cml.data.tables import CATEGORY_NAMES, LANDMARK_NAMES, NUM_CATEGORIES
from cml.errors import UserError
from cml.models.network import LandmarkCategoryNet, build_model
from cml.models.orconv import to_plain_modules
from cml.train.checkpoint import read_checkpoint_file

#: 2: the crop (bbox enlargement, bilinear, black border) and the heatmap sigma and type are recorded.
CONTRACT_VERSION: Final[str] = "2"
INPUT_NAME: Final[str] = "image"
DEFAULT_OPSET: Final[int] = 17
PREPROCESS: Final[str] = (
    "enlarge the garment bounding box (or the whole image) about its centre by bbox_enlarge, warp it onto "
    "input_size x input_size with one affine map (bilinear, black outside the image, pixel-centre convention, aspect "
    "ratio not kept), RGB, scale by 1/255, subtract mean and divide by std per channel, NCHW float32; decode each "
    "heatmap (a spatial softmax first when heatmap_output is spatial_softmax) and map it back through the inverse "
    "affine (cml.data.preprocess.Preprocess)"
)


class _TupleOutputs(nn.Module):
    """Wraps the network so the exported graph has a fixed, named output order."""

    def __init__(self, model: nn.Module, names: Sequence[str]) -> None:
        super().__init__()
        self.model = model
        self.names = tuple(names)

    def forward(self, image: Tensor) -> tuple[Tensor, ...]:
        out = self.model(image)
        return tuple(out[n] for n in self.names)


def output_names(model: LandmarkCategoryNet) -> list[str]:
    """Output names in graph order: heatmaps, category_logits[, attribute_logits]."""
    names = ["heatmaps", "category_logits"]
    if model.head.num_attributes > 0:
        names.append("attribute_logits")
    return names


def contract_metadata(
    model: LandmarkCategoryNet, input_size: int, preprocess: Preprocess | None = None
) -> dict[str, str]:
    """The preprocessing/semantics contract written into ``metadata_props`` (see the module docstring).

    ``preprocess`` defaults to the training defaults at ``input_size`` with the model's map type.
    """
    if preprocess is None:
        preprocess = Preprocess(
            input_size=input_size, heatmap_output=str(model.config.get("heatmap_output", "gaussian"))
        )
    if preprocess.input_size != input_size:
        raise ValueError(f"export: preprocess.input_size {preprocess.input_size} != input_size {input_size}")
    num_categories = model.config["num_categories"]
    categories = (
        list(CATEGORY_NAMES) if num_categories == NUM_CATEGORIES else [f"class_{i}" for i in range(num_categories)]
    )
    return {
        "cml.contract_version": CONTRACT_VERSION,
        "cml.model_name": str(model.config.get("name", "custom")),
        "cml.model_config": json.dumps(model.config, sort_keys=True),
        **preprocess.to_metadata(),
        "cml.pixel_scale": "1/255",
        "cml.preprocess": PREPROCESS,
        "cml.landmark_names": json.dumps(list(LANDMARK_NAMES)),
        "cml.category_names": json.dumps(categories),
        "cml.num_attributes": str(model.head.num_attributes),
        "cml.outputs": json.dumps(output_names(model)),
    }


def export_onnx(
    model: LandmarkCategoryNet,
    path: str | Path,
    *,
    input_size: int,
    external_data: bool = False,
    metadata: Mapping[str, str] | None = None,
    opset: int = DEFAULT_OPSET,
    preprocess: Preprocess | None = None,
) -> Path:
    """Export ``model`` to ONNX with dynamic batch and the preprocessing contract; runs the full ONNX check.

    Args:
        model: the network (left unchanged: a plain-module copy in eval mode on CPU is exported).
        path: the ``.onnx`` file to write (its folder is created).
        input_size: square input side in pixels (a multiple of 32).
        external_data: store the weights beside the graph in ``<path>.data`` instead of inside it.
        metadata: extra ``metadata_props`` (string values); they override the contract's keys of the same name
            (e.g. ``cml.category_names`` for a dataset with its own classes).
        opset: ONNX opset.
        preprocess: the training contract (crop, normalisation, heatmap sigma and type) the runner must follow;
            default: the training defaults at ``input_size`` (:class:`cml.data.preprocess.Preprocess`). Always
            recorded, so any export decodes as its training did.

    Returns:
        The written path.

    Raises:
        ValueError: for an input size that is not a positive multiple of 32, or a non-string metadata value.
        UserError: when ``path`` is a folder or cannot be written (the message names it).
    """
    if input_size < 32 or input_size % 32:
        raise ValueError(f"export_onnx: input_size must be a positive multiple of 32, got {input_size}")
    extra = dict(metadata or {})
    for key, value in extra.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f"export_onnx: metadata must map str to str, got {key!r}: {type(value).__name__}")
    path = _writable_output(Path(path))
    names = output_names(model)
    plain = to_plain_modules(model).cpu().float()
    wrapper = _TupleOutputs(plain, names).eval()
    dummy = torch.zeros(1, 3, input_size, input_size)
    dynamic = {n: {0: "batch"} for n in [INPUT_NAME, *names]}
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw.onnx"
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
            torch.onnx.export(
                wrapper,
                (dummy,),
                str(raw),
                dynamo=False,
                input_names=[INPUT_NAME],
                output_names=names,
                dynamic_axes=dynamic,
                opset_version=opset,
                do_constant_folding=True,
            )
        proto = onnx.load(str(raw))
    props = contract_metadata(model, input_size, preprocess)
    data_name = path.name + ".data"
    props["cml.weights"] = f"external:{data_name}" if external_data else "inside"
    props.update(extra)
    del proto.metadata_props[:]
    for key, value in props.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    proto.doc_string = "cml landmark + category network; preprocessing contract in metadata_props (cml.*)"
    data_path = path.parent / data_name
    if data_path.exists():
        data_path.unlink()  # onnx appends to an existing external-data file
    try:
        if external_data:
            onnx.save_model(
                proto, str(path), save_as_external_data=True, all_tensors_to_one_file=True, location=data_name
            )
        else:
            onnx.save_model(proto, str(path))
    except OSError as err:
        raise UserError(f"{path}: cannot write the ONNX model ({err.strerror or err})") from err
    onnx.checker.check_model(str(path), full_check=True)
    return path


def _writable_output(path: Path) -> Path:
    """``path`` with its folder created, or a UserError saying why an ONNX file cannot be written there."""
    if path.is_dir():
        raise UserError(f"{path} is a folder; give the ONNX file to write, e.g. {path / 'model.onnx'}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"{path}: cannot create its folder {path.parent} ({err.strerror or err})") from err
    if not os.access(path.parent, os.W_OK):
        raise UserError(f"{path}: the folder {path.parent} is not writable")
    return path


def load_checkpoint_model(path: str | Path) -> tuple[LandmarkCategoryNet, dict[str, Any]]:
    """Rebuild the network from a training checkpoint.

    The checkpoint is a dict with ``"model"`` (state dict; ``module.`` / ``_orig_mod.`` prefixes are stripped) and
    ``"config"`` holding at least ``"model"``: the :func:`cml.models.build_model` keyword arguments (a Hydra node;
    keys starting with ``_`` are ignored).

    Raises:
        UserError: naming the file when it cannot be read (missing, empty, truncated, an ONNX file), a key is
            missing or the weights do not fit the configuration.
    """
    path = Path(path)
    ckpt = read_checkpoint_file(path)
    if not isinstance(ckpt, dict) or "model" not in ckpt or "config" not in ckpt:
        raise UserError(f"{path}: a checkpoint must be a dict with 'model' (state dict) and 'config'")
    config = ckpt["config"]
    model_cfg = config.get("model") if isinstance(config, dict) else None
    if not isinstance(model_cfg, dict):
        raise UserError(f"{path}: checkpoint['config']['model'] (the build_model arguments) is missing")
    kwargs = {k: v for k, v in model_cfg.items() if not str(k).startswith("_")}
    model = build_model(**kwargs)
    state = {}
    for key, value in ckpt["model"].items():
        for prefix in ("module.", "_orig_mod."):
            if key.startswith(prefix):
                key = key[len(prefix) :]
        state[key] = value
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        raise UserError(f"{path}: weights do not match the model configuration {kwargs}: {err}") from err
    return model.eval(), kwargs


def contract_of(path: str | Path, model: LandmarkCategoryNet, flip_test: bool | None = None) -> Preprocess:
    """The preprocessing contract a checkpoint was trained with: its ``config.data`` sigma, bbox enlargement and
    heatmap size, the model's input size and map type (training defaults where the config lacks a value), and its
    ``config.flip_test`` (``False`` for checkpoints written before the key existed) unless ``flip_test`` says."""
    ckpt = read_checkpoint_file(path)
    config = (ckpt.get("config") or {}) if isinstance(ckpt, dict) else {}
    data = config.get("data") if isinstance(config, dict) else None
    data = data if isinstance(data, dict) else {}
    if flip_test is None:
        flip_test = bool(config.get("flip_test", False)) if isinstance(config, dict) else False
    size = int(model.input_size)
    return Preprocess(
        input_size=size,
        bbox_enlarge=float(data.get("bbox_enlarge") or DEFAULT_BBOX_ENLARGE),
        # config.data.sigma is in input pixels; the contract's sigma in heatmap pixels
        heatmap_sigma=float(data.get("sigma") or DEFAULT_HEATMAP_SIGMA) / int(model.config.get("heatmap_stride", 1)),
        heatmap_output=str(model.config.get("heatmap_output", "gaussian")),
        heatmap_size=size // int(model.config.get("heatmap_stride", 1)),
        flip_test=bool(flip_test),
    )
