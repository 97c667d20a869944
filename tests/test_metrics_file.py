"""metrics.json: NaN -> null and numpy -> Python on write, the schema enforced on write and read."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cml.train.metrics_file import build_metrics, read_metrics_json, write_metrics_json
from tests.fixtures import tiny_ne

NAN = float("nan")


def test_metrics_json_turns_nan_into_null_and_numpy_into_python(tmp_path: Path) -> None:
    ne = tiny_ne(10.0)
    metrics = build_metrics(
        "inlab",
        ne=ne,
        swap_if_better=True,
        topk={1: np.float32(0.5), 3: np.float64(1.0)},
        extra={"sizes": np.array([224, 224]), "loss": np.float32(NAN)},
    )
    path = write_metrics_json(tmp_path / "run" / "metrics.json", metrics)
    raw = json.loads(path.read_text())  # strict JSON: no NaN tokens
    assert raw["ne"]["per_landmark"] == [0.1, None, None, None, None, None, None, 0.1]
    assert raw["ne"]["average"] == pytest.approx(0.1) and raw["ne"]["counts"] == [1, 0, 0, 0, 0, 0, 0, 1]
    assert raw["ne"]["swap_if_better"] is True and raw["ne"]["num_swapped"] == 0
    assert raw["topk"] == {"1": 0.5, "3": 1.0} and raw["num_samples"] == 1
    assert raw["extra"] == {"sizes": [224, 224], "loss": None}
    assert read_metrics_json(path) == raw
    assert "NaN" not in path.read_text()
    assert [p.name for p in path.parent.iterdir()] == ["metrics.json"]  # no temporary file left behind


def test_metrics_json_schema_is_enforced(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown key"):
        write_metrics_json(tmp_path / "m.json", {**build_metrics("ctu"), "top_k": {"1": 0.5}})
    with pytest.raises(ValueError, match="dataset"):
        build_metrics("")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "cml.metrics/1", "dataset": "x", "ne": {"per_landmark": [0.1], "average": 1}}))
    with pytest.raises(ValueError, match=r"bad\.json.*per_landmark"):
        read_metrics_json(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json.*not valid JSON"):
        read_metrics_json(bad)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        read_metrics_json(tmp_path / "nowhere" / "metrics.json")
    assert not (tmp_path / "m.json").exists()
