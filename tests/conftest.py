"""Shared fixtures: the real-data root (skipped cleanly when absent) and small image writers."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch._dynamo  # noqa: F401  (see below)

from cml.paths import shared_data_root

os.environ.setdefault("MUJOCO_GL", "egl")
# torch imports triton lazily (with torch._dynamo, e.g. when the first optimizer is built); loading triton's native
# modules in a process that already holds a Mesa EGL context segfaults. Tests render in-process (MuJoCo, EGL) and
# build optimizers in the same pytest process, so triton is loaded here, before any EGL context exists.


@pytest.fixture(scope="session")
def shared_data() -> Path:
    root = shared_data_root()
    if not root.is_dir():
        pytest.skip(f"shared datasets not found at {root} (set CML_SHARED_DATA)")
    return root


@pytest.fixture(scope="session")
def inlab_csv(shared_data: Path) -> Path:
    p = shared_data / "inlab-dev" / "info.csv"
    if not p.is_file():
        pytest.skip(f"In-Lab samples not found at {p}")
    return p


@pytest.fixture(scope="session")
def ctu_root(shared_data: Path) -> Path:
    p = shared_data / "ctu-samples"
    if not p.is_dir():
        pytest.skip(f"CTU samples not found at {p}")
    return p


def write_image(path: Path, w: int, h: int, seed: int = 0) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)
    assert cv2.imwrite(str(path), img)
