"""Helpers every classic baseline's evaluation shares: summaries with intervals, their tables, montages, JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from cml.classic.report import (
    Column,
    interval_table,
    json_safe,
    median_with_interval,
    montage,
    rate_with_interval,
    replace_block,
    write_png,
)
from cml.metrics import bootstrap_median_interval, wilson_interval


def test_median_drops_unscored_values() -> None:
    median, ci = median_with_interval([3.0, math.nan, 1.0, 2.0])
    assert median == 2.0 and ci == bootstrap_median_interval(np.array([1.0, 2.0, 3.0]))
    empty, empty_ci = median_with_interval([math.nan])
    assert math.isnan(empty) and all(math.isnan(v) for v in empty_ci)


def test_rate_counts_only_scored_flags() -> None:
    rate, ci = rate_with_interval([1.0, 0.0, math.nan, 1.0])  # 2 of the 3 scored
    assert rate == pytest.approx(2 / 3) and ci == wilson_interval(2, 3)
    assert math.isnan(rate_with_interval([])[0])


def test_interval_table_cells() -> None:
    rows = [{"name": "a", "n": 3, "share": 0.5, "share_ci": (0.25, 0.75), "mm": math.nan, "mm_ci": (math.nan,) * 2}]
    columns = [Column("name", "name"), Column("n", "n", align="right"), Column("share %", "share", 100, 0),
               Column("mm", "mm", 1.0, 1)]  # fmt: skip
    assert interval_table(rows, columns).splitlines() == [
        "| name | n | share % | mm |",
        "|---|---:|---|---|",
        "| a | 3 | 50 [25, 75] | — |",
    ]


def test_montage_lays_out_rows_and_pads(tmp_path: Path) -> None:
    tall = np.full((40, 20, 3), 200, np.uint8)
    wide = np.full((10, 20, 3), 100, np.uint8)
    img = montage([tall, wide, wide], columns=2, width=10)  # tiles become 10x20 and 10x5
    assert img.shape == (40, 20, 3) and img.dtype == np.uint8
    assert img[0, 0, 0] == 200 and img[0, 10, 0] == 100 and img[10, 10, 0] == 0  # padded below the short tile
    assert img[20:, 10:].max() == 0  # the empty slot of the last row is black
    write_png(tmp_path / "m.png", img)
    back = cv2.cvtColor(cv2.imread(str(tmp_path / "m.png")), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, img)


def test_json_safe_writes_plain_json() -> None:
    obj = {1: (np.float32(0.5), math.nan, [np.int64(3), math.inf]), "s": "x"}
    text = json.dumps(json_safe(obj), allow_nan=False)
    assert json.loads(text) == {"1": [0.5, None, [3, None]], "s": "x"}


def test_replace_block_rewrites_only_between_the_markers() -> None:
    text = "a\n<!-- begin t -->\nold\n<!-- end t -->\nb\n"
    assert replace_block(text, "t", "new 1\nnew 2\n") == "a\n<!-- begin t -->\nnew 1\nnew 2\n<!-- end t -->\nb\n"
    with pytest.raises(ValueError, match="begin u"):
        replace_block(text, "u", "x")
    with pytest.raises(ValueError, match="exactly one"):
        replace_block(text + text, "t", "x")
