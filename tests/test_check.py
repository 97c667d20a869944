"""``cml-data check``: counts, problems, exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest

from cml.data.check import main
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
