"""The papers' Markdown tables (NE per landmark, category top-k) and the comparison of finished runs.

Tables are built with :func:`cml.markdown.markdown_table`; a missing value prints as "–". Runs are compared from
their ``metrics.json`` (:mod:`cml.train.metrics_file`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cml.data.tables import LANDMARK_SHORT, NUM_LANDMARKS
from cml.errors import UserError
from cml.markdown import MISSING, format_number, markdown_table
from cml.metrics import NEResult, mean_over_landmarks
from cml.train.metrics_file import METRICS_FILE, read_metrics_json

__all__ = ["NERow", "accuracy_table_markdown", "compare_runs", "ne_row_values", "ne_table_markdown"]

NERow = NEResult | Sequence[float | None]


def ne_row_values(name: str, row: NERow) -> list[float]:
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
    values = {name: ne_row_values(name, row) for name, row in rows.items()}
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
    # a folder (existing or not) stands for its metrics.json; a .json path is the file itself
    paths = [Path(d) if str(d).endswith(".json") and not Path(d).is_dir() else Path(d) / METRICS_FILE for d in run_dirs]
    if names is not None and len(names) != len(paths):
        raise UserError(f"compare_runs: {len(names)} names for {len(paths)} runs")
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
