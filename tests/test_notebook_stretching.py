"""The stretching walkthrough notebook runs top to bottom: one short episode in a temporary folder, replayed."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "02_stretching.ipynb"


def test_stretching_notebook_replays_an_episode(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CML_STRETCH_DIR", str(tmp_path))
    monkeypatch.setenv("MUJOCO_GL", "egl")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
    assert "outcome: success" in text and "step 0: place" in text and "true success: True" in text
    assert any("image/png" in o.get("data", {}) for o in outputs)
    assert (tmp_path / "episode.gif").is_file() and (tmp_path / "log.jsonl").is_file()
