"""The import-graph checker: the real tree keeps the rules, and each broken rule is caught on a small fake tree."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from cml.import_graph import build_graph, check, main


def write_tree(root: Path, files: dict[str, str]) -> Path:
    """A fake package ``root/cml`` from ``{relative path: source}``; every folder gets an ``__init__.py``."""
    pkg = root / "cml"
    for rel, source in {"__init__.py": "", **files}.items():
        path = pkg / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        for folder in [path.parent, *path.parent.parents]:
            if folder == root:
                break
            (folder / "__init__.py").touch()
        path.write_text(textwrap.dedent(source))
    return pkg


CLEAN = {
    "metrics.py": "import numpy as np\n",
    "data/tables.py": "from typing import Final\n",
    "robot/interface.py": "from cml.data.tables import Final\nimport onnxruntime\n",
    "robot/sim/world.py": "from cml.robot import interface\nfrom ..interface import Final\n",
    "train/loop.py": "import torch\nfrom cml.metrics import np\n",
    "classic/folds/paper.py": "from cml.metrics import np\nfrom . import front_end\n",
    "classic/folds/front_end.py": "import cv2\n",
}


def rules_broken(tmp_path: Path, files: dict[str, str]) -> list[str]:
    return [str(v) for v in check(build_graph(write_tree(tmp_path, files)))]


def test_real_tree_keeps_every_rule(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "cml.classic.folds" in out and "cml.robot.sim" in out
    assert "FAIL" not in out and out.count("\nok ") == 3


def test_clean_fake_tree_passes_and_edges_are_resolved(tmp_path: Path) -> None:
    graph = build_graph(write_tree(tmp_path, CLEAN))
    assert check(graph) == []
    assert set(graph.internal["cml.robot.sim.world"]) == {"cml.robot.interface"}  # absolute and relative
    assert set(graph.internal["cml.classic.folds.paper"]) == {"cml.metrics", "cml.classic.folds.front_end"}
    assert graph.group_edges()["cml.robot.sim"] == {"cml.robot": 1}  # one module importing one module
    assert set(graph.external["cml.train.loop"]) == {"torch"} and "typing" not in graph.external["cml.data.tables"]


def test_cycle_between_subpackages_is_caught(tmp_path: Path) -> None:
    files = {**CLEAN, "data/codec.py": "def f():\n    from cml.robot import interface\n"}
    broken = rules_broken(tmp_path, files)  # robot.interface -> data.tables, data.codec -> robot.interface
    assert broken == ["cycle: between subpackages cml.data <-> cml.robot"]  # the modules themselves form no cycle


def test_cycle_between_modules_is_caught(tmp_path: Path) -> None:
    files = {**CLEAN, "classic/folds/front_end.py": "from .paper import np\n"}
    broken = rules_broken(tmp_path, files)
    assert broken == ["cycle: between modules cml.classic.folds.front_end <-> cml.classic.folds.paper"]


def test_robot_importing_torch_is_caught_but_not_under_type_checking(tmp_path: Path) -> None:
    files = {**CLEAN, "robot/sim/render.py": """
        from typing import TYPE_CHECKING
        if TYPE_CHECKING:
            import torch
        def f():
            import torch.nn as nn
            return nn
    """}
    broken = rules_broken(tmp_path, files)
    assert broken == ["robot-torch: cml.robot.sim.render (cml/robot/sim/render.py:6) imports torch"]


@pytest.mark.parametrize(
    "source, target",
    [("from ...train.loop import torch\n", "cml.train.loop"), ("from cml.models import net\n", "cml.models")],
)
def test_classic_importing_train_or_models_is_caught(tmp_path: Path, source: str, target: str) -> None:
    broken = rules_broken(tmp_path, {**CLEAN, "models/__init__.py": "", "classic/folds/evaluate.py": source})
    where = "cml.classic.folds.evaluate (cml/classic/folds/evaluate.py:1)"
    assert broken == [f"classic-layering: {where} imports {target}"]


def test_cli_exits_non_zero_on_a_violation(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pkg = write_tree(tmp_path, {**CLEAN, "robot/perception.py": "import torch\n"})
    assert main(["--root", str(pkg)]) == 1
    assert "FAIL  nothing under cml/robot imports torch" in capsys.readouterr().out
