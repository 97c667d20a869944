"""One way to report a user's mistake: ``<prog>: error: <message>`` once, no traceback, exit status 2."""

from __future__ import annotations

import pytest

from cml.data.errors import DataError
from cml.errors import USER_ERROR_EXIT, MissingPathError, UserError, run_cli


def test_run_cli_prints_a_user_error_once_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    def body() -> int:
        raise UserError("train.max_steps must be a whole number >= 1 or null, got 'abc'")

    assert run_cli("cml-train", body) == USER_ERROR_EXIT == 2
    err = capsys.readouterr().err
    assert err == "cml-train: error: train.max_steps must be a whole number >= 1 or null, got 'abc'\n"


def test_run_cli_returns_the_body_status_and_lets_bugs_through() -> None:
    assert run_cli("cml-x", lambda: None) == 0
    assert run_cli("cml-x", lambda: 1) == 1

    def bug() -> int:
        raise KeyError("a bug keeps its traceback")

    with pytest.raises(KeyError):
        run_cli("cml-x", bug)


def test_data_and_missing_path_errors_are_user_errors_of_the_builtin_kinds_callers_catch() -> None:
    err = DataError("info.csv", "column x_1: not a number ('a')", 4)
    assert isinstance(err, UserError) and isinstance(err, ValueError) and str(err).startswith("info.csv:4: ")
    missing = MissingPathError("runs/a/metrics.json: no metrics file")
    assert isinstance(missing, UserError) and isinstance(missing, FileNotFoundError)
    assert str(missing) == "runs/a/metrics.json: no metrics file"
