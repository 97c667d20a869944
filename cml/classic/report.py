"""What every classic baseline's evaluation shares: summaries with 95 % intervals, their tables, montages, JSON.

- :func:`median_with_interval` and :func:`rate_with_interval`: a median with its percentile-bootstrap interval
  and a proportion with its Wilson interval (:mod:`cml.metrics`), NaN meaning "not scored";
- :class:`Column` and :func:`interval_table`: summary rows as a Markdown table (:mod:`cml.markdown`), each cell
  ``value [low, high]``;
- :func:`montage` and :func:`write_png`: galleries of debug figures;
- :func:`json_safe`: records and summaries as plain JSON (non-finite numbers become ``null``);
- :func:`replace_block`: a document's generated section rewritten from a run.

Pure numpy/OpenCV; nothing here knows a particular baseline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cml.markdown import format_interval, markdown_table
from cml.metrics import bootstrap_median_interval, wilson_interval

__all__ = [
    "Column",
    "interval_table",
    "json_safe",
    "median_with_interval",
    "montage",
    "rate_with_interval",
    "replace_block",
    "resize_to_width",
    "write_png",
]

Interval = tuple[float, float]

#: The empty cell of the classic tables (an em dash).
NO_VALUE = "—"


# ------------------------------------------------------------------------------------------------- summaries
def median_with_interval(values: Sequence[float] | np.ndarray) -> tuple[float, Interval]:
    """``values (N,)`` -> ``(median, (low, high))`` over the finite entries (NaN, ``(nan, nan)`` when none)."""
    v = np.asarray(values, np.float64)
    finite = v[np.isfinite(v)]
    median = float(np.median(finite)) if len(finite) else math.nan
    return median, bootstrap_median_interval(v)


def rate_with_interval(flags: Sequence[float] | np.ndarray) -> tuple[float, Interval]:
    """``flags (N,)`` of 0/1, NaN where not scored -> ``(share of 1 among the scored, Wilson (low, high))``.

    NaN and ``(nan, nan)`` when nothing is scored.
    """
    f = np.asarray(flags, np.float64)
    scored = f[np.isfinite(f)]
    k, n = int(np.count_nonzero(scored)), len(scored)
    return (k / n if n else math.nan), wilson_interval(k, n)


# ----------------------------------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class Column:
    """One column of :func:`interval_table`.

    Attributes:
        header: the column name.
        key: the row field shown.
        scale: the value and its interval are multiplied by this (100 for percentages).
        digits: decimals of ``value [low, high]``, whose interval is the row field ``key + "_ci"``; ``None`` prints
            the field as text (a group name, a count).
        align: ``"none"``, ``"left"`` or ``"right"`` (see :func:`cml.markdown.markdown_table`).
    """

    header: str
    key: str
    scale: float = 1.0
    digits: int | None = None
    align: str = "none"

    def cell(self, row: Mapping[str, Any], missing: str = NO_VALUE) -> str:
        """This column's cell of ``row``."""
        value = row[self.key]
        if self.digits is None:
            return str(value)
        return format_interval(float(value), row[self.key + "_ci"], self.scale, self.digits, missing)


def interval_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column], title: str | None = None) -> str:
    """Summary rows as a Markdown table, one :class:`Column` each; ends with a newline."""
    body = [[c.cell(r) for c in columns] for r in rows]
    return markdown_table([c.header for c in columns], body, title, align=[c.align for c in columns])


# ----------------------------------------------------------------------------------------------------- images
def resize_to_width(img: np.ndarray, width: int) -> np.ndarray:
    """``img (H, W, ...)`` resized (area interpolation) to ``width`` pixels wide, aspect kept."""
    h, w = img.shape[:2]
    return cv2.resize(img, (width, int(round(h * width / w))), interpolation=cv2.INTER_AREA)


def montage(tiles: Sequence[np.ndarray], columns: int, width: int) -> np.ndarray:
    """Tiles (RGB, any size) resized to ``width`` and laid out in rows of ``columns``: (H, W, 3) uint8.

    Tiles of one row are padded at the bottom to the tallest tile; a short last row is filled with black.
    """
    small = [resize_to_width(t, width) for t in tiles]
    th = max(t.shape[0] for t in small)
    rows = []
    for i in range(0, len(small), columns):
        row = [np.pad(t, ((0, th - t.shape[0]), (0, 0), (0, 0))) for t in small[i : i + columns]]
        row += [np.zeros((th, width, 3), np.uint8)] * (columns - len(row))
        rows.append(np.hstack(row))
    return np.vstack(rows)


def write_png(path: Path, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image as PNG (OpenCV wants BGR)."""
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"write_png: could not write {path}")


# ------------------------------------------------------------------------------------------------------- JSON
def json_safe(obj: object) -> object:
    """``obj`` with numpy scalars as Python numbers, tuples as lists, string keys and non-finite floats as None."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_safe(obj.item())
    return obj


# ------------------------------------------------------------------------------------------------------ docs
def replace_block(text: str, name: str, content: str) -> str:
    """``text`` with the lines between ``<!-- begin NAME -->`` and ``<!-- end NAME -->`` replaced by ``content``.

    How a document quotes a run: the figures between the markers are written by the run, never by hand.

    Raises:
        ValueError: when the markers are missing, repeated or out of order.
    """
    begin, end = f"<!-- begin {name} -->", f"<!-- end {name} -->"
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"replace_block: need exactly one {begin!r} followed by one {end!r}")
    head, rest = text.split(begin)
    _, tail = rest.split(end)
    return f"{head}{begin}\n{content.strip(chr(10))}\n{end}{tail}"
