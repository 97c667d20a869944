"""cml-eval-dressing's scoring on hand-made state sequences and its refusals of bad arguments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cml.classic.trousers.evaluate import main, score


def test_score_counts_accuracy_delay_and_false_alarms() -> None:
    truth_fail = np.array([1, 1, 1, 5, 5, 5, 5, 5])
    pred_fail = np.array([1, 1, 1, 1, 1, 5, 5, 5])  # detected two frames after the onset
    truth_ok = np.array([1, 1, 2, 2, 3, 3, 4, 4])
    pred_ok = np.array([1, 1, 2, 6, 3, 3, 4, 4])  # one false alarm
    row = score([pred_fail, pred_ok], [truth_fail, truth_ok])
    assert row["frames"] == 16 and row["streams"] == 2
    assert row["overall"] == pytest.approx(13 / 16)
    assert row["delay_frames"] == pytest.approx(2.0)
    assert row["detected"] == pytest.approx(1.0)
    assert row["false_alarms"] == pytest.approx(1.0)
    assert row["failure_type"] == pytest.approx(3 / 5)
    # Phase: state 6 belongs to phase 1, the truth there is phase 2: wrong; failures 5 -> phase 1 match phase 1.
    assert row["phase"] == pytest.approx(15 / 16)


def test_an_undetected_failure_has_no_delay() -> None:
    row = score([np.array([1, 1, 1])], [np.array([1, 7, 7])])
    assert row["detected"] == 0.0 and np.isnan(row["delay_frames"])


@pytest.mark.parametrize("args, message", [
    (["--materials", "silk"], "unknown material"),
    (["--test-per-material", "0"], "at least 1"),
])
def test_bad_arguments_are_one_clear_error(args: list[str], message: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cml-eval-dressing: error:") and message in err


def test_docs_folder_without_the_document_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--out", str(tmp_path), "--docs", str(tmp_path)]) == 2
    assert "no trousers.md" in capsys.readouterr().err
