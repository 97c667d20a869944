"""Mistakes in what a user asked for, and the one way every command reports them.

A :class:`UserError` is raised wherever the code finds that a value, path or file the user gave cannot be used (a
missing data set, a truncated checkpoint, ``train.max_steps=abc``); its message says what is wrong and how to fix
it. Commands run their body through :func:`run_cli`, which prints ``<prog>: error: <message>`` once, without a
traceback, and returns exit status 2. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["USER_ERROR_EXIT", "MissingPathError", "UserError", "run_cli"]

#: Exit status of a command stopped by a :class:`UserError` (argparse uses the same for bad arguments).
USER_ERROR_EXIT = 2


class UserError(ValueError):
    """Something the user gave cannot be used; the message names it and says what to do.

    A ``ValueError``, so library callers that catch ``ValueError`` keep working.
    """


class MissingPathError(UserError, FileNotFoundError):
    """A file or folder the user named (or a default they rely on) does not exist."""


def run_cli(prog: str, main: Callable[[], int | None]) -> int:
    """Run a command's body; a :class:`UserError` becomes ``<prog>: error: <message>`` on stderr and exit status 2.

    Returns:
        ``main()``'s exit status (``None`` counts as 0).
    """
    try:
        return int(main() or 0)
    except UserError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return USER_ERROR_EXIT
