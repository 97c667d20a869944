"""``cml-data check``: counts, problems, exit codes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cml.data.check import main
from tests.fixtures import write_inlab_dataset
from tests.test_deepfashion import ROWS, write_fixture


def test_clean_dataset_exits_zero_and_counts_categories(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_fixture(tmp_path)
    assert main(["check", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "3 sample(s) read" in out and "Blouse" in out and "0 bad sample(s)" in out


def test_bad_samples_exit_nonzero_and_are_listed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_fixture(tmp_path)
    (tmp_path / ROWS[1][0]).write_bytes(b"")
    assert main(["check", str(tmp_path), "--format", "deepfashion"]) == 1
    out = capsys.readouterr().out
    assert "2 sample(s) read" in out and "1 bad sample(s)" in out and "image file is empty" in out


def test_unknown_layout_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(tmp_path)]) == 2
    assert "unknown dataset layout" in capsys.readouterr().err


@pytest.mark.data
def test_real_inlab_and_ctu_check_clean(inlab_csv: Path, ctu_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(inlab_csv.parent), "--left-right", "wearer"]) == 0
    out = capsys.readouterr().out
    assert "20 sample(s) read" in out and "Sweater        6" in out and "repaired x20" in out
    assert main(["check", str(ctu_root)]) == 0
    assert "3 sample(s) read" in capsys.readouterr().out


def _cml_data(*args: str) -> subprocess.CompletedProcess[str]:
    tool = Path(sys.executable).parent / "cml-data"
    return subprocess.run([str(tool), *args], capture_output=True, text=True, timeout=120)


def test_a_header_only_csv_is_an_error_not_a_clean_check(tmp_path: Path) -> None:
    root = write_inlab_dataset(tmp_path / "lab", n=2, size=64)
    header = (root / "info.csv").read_text().splitlines()[0]
    (root / "info.csv").write_text(header + "\n")
    p = _cml_data("check", str(root))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr == (
        f"cml-data: error: {root}: the dataset holds no sample (an annotation file with a header only?)\n"
    )


def test_an_inlab_csv_without_a_convention_names_the_flag(tmp_path: Path) -> None:
    root = write_inlab_dataset(tmp_path / "lab", n=2, size=64)
    (root / "manifest.json").unlink()
    p = _cml_data("check", str(root))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.startswith(f"cml-data: error: {root}: say which left/right convention")
    assert "cml-data check --left-right wearer" in p.stderr and "data.left_right=wearer" in p.stderr
    assert _cml_data("check", str(root), "--left-right", "image").returncode == 0
