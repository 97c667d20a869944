"""Evaluation artefacts: ``metrics.json``, the papers' Markdown tables, run comparisons, plots and overlays.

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

Plots use matplotlib's Agg canvas directly (no pyplot, no global backend switch); overlays are drawn with OpenCV.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cml.data.tables import LANDMARK_SHORT, NUM_LANDMARKS
from cml.markdown import MISSING, format_number, markdown_table
from cml.metrics import CrossTopkResult, NEResult, mean_over_landmarks

__all__ = [
    "GALLERY_TITLE_H",
    "LANDMARK_COLORS_RGB",
    "METRICS_SCHEMA",
    "accuracy_table_markdown",
    "build_metrics",
    "compare_runs",
    "ne_table_markdown",
    "overlay_gallery",
    "plot_confusion_matrix",
    "plot_loss_curves",
    "plot_ne_per_landmark",
    "read_metrics_json",
    "validate_metrics",
    "write_metrics_json",
]

METRICS_SCHEMA = "cml.metrics/1"
METRICS_FILE = "metrics.json"
_TOP_LEVEL_KEYS = frozenset(
    {"schema", "dataset", "split", "model", "num_samples", "ne", "topk", "cross_topk", "attribute_recall", "extra"}
)

#: One RGB colour per landmark slot (LANDMARK_NAMES order), used by every overlay.
LANDMARK_COLORS_RGB: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),  # L.Col red
    (60, 180, 75),  # R.Col green
    (255, 225, 25),  # L.Slv yellow
    (0, 130, 200),  # R.Slv blue
    (245, 130, 48),  # L.Wst orange
    (145, 30, 180),  # R.Wst purple
    (70, 240, 240),  # L.Hem cyan
    (240, 50, 230),  # R.Hem magenta
)
#: Height in pixels of the title band above every gallery tile.
GALLERY_TITLE_H = 24
_LEGEND_ROW_H = 22
_LEGEND_ENTRY_W = 84
_FONT = cv2.FONT_HERSHEY_SIMPLEX

NERow = NEResult | Sequence[float | None]


# ----------------------------------------------------------------------------------------------------- tables


def _ne_values(name: str, row: NERow) -> list[float]:
    """A table row -> 9 floats (8 landmarks + Avg.), NaN for missing values."""
    if isinstance(row, NEResult):
        return [float(v) for v in row.per_landmark] + [float(row.average)]
    values = [float("nan") if v is None else float(v) for v in row]
    if len(values) == NUM_LANDMARKS:
        return values + [mean_over_landmarks(values)]
    if len(values) == NUM_LANDMARKS + 1:
        return values
    raise ValueError(f"ne_table_markdown: row {name!r} has {len(values)} values; expected 8 landmarks (+ Avg.)")


def ne_table_markdown(
    rows: Mapping[str, NERow], *, title: str | None = None, label: str = "Method", bold_best: bool = False
) -> str:
    """NE table in the papers' layout: one row per method or augmentation setting.

    Columns: ``label``, L.Col, R.Col, L.Slv, R.Slv, L.Wst, R.Wst, L.Hem, R.Hem, Avg. Values have 4 decimals;
    a NaN or ``None`` prints as "–".

    Args:
        rows: name -> :class:`~cml.metrics.NEResult`, or 8 per-landmark values (Avg. is then their mean
            over the non-NaN entries, the rule of :func:`~cml.metrics.mean_over_landmarks`), or 9 values
            whose last is the Avg. to print (e.g. numbers copied from a paper).
        title: optional ``### title`` line above the table.
        label: header of the first column.
        bold_best: write the lowest value of every column in bold.

    Returns:
        The Markdown text, ending with a newline.
    """
    values = {name: _ne_values(name, row) for name, row in rows.items()}
    best = [min((v[j] for v in values.values() if math.isfinite(v[j])), default=math.nan) for j in range(9)]
    body = []
    for name, vals in values.items():
        cells = [format_number(v, ".4f") for v in vals]
        if bold_best:
            cells = [
                f"**{c}**" if math.isfinite(v) and v == b else c for c, v, b in zip(cells, vals, best, strict=True)
            ]
        body.append([name, *cells])
    return markdown_table([label, *LANDMARK_SHORT, "Avg."], body, title)


def _k_lookup(acc: Mapping[Any, float | None], k: int) -> float | None:
    if k in acc:
        return acc[k]
    return acc.get(str(k))


def accuracy_table_markdown(
    rows: Mapping[str, Mapping[Any, float | None]],
    *,
    ks: Sequence[int] = (1, 3, 5),
    title: str | None = None,
    label: str = "Method",
) -> str:
    """Top-k accuracy table: one row per method, columns ``Top-k (%)``, percentages with 2 decimals.

    Args:
        rows: name -> ``{k: fraction in [0, 1]}`` (int or string keys, as returned by
            :func:`~cml.metrics.topk_accuracy` or read from ``metrics.json``); a missing k prints "–".
        ks: the columns.
        title: optional ``### title`` line above the table.
        label: header of the first column.
    """
    body = []
    for name, acc in rows.items():
        cells = []
        for k in ks:
            v = _k_lookup(acc, k)
            cells.append(format_number(None if v is None else 100.0 * v, ".2f"))
        body.append([name, *cells])
    return markdown_table([label, *(f"Top-{k} (%)" for k in ks)], body, title)


# ----------------------------------------------------------------------------------------------- metrics.json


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
        FileNotFoundError: when ``path`` does not exist; ValueError: naming the file, for invalid JSON or a
        schema violation.
    """
    source = Path(path)
    if not source.is_file():
        raise FileNotFoundError(f"{source}: no metrics file")
    try:
        data = json.loads(source.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{source}: not valid JSON ({err})") from err
    validate_metrics(data, str(source))
    return data


def _unique_names(names: Sequence[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name} #{seen[name]}")
    return out


def compare_runs(run_dirs: Sequence[str | Path], *, names: Sequence[str] | None = None) -> str:
    """One Markdown report comparing several runs, each read from ``<run_dir>/metrics.json``.

    Sections, each present when at least one run has the metric: the NE table (papers' layout), category top-k,
    cross-dataset top-k (with the evaluated / excluded counts) and attribute recall@k. A run without a metric
    shows "–" in that table. When the runs evaluated different datasets, each row name carries ``[dataset]``.

    Args:
        run_dirs: run output directories (or ``metrics.json`` files themselves), in row order.
        names: row names, default the directory names (a repeated name gets ``#2``, ``#3``...).

    Raises:
        FileNotFoundError: for a run without ``metrics.json``; ValueError: for a wrong number of names or a
        file that breaks the schema.
    """
    if not run_dirs:
        raise ValueError("compare_runs: no run given")
    paths = [Path(d) / METRICS_FILE if Path(d).is_dir() else Path(d) for d in run_dirs]
    if names is not None and len(names) != len(paths):
        raise ValueError(f"compare_runs: {len(names)} names for {len(paths)} runs")
    runs = [read_metrics_json(p) for p in paths]
    labels = list(names) if names is not None else [p.parent.name or str(p.parent) for p in paths]
    datasets = [r["dataset"] for r in runs]
    if len(set(datasets)) > 1:
        labels = [f"{label} [{ds}]" for label, ds in zip(labels, datasets, strict=True)]
        on = "several datasets"
    else:
        on = datasets[0]
    labels = _unique_names(labels)

    sections = []
    if any("ne" in r for r in runs):
        ne_rows: dict[str, NERow] = {}
        for label, r in zip(labels, runs, strict=True):
            ne = r.get("ne")
            ne_rows[label] = [*ne["per_landmark"], ne["average"]] if ne else [None] * (NUM_LANDMARKS + 1)
        sections.append(ne_table_markdown(ne_rows, title=f"Normalized error — {on}", bold_best=len(runs) > 1))

    def ks_of(key: str, inner: str | None = None) -> list[int]:
        found = set()
        for r in runs:
            block = r.get(key)
            if block is not None:
                found |= {int(k) for k in (block[inner] if inner else block)}
        return sorted(found)

    if any("topk" in r for r in runs):
        rows = {label: r.get("topk", {}) for label, r in zip(labels, runs, strict=True)}
        sections.append(accuracy_table_markdown(rows, ks=ks_of("topk"), title=f"Category accuracy — {on}"))
    if any("cross_topk" in r for r in runs):
        ks = ks_of("cross_topk", "accuracy")
        body = []
        for label, r in zip(labels, runs, strict=True):
            cross = r.get("cross_topk")
            acc = cross["accuracy"] if cross else {}
            cells = [format_number(None if (v := _k_lookup(acc, k)) is None else 100.0 * v, ".2f") for k in ks]
            counts = [str(cross["num_evaluated"]), str(cross["num_excluded"])] if cross else [MISSING, MISSING]
            body.append([label, *cells, *counts])
        header = ["Method", *(f"Top-{k} (%)" for k in ks), "Evaluated", "Excluded"]
        sections.append(markdown_table(header, body, f"Cross-dataset category accuracy — {on}"))
    if any("attribute_recall" in r for r in runs):
        ks = ks_of("attribute_recall")
        body = []
        for label, r in zip(labels, runs, strict=True):
            rec = r.get("attribute_recall", {})
            cells = [format_number(None if (v := _k_lookup(rec, k)) is None else 100.0 * v, ".2f") for k in ks]
            body.append([label, *cells])
        sections.append(markdown_table(["Method", *(f"R@{k} (%)" for k in ks)], body, f"Attribute recall — {on}"))
    return "\n".join(sections)


# ------------------------------------------------------------------------------------------------------ plots


def _save_figure(fig: Figure, path: str | Path, dpi: int) -> None:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(target, dpi=dpi, format="png")


def plot_confusion_matrix(
    cm: np.ndarray,
    class_names: Sequence[str],
    path: str | Path,
    *,
    figsize: tuple[float, float] | None = None,
    dpi: int = 100,
    title: str | None = None,
) -> list[int]:
    """``cm (C, C)`` counts (rows true, columns predicted) -> PNG of the classes that occur.

    A class is kept when it appears as a true or a predicted class; cells are coloured by the fraction of their
    row (recall per true class) and, up to 30 classes, annotated with their count.

    Args:
        cm: (C, C) non-negative integer counts, e.g. :func:`~cml.metrics.confusion_matrix`.
        class_names: C names.
        path: the PNG to write.
        figsize: inches ``(w, h)``; default grows with the number of kept classes.
        dpi: pixels per inch (the PNG is ``figsize * dpi`` pixels).
        title: optional figure title.

    Returns:
        The indices of the kept classes, in order.

    Raises:
        ValueError: for a non-square matrix, a name count that does not match, or a matrix with no count.
    """
    mat = np.asarray(cm)
    if mat.ndim != 2 or mat.shape[0] != mat.shape[1]:
        raise ValueError(f"plot_confusion_matrix: cm must be square (C, C), got {mat.shape}")
    if len(class_names) != mat.shape[0]:
        raise ValueError(f"plot_confusion_matrix: {len(class_names)} class_names for a {mat.shape[0]}-class matrix")
    if np.any(mat < 0) or mat.sum() == 0:
        raise ValueError("plot_confusion_matrix: cm must hold non-negative counts, at least one non-zero")
    kept = np.flatnonzero((mat.sum(axis=0) > 0) | (mat.sum(axis=1) > 0))
    sub = mat[np.ix_(kept, kept)]
    n = len(kept)
    rows = sub.sum(axis=1, keepdims=True)
    frac = np.divide(sub, rows, out=np.zeros(sub.shape, np.float64), where=rows > 0)
    if figsize is None:
        side = max(4.0, 0.45 * n + 2.5)
        figsize = (side, side - 0.5)
    fig = Figure(figsize=figsize)
    ax = fig.add_subplot()
    im = ax.imshow(frac, cmap="Blues", vmin=0.0, vmax=1.0)
    names = [class_names[int(i)] for i in kept]
    ax.set_xticks(range(n), names, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    if n <= 30:
        for i in range(n):
            for j in range(n):
                if sub[i, j]:
                    colour = "white" if frac[i, j] > 0.5 else "black"
                    ax.text(j, i, str(int(sub[i, j])), ha="center", va="center", fontsize=7, color=colour)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label="fraction of true class")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save_figure(fig, path, dpi)
    return [int(i) for i in kept]


def plot_ne_per_landmark(
    results: Mapping[str, NERow],
    path: str | Path,
    *,
    figsize: tuple[float, float] = (8.0, 4.0),
    dpi: int = 100,
    title: str | None = None,
) -> None:
    """Grouped bar chart of NE per landmark (and Avg.), one bar colour per method; NaN values draw no bar.

    Args:
        results: name -> NE values, as accepted by :func:`ne_table_markdown`.
        path: the PNG to write (``figsize * dpi`` pixels).
        figsize: inches ``(w, h)``.
        dpi: pixels per inch.
        title: optional figure title.
    """
    if not results:
        raise ValueError("plot_ne_per_landmark: no result to plot")
    values = {name: np.array(_ne_values(name, row)) for name, row in results.items()}
    groups = np.arange(NUM_LANDMARKS + 1)
    width = 0.8 / len(values)
    fig = Figure(figsize=figsize)
    ax = fig.add_subplot()
    for i, (name, vals) in enumerate(values.items()):
        ok = np.isfinite(vals)
        ax.bar(groups[ok] - 0.4 + (i + 0.5) * width, vals[ok], width, label=name)
    ax.set_xticks(groups, [*LANDMARK_SHORT, "Avg."])
    ax.set_ylabel("normalized error")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save_figure(fig, path, dpi)


def plot_loss_curves(
    history: Mapping[str, Sequence[tuple[int, float]]],
    path: str | Path,
    *,
    figsize: tuple[float, float] = (7.0, 4.0),
    dpi: int = 100,
    logy: bool = False,
    title: str | None = None,
) -> None:
    """Loss curves: ``history[name]`` is a list of ``(step, value)``; one line per name, empty series skipped.

    Args:
        history: series name (e.g. ``"train/total"``, ``"val/landmarks"``) -> ``(step, value)`` pairs.
        path: the PNG to write (``figsize * dpi`` pixels).
        figsize: inches ``(w, h)``.
        dpi: pixels per inch.
        logy: logarithmic y axis.
        title: optional figure title.

    Raises:
        ValueError: when every series is empty or a point is not a ``(step, value)`` pair.
    """
    fig = Figure(figsize=figsize)
    ax = fig.add_subplot()
    drawn = 0
    for name, points in history.items():
        if not points:
            continue
        arr = np.asarray(points, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise ValueError(f"plot_loss_curves: history[{name!r}] must be (step, value) pairs, got {arr.shape}")
        ax.plot(arr[:, 0], arr[:, 1], label=name, marker="." if len(arr) < 30 else None)
        drawn += 1
    if not drawn:
        raise ValueError("plot_loss_curves: every series in history is empty")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    _save_figure(fig, path, dpi)


# --------------------------------------------------------------------------------------------------- overlays


def _fit_tile(image: np.ndarray, tile: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Letterbox an (H, W, 3) image into a (tile, tile, 3) canvas -> (canvas, scale, (x offset, y offset))."""
    h, w = image.shape[:2]
    scale = tile / max(h, w)
    nw, nh = max(1, round(w * scale)), max(1, round(h * scale))
    resized = image if (nw, nh) == (w, h) else cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
    canvas = np.full((tile, tile, 3), 32, np.uint8)
    ox, oy = (tile - nw) // 2, (tile - nh) // 2
    canvas[oy : oy + nh, ox : ox + nw] = resized
    return canvas, scale, (ox, oy)


def _put_text(img: np.ndarray, text: str, org: tuple[int, int], max_w: int, colour: tuple[int, int, int]) -> None:
    """Draw ASCII text at ``org`` (bottom-left), cut to ``max_w`` pixels with a trailing ".." when too long."""
    text = text.encode("ascii", "replace").decode("ascii")
    fitted = text
    while fitted and cv2.getTextSize(fitted, _FONT, 0.45, 1)[0][0] > max_w:
        text = text[:-1]
        fitted = text + ".."
    cv2.putText(img, fitted, org, _FONT, 0.45, colour, 1, cv2.LINE_AA)


def _legend(width: int) -> np.ndarray:
    """(h, width, 3) legend strip: one swatch per landmark colour with its short name, then the marker key."""
    per_row = max(1, width // _LEGEND_ENTRY_W)
    n_rows = math.ceil(NUM_LANDMARKS / per_row) + 1
    strip = np.full((n_rows * _LEGEND_ROW_H + 4, width, 3), 255, np.uint8)
    black = (0, 0, 0)
    for k, (name, colour) in enumerate(zip(LANDMARK_SHORT, LANDMARK_COLORS_RGB, strict=True)):
        x = 8 + (k % per_row) * _LEGEND_ENTRY_W
        y = 4 + (k // per_row) * _LEGEND_ROW_H + _LEGEND_ROW_H // 2
        cv2.circle(strip, (x + 6, y), 6, colour, -1, cv2.LINE_AA)
        _put_text(strip, name, (x + 16, y + 5), _LEGEND_ENTRY_W - 18, black)
    y = 4 + (n_rows - 1) * _LEGEND_ROW_H + _LEGEND_ROW_H // 2
    cv2.circle(strip, (14, y), 4, black, -1, cv2.LINE_AA)
    _put_text(strip, "true", (24, y + 5), 60, black)
    cv2.drawMarker(strip, (96, y), black, cv2.MARKER_TILTED_CROSS, 10, 2, cv2.LINE_AA)
    _put_text(strip, "predicted", (106, y + 5), 100, black)
    return strip


def overlay_gallery(
    images: Sequence[np.ndarray],
    pred: np.ndarray,
    true: np.ndarray,
    visible: np.ndarray,
    path: str | Path,
    *,
    cols: int = 4,
    titles: Sequence[str] | None = None,
    tile: int = 256,
) -> np.ndarray:
    """Grid of images with true (filled circles) and predicted (crosses) landmarks joined by a line, plus a legend.

    ``images`` N of (H, W, 3) uint8 RGB; ``pred (N, 8, 2)``, ``true (N, 8, 2)`` pixel ``(x, y)`` in each
    image's own coordinates; ``visible (N, 8)``. Only visible landmarks are drawn (the ones the NE counts),
    each in its colour from :data:`LANDMARK_COLORS_RGB`. Every image is letterboxed into a ``tile`` x ``tile``
    square under a title band of :data:`GALLERY_TITLE_H` pixels (its title, or its index); the legend strip
    goes below the grid. An image of exactly ``tile`` x ``tile`` pixels keeps its scale, so its landmark
    (x, y) lands at canvas (col * tile + x, row * (tile + GALLERY_TITLE_H) + GALLERY_TITLE_H + y).

    Args:
        images: N RGB images.
        pred: (N, 8, 2) predicted pixel coordinates (non-finite ones are not drawn).
        true: (N, 8, 2) ground-truth pixel coordinates.
        visible: (N, 8) mask, non-zero where the ground truth is visible.
        path: the PNG to write.
        cols: images per row.
        titles: optional N titles.
        tile: side of each image square in pixels.

    Returns:
        The gallery, (rows * (tile + GALLERY_TITLE_H) + legend height, min(cols, N) * tile, 3) uint8 RGB.

    Raises:
        ValueError: for an empty or malformed input; OSError when the PNG cannot be written.
    """
    n = len(images)
    if n == 0:
        raise ValueError("overlay_gallery: no image")
    p, t, vis = np.asarray(pred, np.float64), np.asarray(true, np.float64), np.asarray(visible) != 0
    for name, arr in (("pred", p), ("true", t)):
        if arr.shape != (n, NUM_LANDMARKS, 2):
            raise ValueError(f"overlay_gallery: {name} must be (N, 8, 2) = ({n}, 8, 2), got {arr.shape}")
    if vis.shape != (n, NUM_LANDMARKS):
        raise ValueError(f"overlay_gallery: visible must be (N, 8) = ({n}, 8), got {vis.shape}")
    if titles is not None and len(titles) != n:
        raise ValueError(f"overlay_gallery: {len(titles)} titles for {n} images")
    if cols < 1 or tile < 16:
        raise ValueError(f"overlay_gallery: cols must be >= 1 and tile >= 16, got cols={cols}, tile={tile}")
    ncols = min(cols, n)
    nrows = math.ceil(n / ncols)
    cell_h = tile + GALLERY_TITLE_H
    grid = np.full((nrows * cell_h, ncols * tile, 3), 255, np.uint8)
    radius = max(3, tile // 64)
    for i, image in enumerate(images):
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or 0 in img.shape:
            raise ValueError(f"overlay_gallery: images[{i}] must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        canvas, scale, (ox, oy) = _fit_tile(img, tile)
        canvas = np.ascontiguousarray(canvas)
        drawn = []
        for k in (int(j) for j in np.flatnonzero(vis[i])):
            if not np.all(np.isfinite(t[i, k])):
                continue
            colour = LANDMARK_COLORS_RGB[k]
            tp = (round(t[i, k, 0] * scale + ox), round(t[i, k, 1] * scale + oy))
            pp = None
            if np.all(np.isfinite(p[i, k])) and np.all(np.abs(p[i, k]) < 1e6):
                pp = (round(p[i, k, 0] * scale + ox), round(p[i, k, 1] * scale + oy))
                cv2.line(canvas, tp, pp, colour, 1, cv2.LINE_AA)
            drawn.append((tp, pp, colour))
        for _, pp, colour in drawn:  # crosses above the lines ...
            if pp is not None:
                cv2.drawMarker(canvas, pp, colour, cv2.MARKER_TILTED_CROSS, 3 * radius, 2, cv2.LINE_AA)
        for tp, _, colour in drawn:  # ... and the true landmarks on top of everything
            cv2.circle(canvas, tp, radius + 1, (255, 255, 255), 1, cv2.LINE_AA)
            cv2.circle(canvas, tp, radius, colour, -1, cv2.LINE_AA)
        r, c = divmod(i, ncols)
        y0, x0 = r * cell_h, c * tile
        grid[y0 : y0 + GALLERY_TITLE_H, x0 : x0 + tile] = 40
        label = titles[i] if titles is not None else f"#{i}"
        _put_text(grid, label, (x0 + 4, y0 + GALLERY_TITLE_H - 8), tile - 8, (255, 255, 255))
        grid[y0 + GALLERY_TITLE_H : y0 + cell_h, x0 : x0 + tile] = canvas
    out = np.concatenate([grid, _legend(grid.shape[1])], axis=0)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(target), cv2.cvtColor(out, cv2.COLOR_RGB2BGR)):
        raise OSError(f"overlay_gallery: could not write {target}")
    return out
