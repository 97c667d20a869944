"""Where the shared real-data samples live (never copied into the repository), and the model the project ships."""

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


#: The CPU model the project ships (weights and config in one checkpoint file; see docs/model_card.md).
SHIPPED_MODEL = Path(__file__).resolve().parent / "models" / "weights" / "cml_small_synthetic.pt"


def shipped_model() -> Path:
    """The shipped CPU model's checkpoint (``cml-eval``, ``cml-export`` and the robot runner use it by default);
    ``$CML_SHIPPED_MODEL`` points the defaults at another checkpoint."""
    env = os.environ.get("CML_SHIPPED_MODEL")
    return Path(env).expanduser().resolve() if env else SHIPPED_MODEL
