"""Markdown tables and the number formatting their cells need: one helper for every report in the package.

Used by the training reports (:mod:`cml.train.result_tables`) and the classic baselines' evaluations (through
:mod:`cml.classic.report`). Pure Python; a cell is any string, ``|`` is escaped and a newline becomes a space.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["MISSING", "format_interval", "format_number", "markdown_table"]

#: The papers' empty cell (en dash): a missing or non-finite number.
MISSING = "–"

_RULES = {"left": ":---", "right": "---:", "none": "---"}


def format_number(value: float | None, spec: str, missing: str = MISSING) -> str:
    """``value`` formatted with ``spec`` (e.g. ``".4f"``); ``missing`` for ``None``, NaN or infinity."""
    if value is None or not math.isfinite(value):
        return missing
    return format(value, spec)


def format_interval(
    value: float | None, interval: Sequence[float], scale: float = 1.0, digits: int = 0, missing: str = MISSING
) -> str:
    """A value and its interval as ``"v [lo, hi]"``, each multiplied by ``scale`` and given ``digits`` decimals.

    ``missing`` when ``value`` is ``None`` or not finite (the interval is then not looked at).
    """
    if value is None or not math.isfinite(float(value)):
        return missing
    lo, hi = interval
    return f"{float(value) * scale:.{digits}f} [{lo * scale:.{digits}f}, {hi * scale:.{digits}f}]"


def _escape(cell: str) -> str:
    return cell.replace("|", "\\|").replace("\n", " ")


def markdown_table(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    title: str | None = None,
    align: Sequence[str] | None = None,
) -> str:
    """Header and rows of cells -> a Markdown table, ending with a newline.

    Args:
        header: the column names.
        rows: one sequence of cells per row, as long as ``header``.
        title: optional ``### title`` line (and a blank line) above the table.
        align: one of ``"left"``, ``"right"``, ``"none"`` per column (the rule row ``:---``, ``---:``, ``---``);
            default the first column left, the others right.

    Raises:
        ValueError: for a row or ``align`` whose length differs from the header's, or an unknown alignment.
    """
    n = len(header)
    rules = ["left"] + ["right"] * (n - 1) if align is None else list(align)
    if len(rules) != n:
        raise ValueError(f"markdown_table: align has {len(rules)} entries for {n} columns")
    unknown = sorted(set(rules) - set(_RULES))
    if unknown:
        raise ValueError(f"markdown_table: unknown alignment {unknown}; use {sorted(_RULES)}")
    for i, row in enumerate(rows):
        if len(row) != n:
            raise ValueError(f"markdown_table: row {i} has {len(row)} cells for {n} columns")
    lines = [f"### {title}", ""] if title else []
    lines.append("| " + " | ".join(_escape(h) for h in header) + " |")
    lines.append("|" + "|".join(_RULES[r] for r in rules) + "|")
    lines += ["| " + " | ".join(_escape(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"
