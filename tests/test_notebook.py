"""The walkthrough notebook runs top to bottom on a tiny demo run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "01_train_and_evaluate.ipynb"


@pytest.fixture(scope="module")
def tiny_demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    cmd = [sys.executable, "-m", "cml.demo", "--out", str(out), "--quick", "--count", "30", "--size", "128", "96",
           "--train-seconds", "10", "--override", "model.input_size=64", "+model.width_mult=0.125",
           "train.max_epochs=1"]  # fmt: skip
    env = {**os.environ, "CML_NO_PROGRESS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return out


def test_demo_report_holds_measured_tables(tiny_demo: Path) -> None:
    report = (tiny_demo / "REPORT.md").read_text()
    assert "| Method | L.Col | R.Col | L.Slv | R.Slv | L.Wst | R.Wst | L.Hem | R.Hem | Avg. |" in report
    assert "synthetic (n=" in report and "images/s" in report and "max |Δ heatmaps|" in report
    # the data sentence is the rendered set's own manifest, not a fixed description
    manifest = json.loads((tiny_demo / "data" / "synthetic_realistic" / "manifest.json").read_text())
    states = ", ".join(f"{k} {v}" for k, v in sorted(manifest["counts"]["state"].items()))
    sentence = f"30 synthetic garments rendered by `cml-synth --mode realistic` (seed 0; 128×96 px; states: {states};"
    assert sentence in report
    for png in ("augmentation.png", "loss.png", "ne_per_landmark.png", "eval/synthetic/gallery.png"):
        assert (tiny_demo / png).stat().st_size > 1000, png
    assert (tiny_demo / "model.onnx").stat().st_size > 10_000


def test_notebook_executes_on_the_tiny_run(tiny_demo: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CML_DEMO_DIR", str(tiny_demo))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    resources = {"metadata": {"path": str(NOTEBOOK.parent)}}
    client = NotebookClient(nb, timeout=300, kernel_name="python3", resources=resources)
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "most certain landmark:" in text and "evaluated on:" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)
