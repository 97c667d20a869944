"""NE and accuracy tables in the papers' exact layout; compare_runs over metrics.json files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.metrics import cross_dataset_topk
from cml.train.metrics_file import build_metrics, write_metrics_json
from cml.train.result_tables import accuracy_table_markdown, compare_runs, ne_table_markdown
from tests.fixtures import tiny_ne

NAN = float("nan")
HEADER = "| Method | L.Col | R.Col | L.Slv | R.Slv | L.Wst | R.Wst | L.Hem | R.Hem | Avg. |"
RULE = "|:---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"


def test_ne_table_layout_is_the_papers() -> None:
    rows = {
        "none": [0.1, 0.2, NAN, 0.4, 0.5, 0.6, 0.7, 0.8],  # Avg. = mean of the 7 numbers = 3.3 / 7
        "R & EW": [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.0512],  # 9 values: Avg. given
    }
    expected = "\n".join(
        [
            "### In-Lab test",
            "",
            HEADER,
            RULE,
            "| none | 0.1000 | 0.2000 | – | 0.4000 | 0.5000 | 0.6000 | 0.7000 | 0.8000 | 0.4714 |",
            "| R & EW | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0500 | 0.0512 |",
            "",
        ]
    )
    assert ne_table_markdown(rows, title="In-Lab test") == expected


def test_ne_table_from_results_and_bold_best() -> None:
    rows = {"a": tiny_ne(10.0), "b": tiny_ne(5.0)}  # NE 0.1 and 0.05 at L.Col and R.Hem, nothing elsewhere
    lines = ne_table_markdown(rows, bold_best=True).splitlines()
    assert lines[0] == HEADER
    assert lines[2] == "| a | 0.1000 | – | – | – | – | – | – | 0.1000 | 0.1000 |"
    assert lines[3] == "| b | **0.0500** | – | – | – | – | – | – | **0.0500** | **0.0500** |"
    with pytest.raises(ValueError, match="'short'.*7 values"):
        ne_table_markdown({"short": [0.1] * 7})


def test_accuracy_table_layout() -> None:
    text = accuracy_table_markdown({"df": {1: 0.5, 3: 0.875}, "ctu": {"1": 0.25, "3": None}}, ks=(1, 3, 5))
    assert text.splitlines() == [
        "| Method | Top-1 (%) | Top-3 (%) | Top-5 (%) |",
        "|:---|---:|---:|---:|",
        "| df | 50.00 | 87.50 | – |",
        "| ctu | 25.00 | – | – |",
    ]


def test_compare_runs_builds_one_table_from_two_runs(tmp_path: Path) -> None:
    none_dir, rew_dir = tmp_path / "none", tmp_path / "R_EW"
    write_metrics_json(none_dir / "metrics.json", build_metrics("inlab", ne=tiny_ne(10.0), topk={1: 0.5, 3: 0.75}))
    cross = cross_dataset_topk(np.array([[0.0, 2.0, 1.0], [1.0, 0.0, 0.0]]), [(1,), ()], ks=(1,))
    write_metrics_json(rew_dir / "metrics.json", build_metrics("inlab", ne=tiny_ne(5.0), cross_topk=cross))
    text = compare_runs([none_dir, rew_dir], names=["none", "R & EW"])
    lines = text.splitlines()
    assert lines[:6] == [
        "### Normalized error — inlab",
        "",
        HEADER,
        RULE,
        "| none | 0.1000 | – | – | – | – | – | – | 0.1000 | 0.1000 |",
        "| R & EW | **0.0500** | – | – | – | – | – | – | **0.0500** | **0.0500** |",
    ]
    assert "| none | 50.00 | 75.00 |" in lines  # category accuracy: only the first run has it
    assert "| R & EW | – | – |" in lines
    assert "| R & EW | 100.00 | 1 | 1 |" in lines  # cross-dataset: top-1, evaluated, excluded (the empty set)
    assert "| none | – | – | – |" in lines
    default_names = compare_runs([none_dir, rew_dir / "metrics.json"]).splitlines()
    assert default_names[4].startswith("| none |") and default_names[5].startswith("| R_EW |")
    with pytest.raises(FileNotFoundError, match="missing"):
        compare_runs([none_dir, tmp_path / "missing"])
    with pytest.raises(ValueError, match="1 names for 2 runs"):
        compare_runs([none_dir, rew_dir], names=["x"])


def test_compare_runs_marks_rows_with_their_dataset_when_they_differ(tmp_path: Path) -> None:
    write_metrics_json(tmp_path / "a" / "metrics.json", build_metrics("ctu", ne=tiny_ne(1.0)))
    write_metrics_json(tmp_path / "b" / "metrics.json", build_metrics("inlab", ne=tiny_ne(1.0)))
    lines = compare_runs([tmp_path / "a", tmp_path / "b"]).splitlines()
    assert lines[0] == "### Normalized error — several datasets"
    assert lines[4].startswith("| a [ctu] | ") and lines[5].startswith("| b [inlab] | ")
