"""Certainty limits chosen from data on unreported seeds, and the network rows' policy overrides."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.robot.manipulation.calibrate import choose, main, youden
from cml.robot.manipulation.evaluate import default_runs, network_overrides


def test_youden_picks_the_limit_that_separates_right_from_wrong_landmarks() -> None:
    rng = np.random.default_rng(0)
    # right landmarks have U around 1e-3 m², wrong ones around 5e-3 m²
    u = np.concatenate([rng.uniform(5e-4, 1.4e-3, 200), rng.uniform(2.5e-3, 8e-3, 200)])
    right = np.r_[np.ones(200, bool), np.zeros(200, bool)]
    prob = np.concatenate([rng.uniform(0.7, 1.0, 50), rng.uniform(0.1, 0.5, 50)])
    cat_right = np.r_[np.ones(50, bool), np.zeros(50, bool)]
    chosen = choose({"u": u, "right": right, "prob": prob, "cat_right": cat_right})
    assert chosen["landmark_limit_m2"] == pytest.approx(1.5e-3)  # the first candidate with J = 1
    assert chosen["class_limit"] == pytest.approx(0.7)  # the strictest limit that keeps every right category
    j = youden(u, right, np.array([1.5e-3, 1e-2]), below=True)
    assert j[0] == pytest.approx(1.0) and j[1] == pytest.approx(0.0)


def test_calibration_refuses_the_reported_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["--onnx", str(tmp_path / "x.onnx"), "--seeds", "3", "100", "--out", str(tmp_path / "l.yaml")])
    assert code != 0 and "seeds [3] are the reported grid's" in capsys.readouterr().err
    assert not (tmp_path / "l.yaml").exists()


def test_network_rows_take_the_calibrated_limits(tmp_path: Path) -> None:
    path = tmp_path / "limits.yaml"
    path.write_text("policy:\n  landmark_limit_m2: 2.0e-03\n  class_limit: 0.9\n")
    limits = network_overrides(path)
    runs = {r.name: r for r in default_runs(True, network_policy=limits)}
    for name in ("network, paper, flap over", "network, ours, flap over", "network, paper, flap over, category given",
                 "network, ours, flap over, category given"):
        assert runs[name].policy["landmark_limit_m2"] == 2e-3 and runs[name].policy["class_limit"] == 0.9
    assert "landmark_limit_m2" not in runs["oracle, ours"].policy  # the oracle keeps the shipped limits
    path.write_text("policy:\n  landmark_limt: 1\n")
    with pytest.raises(ValueError, match="landmark_limt"):
        network_overrides(path)
