"""Where the shared real-data samples live (never copied into the repository)."""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "CML_SHARED_DATA"


def shared_data_root() -> Path:
    """The shared datasets folder: ``$CML_SHARED_DATA`` or ``../shared/datasets`` from the working directory.

    The folder may be absent; callers check ``.exists()`` and skip with a message.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    return (Path.cwd() / ".." / "shared" / "datasets").resolve()
