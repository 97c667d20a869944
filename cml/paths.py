"""Where the shared real-data samples live (never copied into the repository)."""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "CML_SHARED_DATA"


def shared_data_root() -> Path:
    """The shared datasets folder: ``$CML_SHARED_DATA``, else ``shared/datasets`` beside the cml checkout.

    The default does not depend on the working directory: for a checkout at ``<dir>/main`` it is
    ``<dir>/shared/datasets`` (``../shared/datasets`` seen from the checkout). The folder may be absent; callers check
    ``.exists()`` and say to set ``CML_SHARED_DATA`` (or ``paths.shared_data``).
    """
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser().resolve()
    return Path(__file__).resolve().parent.parent.parent / "shared" / "datasets"
