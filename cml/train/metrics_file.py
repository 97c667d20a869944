"""The ``metrics.json`` file every evaluation writes: its schema, validation, and atomic write / checked read.

``metrics.json`` schema (``"schema": "cml.metrics/1"``), written by :func:`write_metrics_json` and read back by
:func:`read_metrics_json`, which both reject anything else. Build it with :func:`build_metrics`::

    {
      "schema": "cml.metrics/1",
      "dataset": "inlab",                  # required, non-empty: the evaluated dataset's config name
      "split": "test",                     # optional str
      "model": "runs/x/best.pt",           # optional str: checkpoint or ONNX file evaluated
      "num_samples": 120,                  # optional int: samples evaluated
      "ne": {                              # optional: normalized error (cml.metrics.normalized_error)
        "per_landmark": [0.031, ...],      #   8 numbers or null (never visible), tables.LANDMARK_SHORT order
        "average": 0.042,                  #   number or null: mean over the landmarks that have a value
        "counts": [118, ...],              #   optional, 8 ints: samples in which each landmark is visible
        "swap_if_better": true,            #   optional bool: whether the CTU / In-Lab swap rule was applied
        "num_swapped": 7                   #   optional int: samples whose swapped prediction was kept
      },
      "topk": {"1": 0.71, "3": 0.88, "5": 0.93},                  # optional: category top-k, fractions in [0, 1]
      "cross_topk": {                                              # optional: cross-dataset category top-k
        "accuracy": {"1": 0.52, "3": 0.80},
        "num_evaluated": 90, "num_excluded": 10                    #   excluded: empty target set (towels)
      },
      "attribute_recall": {"3": 0.21, "5": 0.30},                 # optional: attribute recall@k
      "extra": {...}                                               # optional: free-form, JSON-compatible
    }

k keys are decimal strings (JSON has no integer keys); every non-finite number is written as ``null``. No other
top-level key is allowed, so a typo fails at write time instead of leaving a hole in a comparison table.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from cml.data.tables import NUM_LANDMARKS
from cml.errors import MissingPathError, UserError
from cml.metrics import CrossTopkResult, NEResult

__all__ = [
    "METRICS_FILE",
    "METRICS_SCHEMA",
    "build_metrics",
    "ne_section",
    "read_metrics_json",
    "validate_metrics",
    "write_metrics_json",
]

METRICS_SCHEMA = "cml.metrics/1"
METRICS_FILE = "metrics.json"
_TOP_LEVEL_KEYS = frozenset(
    {"schema", "dataset", "split", "model", "num_samples", "ne", "topk", "cross_topk", "attribute_recall", "extra"}
)


def _jsonable(value: Any, where: str) -> Any:
    """Plain JSON value: numpy -> python, non-finite -> None, int keys -> str, tuples -> lists."""
    if isinstance(value, NEResult):
        return _jsonable(ne_section(value), where)
    if isinstance(value, CrossTopkResult):
        return _jsonable(dataclasses.asdict(value), where)
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if isinstance(key, bool) or not isinstance(key, str | int | np.integer):
                raise TypeError(f"{where}: key {key!r} is not a string or an integer")
            out[str(int(key)) if not isinstance(key, str) else key] = _jsonable(item, f"{where}.{key}")
        return out
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), where)
    if isinstance(value, list | tuple):
        return [_jsonable(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.generic):
        return _jsonable(value.item(), where)
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{where}: {type(value).__name__} is not JSON-serialisable")


def _check_number(value: Any, where: str) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ValueError(f"{where} must be a number or null, got {value!r}")


def _check_int(value: Any, where: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{where} must be a non-negative integer, got {value!r}")


def _check_k_map(value: Any, where: str) -> None:
    if not isinstance(value, dict) or not value:
        raise ValueError(f"{where} must be a non-empty object {{k: fraction}}, got {value!r}")
    for key, v in value.items():
        if not (isinstance(key, str) and key.isdigit() and int(key) >= 1):
            raise ValueError(f"{where}: key {key!r} is not a positive integer k")
        _check_number(v, f"{where}.{key}")


def validate_metrics(metrics: Mapping[str, Any], where: str = "metrics") -> None:
    """Raise ``ValueError`` naming ``where`` and the field when ``metrics`` breaks the schema in this module's doc.

    ``metrics`` must already be plain JSON (string keys, ``None`` for missing numbers).
    """
    if not isinstance(metrics, Mapping):
        raise ValueError(f"{where}: must be a JSON object, got {type(metrics).__name__}")
    unknown = sorted(set(metrics) - _TOP_LEVEL_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(_TOP_LEVEL_KEYS)} (use 'extra')")
    if metrics.get("schema") != METRICS_SCHEMA:
        raise ValueError(f"{where}: 'schema' must be {METRICS_SCHEMA!r}, got {metrics.get('schema')!r}")
    dataset = metrics.get("dataset")
    if not isinstance(dataset, str) or not dataset:
        raise ValueError(f"{where}: 'dataset' must be a non-empty string, got {dataset!r}")
    for key in ("split", "model"):
        if key in metrics and not isinstance(metrics[key], str):
            raise ValueError(f"{where}: '{key}' must be a string, got {metrics[key]!r}")
    if "num_samples" in metrics:
        _check_int(metrics["num_samples"], f"{where}: 'num_samples'")
    if "ne" in metrics:
        ne = metrics["ne"]
        if not isinstance(ne, Mapping):
            raise ValueError(f"{where}: 'ne' must be an object, got {ne!r}")
        per = ne.get("per_landmark")
        if not isinstance(per, list) or len(per) != NUM_LANDMARKS:
            raise ValueError(f"{where}: 'ne.per_landmark' must be a list of {NUM_LANDMARKS} numbers, got {per!r}")
        for j, v in enumerate(per):
            _check_number(v, f"{where}: 'ne.per_landmark[{j}]'")
        if "average" not in ne:
            raise ValueError(f"{where}: 'ne.average' is missing")
        _check_number(ne["average"], f"{where}: 'ne.average'")
        if "counts" in ne:
            counts = ne["counts"]
            if not isinstance(counts, list) or len(counts) != NUM_LANDMARKS:
                raise ValueError(f"{where}: 'ne.counts' must be a list of {NUM_LANDMARKS} integers, got {counts!r}")
            for j, c in enumerate(counts):
                _check_int(c, f"{where}: 'ne.counts[{j}]'")
        if "swap_if_better" in ne and not isinstance(ne["swap_if_better"], bool):
            raise ValueError(f"{where}: 'ne.swap_if_better' must be true or false")
        if "num_swapped" in ne:
            _check_int(ne["num_swapped"], f"{where}: 'ne.num_swapped'")
        extra_ne = sorted(set(ne) - {"per_landmark", "average", "counts", "swap_if_better", "num_swapped"})
        if extra_ne:
            raise ValueError(f"{where}: unknown key(s) in 'ne': {extra_ne}")
    for key in ("topk", "attribute_recall"):
        if key in metrics:
            _check_k_map(metrics[key], f"{where}: '{key}'")
    if "cross_topk" in metrics:
        cross = metrics["cross_topk"]
        if not isinstance(cross, Mapping) or set(cross) != {"accuracy", "num_evaluated", "num_excluded"}:
            raise ValueError(f"{where}: 'cross_topk' must hold exactly accuracy, num_evaluated, num_excluded")
        _check_k_map(cross["accuracy"], f"{where}: 'cross_topk.accuracy'")
        _check_int(cross["num_evaluated"], f"{where}: 'cross_topk.num_evaluated'")
        _check_int(cross["num_excluded"], f"{where}: 'cross_topk.num_excluded'")
    if "extra" in metrics and not isinstance(metrics["extra"], Mapping):
        raise ValueError(f"{where}: 'extra' must be an object")


def ne_section(result: NEResult, *, swap_if_better: bool | None = None) -> dict[str, Any]:
    """The ``"ne"`` object of ``metrics.json`` for one :class:`~cml.metrics.NEResult`."""
    section: dict[str, Any] = {
        "per_landmark": [_jsonable(float(v), "ne") for v in result.per_landmark],
        "average": _jsonable(float(result.average), "ne"),
        "counts": [int(c) for c in result.counts],
        "num_swapped": result.num_swapped,
    }
    if swap_if_better is not None:
        section["swap_if_better"] = swap_if_better
    return section


def build_metrics(
    dataset: str,
    *,
    ne: NEResult | None = None,
    swap_if_better: bool | None = None,
    topk: Mapping[int, float] | None = None,
    cross_topk: CrossTopkResult | None = None,
    attribute_recall: Mapping[int, float] | None = None,
    split: str | None = None,
    model: str | Path | None = None,
    num_samples: int | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Assemble a schema-valid ``metrics.json`` dict from metric results (see the module doc).

    ``num_samples`` defaults to ``ne.num_samples`` when ``ne`` is given.

    Raises:
        ValueError: when the result breaks the schema (e.g. an empty ``dataset``).
    """
    out: dict[str, Any] = {"schema": METRICS_SCHEMA, "dataset": dataset}
    if split is not None:
        out["split"] = split
    if model is not None:
        out["model"] = str(model)
    if num_samples is None and ne is not None:
        num_samples = ne.num_samples
    if num_samples is not None:
        out["num_samples"] = int(num_samples)
    if ne is not None:
        out["ne"] = ne_section(ne, swap_if_better=swap_if_better)
    if topk is not None:
        out["topk"] = dict(topk)
    if cross_topk is not None:
        out["cross_topk"] = cross_topk
    if attribute_recall is not None:
        out["attribute_recall"] = dict(attribute_recall)
    if extra is not None:
        out["extra"] = dict(extra)
    plain = _jsonable(out, "metrics")
    validate_metrics(plain)
    return plain


def write_metrics_json(path: str | Path, metrics: Mapping[str, Any]) -> Path:
    """Write ``metrics`` to ``path`` atomically (temporary file, then rename) after checking the schema.

    numpy scalars and arrays become Python numbers and lists, NaN and infinities become ``null``, integer keys
    become strings, :class:`~cml.metrics.NEResult` and :class:`~cml.metrics.CrossTopkResult`
    values become their schema objects.

    Returns:
        The path written.

    Raises:
        TypeError: for a value JSON cannot hold; ValueError: when the dict breaks the schema.
    """
    target = Path(path)
    plain = _jsonable(metrics, "metrics")
    validate_metrics(plain, str(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(plain, fh, indent=2, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def read_metrics_json(path: str | Path) -> dict[str, Any]:
    """Read and check a ``metrics.json`` (``null`` stays ``None``).

    Raises:
        MissingPathError: when ``path`` does not exist (a ``FileNotFoundError``, with what writes the file);
        UserError: naming the file, for invalid JSON or a schema violation (a ``ValueError``).
    """
    source = Path(path)
    if not source.is_file():
        raise MissingPathError(
            f"{source}: no metrics file. cml-train writes one beside checkpoints/ (the validation of best.pt); "
            f"for an older run evaluate its checkpoint into the folder: cml-eval checkpoint={source.parent}"
            f"/checkpoints/best.pt data=<its data> out_dir={source.parent}"
        )
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise UserError(f"{source}: not valid JSON ({err})") from err
    try:
        validate_metrics(data, str(source))
    except UserError:
        raise
    except ValueError as err:
        raise UserError(str(err)) from err
    return data
